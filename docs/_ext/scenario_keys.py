"""The scenario file reference, generated from the validator's own tables so it cannot drift.

``{scenario-keys} run`` renders one table of the keys the validator accepts in ``[run]``
(``cosim.engine.model.scenario.RUN_KEYS``), with the type and whether it is required as the validator checks
them, and the sentence of :data:`DESCRIBE` for each key.  The build fails (an error, not a warning)
when the validator has a key this file does not describe, or this file describes a key the
validator no longer has; ``{scenario-keys} tables`` lists the top-level tables the same way.
"""

from __future__ import annotations

from docutils import nodes
from docutils.parsers.rst import Directive
from sphinx.errors import ExtensionError

#: table -> key -> one sentence (what the key does, its default); the validator owns names and types
DESCRIBE: dict[str, dict[str, str]] = {
    "tables": {
        "run": "Time, step, output folder and how the run executes.",
        "components": "One sub-table `[components.NAME]` per FMU or block.",
        "connections": "Array of tables `[[connections]]`: which output feeds which input.",
        "events": "Array of tables `[[events]]`: the manipulator, what changes at time t.",
        "record": "alias = \"component.port\": the columns of signals.parquet.",
        "report": "Optional hints for `cosim report` / `cosim compare`: `signal`, `reference`, `noise`, "
                  "`frequencies`, `windows`, `markers`.",
        "system": "Import an SSP; the rest of the file adds to it (see SSP in and out).",
        "identify": "Added by the jitter study: identify the plant before the run, "
                    "for `G0 = \"identified\"`.",
    },
    "run": {
        "name": "Run name (one file-name component); default the file's stem.",
        "start": "Start time in s; default 0.",
        "stop": "Stop time in s, later than start.",
        "step": "Communication step h in s, > 0.",
        "record_every": "Record every k-th step; default 1.",
        "output": "Run folder; default `runs/<name>`; `cosim run --out` overrides.",
        "python_path": "Folders (relative to the scenario) searched for `module:Class` blocks.",
        "engine": "`\"native\"` (default where every component has a native form) or `\"python\"`.",
        "schedule": "`\"gauss-seidel\"` (default: outputs in feedthrough order within a step) "
                    "or `\"jacobi\"` "
                    "(all outputs at t_n first, then all inputs, as fmpy's simulate_ssp).",
        "timeout": "Seconds after which the run is stopped (status `timed out`, rows kept).",
        "tolerance": "Relative tolerance given to every FMU (`fmi2SetupExperiment` / "
                     "`fmi3EnterInitializationMode`; CVode's for Model Exchange); default none.",
        "allow_long": "Needed for more than 1e10 communication steps "
                      "(guards against a typo like step = 1e-300).",
        "realtime": "Pace the loop: simulated time at this factor x wall time (`true`: 1.0; `cosim run "
                    "--realtime [FACTOR]`); default off, the run as fast as it goes. See [Speed](speed.md).",
        "overrun": "A paced step that starts after its deadline is counted and run at once: `\"catch-up\"` "
                   "(default) keeps the schedule, `\"slip\"` moves it by the overrun.",
        "rt_priority": "Ask for `SCHED_FIFO` and `mlockall` in the run's child process; where refused, one "
                       "warning and the run goes on (run.json `rt_priority`).",
    },
    "components": {
        "fmu": "A built-in FMU name (BeamPlant19, NominalPlant3, Disturbance, ...) or a path to a .fmu "
               "relative to this file; exactly one of `fmu` and `block`.",
        "block": "A Python block: Sum, Gain, Delay, AdaptiveController, FixedController, "
                 "CoupledAdaptiveController, or `\"module:Class\"`.",
        "fmi_version": "Built-in FMUs: 2 (default) or 3.",
        "kind": "`\"cs\"` (Co-Simulation, default) or `\"me\"` "
                "(Model Exchange, integrated by the master with CVode).",
        "inputs": "Port alias -> the FMU's variable name (swapping plants).",
        "outputs": "Port alias -> the FMU's variable name.",
        "parameters": "Start values of the FMU, or the block's constructor arguments.",
        "step": "The FMU's own communication step: a whole multiple or divisor of the master step.",
        "tolerance": "The FMU's relative tolerance (overrides `[run] tolerance` and its own default).",
    },
    "connections": {
        "from": "`\"component.port\"` of an output.",
        "to": "`\"component.port\"` of an input (one inbound connection per input).",
        "factor": "Linear transformation (SSP): to = factor * from + offset.",
        "offset": "See factor.",
        "delay": "`true`: a one-step delay that breaks an algebraic loop (Float64 only).",
        "cast": "Number into an integer (or Float32) input: `round` (half away from zero), "
                "`floor`, `ceil`, `trunc`.",
    },
    "events": {
        "time": "When, in s, within [start, stop].",
        "action": "freeze, unfreeze, enable, disable or set.",
        "target": "A component (freeze ... disable) or `\"component.name\"` (set).",
        "value": "For set: a value of the variable's type (an array for an FMI 3 array, whole).",
    },
    "system": {
        "ssp": "The .ssp archive or unpacked SSP folder, relative to this file.",
        "ssv": "Parameter sets (SSV files) applied after the SSD's own bindings.",
        "variant": "Another SSD of the package (file name or name attribute).",
    },
    "identify": {
        "plant": "The FMU component to identify; may be left out when the scenario has exactly one.",
        "input": "Its input port.",
        "output": "Its output port.",
        "order": "Order of the fitted G0.",
        "rel_degree": "Relative degree of the fit, or `\"auto\"`.",
        "band": "Fit band [lo, hi] in rad/s.",
        "measure_band": "Excited band; default [band[0], 0.5 pi / h].",
        "periods": "Periods averaged (their spread gives the standard error).",
        "settle_periods": "Periods discarded first.",
        "n_lines": "Spectral lines of the multisine.",
        "excitation": "Excitation signal (`\"multisine\"`, low crest factor).",
        "rms": "RMS of the excitation.",
        "noise_rms": "RMS of measurement noise added in the experiment.",
        "seed": "Seed of the excitation's phases and the noise.",
        "step": "Communication step of the experiment; default the scenario's.",
        "frequencies": "Disturbance frequencies for the theta* check; default `[report] frequencies`.",
        "N": "Filter order of the check; default the controller's, else 50.",
        "lam": "Laguerre pole of the check; default the controller's.",
        "v0": "Noise bound of eq. (9) in the check.",
    },
}


def _specs() -> dict[str, list[tuple[str, str, str]]]:
    """table -> [(key, type in words, required or default)], from the validators themselves."""
    from cosim.engine.model import plugins, scenario
    from cosim.engine.ssp import SYSTEM_KEYS
    from cosim.study.identify import IDENTIFY_KEYS

    def rows(spec):
        return [(k, scenario._tname(types), "required" if req else "") for k, (types, req) in spec.items()]

    tables = [(k, scenario._TYPE_NAMES[t], "required" if k in ("run", "components") else "")
              for k, t in scenario.TOP_KEYS.items()]
    tables += [(k, "a table", "") for k in plugins.tables()]
    return {
        "tables": tables,
        "run": rows(scenario.RUN_KEYS),
        "components": rows(scenario.COMPONENT_KEYS),
        "connections": rows(scenario.CONNECTION_KEYS),
        "events": rows(scenario.EVENT_KEYS),
        "system": rows(SYSTEM_KEYS),
        "identify": [(k, scenario._tname(t), "" if d is None else f"default {d!r}")
                     for k, (t, d) in IDENTIFY_KEYS.items()],
    }


def check() -> dict[str, list[tuple[str, str, str, str]]]:
    """Every table's rows with descriptions; raises on any key the two sides do not share."""
    out = {}
    for table, rows in _specs().items():
        described = DESCRIBE.get(table, {})
        keys = [k for k, _, _ in rows]
        missing = [k for k in keys if k not in described]
        stale = [k for k in described if k not in keys]
        if missing or stale:
            raise ExtensionError(
                f"docs/_ext/scenario_keys.py [{table}]: the validator accepts keys this reference does not "
                f"describe: {missing}; it describes keys the validator no longer has: {stale}")
        out[table] = [(k, t, r, described[k]) for k, t, r in rows]
    return out


class ScenarioKeys(Directive):
    """``{scenario-keys} TABLE``: the table of keys of one scenario table."""

    required_arguments = 1

    def run(self):
        table = self.arguments[0]
        all_rows = check()
        if table not in all_rows:
            raise self.error(f"scenario-keys: no table {table!r}; one of {sorted(all_rows)}")
        head = ["table" if table == "tables" else "key", "type", "required / default", "what it does"]
        tbl = nodes.table(classes=["scenario-keys"])
        group = nodes.tgroup(cols=4)
        tbl += group
        for width in (2, 2, 2, 6):
            group += nodes.colspec(colwidth=width)
        thead = nodes.thead()
        group += thead
        thead += self._row(head, literal_first=False)
        body = nodes.tbody()
        group += body
        for key, typ, req, text in all_rows[table]:
            body += self._row([key, typ, req, text], literal_first=True)
        return [tbl]

    def _row(self, cells, literal_first):
        row = nodes.row()
        for i, text in enumerate(cells):
            entry = nodes.entry()
            para = nodes.paragraph()
            if i == 0 and literal_first:
                para += nodes.literal(text=text)
            elif i == 3:
                # `code` spans of the description as literals
                for j, part in enumerate(text.split("`")):
                    para += nodes.literal(text=part) if j % 2 else nodes.Text(part)
            else:
                para += nodes.Text(text)
            entry += para
            row += entry
        return row


def setup(app):
    from pygments.lexers.special import TextLexer

    app.add_directive("scenario-keys", ScenarioKeys)
    # ARCHITECTURE.md's ```layers block (read by tests/test_layers.py) is plain text to pygments
    app.add_lexer("layers", TextLexer)
    app.connect("builder-inited", lambda app: check())
    return {"parallel_read_safe": True, "version": "1"}
