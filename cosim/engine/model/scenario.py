"""Scenario files: parse a TOML scenario, validate its structure, and the plain ``Scenario`` object.

Structural checks happen here (known tables and keys, value types, required
keys); checks that need the FMUs (variable names, step sizes, the
feedthrough graph) happen in ``cosim.engine.model.system``.  Every message names the file,
the table and the key, and suggests the closest valid name.
"""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path
from typing import Any

from cosim.engine.errors import UserError
from cosim.engine.model import plugins
from cosim.engine.model.suggest import did_you_mean

NUM = (int, float)

#: table -> key -> (types, required)
RUN_KEYS = {
    "name": ((str,), False),
    "start": (NUM, False),
    "stop": (NUM, True),
    "step": (NUM, True),
    "record_every": ((int,), False),
    "output": ((str,), False),
    # folders (relative to the scenario's) put on the import path for "module:Class" blocks
    "python_path": ((list,), False),
    "engine": ((str,), False),   # "native" | "python" (default: native where possible)
    # "gauss-seidel" (default: outputs in feedthrough order within a step) | "jacobi" (cosim.engine.step.plan)
    "schedule": ((str,), False),
    # seconds after which the run is stopped (status "timed out", rows kept)
    "timeout": (NUM, False),
    # more than MAX_STEPS communication steps are refused unless this is true
    "allow_long": ((bool,), False),
    # relative tolerance of every FMU (over their DefaultExperiment's; FMUComponent.resolve_tolerance)
    "tolerance": (NUM, False),
    # pace the loop: simulated time at this factor x wall time (true: 1.0); cosim.engine.step.pacing
    "realtime": ((int, float, bool), False),
    # a step that starts after its deadline: "catch-up" (keep the schedule) | "slip" (move it)
    "overrun": ((str,), False),
    # ask for SCHED_FIFO and locked memory in the run's child process (one warning where refused)
    "rt_priority": ((bool,), False),
}
#: the values of ``[run] overrun`` (cosim.engine.step.pacing)
OVERRUN_POLICIES = ("catch-up", "slip")
SCHEDULES = ("gauss-seidel", "jacobi")
#: a run of more steps than this needs ``[run] allow_long = true`` (a typo such as step = 1e-300)
MAX_STEPS = 10**10
#: longest run name in bytes (it names the run folder: a file-name component)
MAX_NAME_BYTES = 255
COMPONENT_KEYS = {
    "fmu": ((str,), False),
    "block": ((str,), False),
    "fmi_version": ((int,), False),
    "kind": ((str,), False),
    "inputs": ((dict,), False),
    "outputs": ((dict,), False),
    "parameters": ((dict,), False),
    "step": (NUM, False),  # an FMU's own communication step (cosim.engine.fmi.fmu.FMUComponent.resolve_step)
    "tolerance": (NUM, False),  # the FMU's relative tolerance (overrides [run] tolerance and its own default)
}
CONNECTION_KEYS = {
    "from": ((str,), True),
    "to": ((str,), True),
    "factor": (NUM, False),
    "offset": (NUM, False),
    "delay": ((bool,), False),
    "cast": ((str,), False),  # Real -> integer input: round | floor | ceil | trunc (model.system)
}
EVENT_KEYS = {
    "time": (NUM, True),
    "action": ((str,), True),
    "target": ((str,), True),
    "value": ((int, float, bool, str, list), False),  # list: an FMI 3 array, whole
}
TOP_KEYS = {
    "run": dict,
    "components": dict,
    "connections": list,
    "events": list,
    "record": dict,
    "report": dict,
    "system": dict,
}
ACTIONS = ("set", "freeze", "unfreeze", "enable", "disable")
_TYPE_NAMES = {
    str: "a string",
    int: "an integer",
    float: "a number",
    bool: "true/false",
    dict: "a table",
    list: "an array",
}


def _tname(types: tuple[type, ...]) -> str:
    if types == NUM:
        return "a number"
    return " or ".join(_TYPE_NAMES.get(t, t.__name__) for t in types)


class Scenario:
    """A co-simulation scenario: a plain, editable object (build it in code or load it from TOML).

    Create one with ``cosim.load_scenario(path)`` or ``Scenario.from_dict(d)``;
    derive changed ones with :meth:`set` and :meth:`add_event`, which check at once
    and return a new scenario (this one is unchanged), so calls chain; run it with ``cosim.simulate``.

    Parameters
    ----------
    data : dict
        The scenario in the TOML layout (tables ``run``, ``components``,
        ``connections``, ``events``, ``record``, ``report``); validated (a copy
        is kept).
    source : str, default "<dict>"
        Where it came from, for error messages (a file name).
    base : path, optional
        The folder relative paths (FMU files, model JSON files) are resolved
        against; default: the folder of ``source``, else the current folder.

    Attributes
    ----------
    data : dict
        The validated scenario, defaults filled in.
    source : str
    base : pathlib.Path

    Raises
    ------
    UserError
        A structural problem, naming the source, table and key.
    """

    def __init__(self, data: dict[str, Any], source: str = "<dict>", base: Path | None = None) -> None:
        self.source = source
        self.base = (
            Path(base)
            if base is not None
            else (Path(source).resolve().parent if source != "<dict>" else Path.cwd())
        )
        data = copy.deepcopy(data)
        if isinstance(data, dict) and "system" in data:  # an imported SSP: its components become ours
            from cosim.engine.ssp import expand_system

            data = expand_system(data, source, self.base)
        self.data = _validate(data, source)

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "<dict>", base: Path | None = None) -> Scenario:
        """A scenario from a dict in the TOML layout (validated).

        Parameters
        ----------
        d : dict
            Tables ``run``, ``components``, ``connections``, ``events``, ``record``, ``report``.
        source : str, default "<dict>"
            Name used in error messages.
        base : path, optional
            The folder relative paths are resolved against (default: the current folder).

        Returns
        -------
        Scenario
        """
        return cls(d, source, base)

    def to_dict(self) -> dict[str, Any]:
        """A deep copy of the validated scenario dict (TOML layout, defaults filled in).

        Returns
        -------
        dict
        """
        return copy.deepcopy(self.data)

    def copy(self) -> Scenario:
        """An independent copy (same source and base folder).

        Returns
        -------
        Scenario
        """
        return Scenario(self.data, self.source, self.base)

    def set(self, dotted: str, value: Any) -> Scenario:
        """A new scenario with one value changed and checked at once: ``"run.stop"``, ``"ctrl.N"``.

        For a component, a component key (``fmu``, ``block``, ``fmi_version``,
        ``kind``) is set directly; any other name is a parameter, checked
        against the FMU's ``modelDescription.xml`` (a variable that may be
        set, a value of its type) or the block's constructor (a parameter of
        that name, a value of its annotated type), with a did-you-mean.  No
        model code runs.  Like pandas' methods, ``set`` leaves this scenario
        unchanged, so calls chain: ``sc.set("ctrl.N", 30).set("run.stop", 8)``.

        Parameters
        ----------
        dotted : str
            ``"run.<key>"`` or ``"<component>.<name>"``.
        value
            The new value (a number, string, boolean or list, as in TOML).

        Returns
        -------
        Scenario
            A new scenario (same source and base folder).

        Raises
        ------
        UserError
            No such component, run key or parameter (with a did-you-mean), a
            value of the wrong type, or the changed scenario is invalid.
        """
        comp, key = split_ref(dotted, self.components)
        if not key:
            raise UserError(f"{self.source}: cannot set {dotted!r}: use component.name (or run.key).")
        d = self.to_dict()
        where = f"{self.source}: cannot set {dotted!r}"
        if comp == "run":
            if key not in RUN_KEYS:
                raise UserError(f"{where}: [run] has no key {key!r}{did_you_mean(key, RUN_KEYS)}")
            d.setdefault("run", {})[key] = value
        else:
            comps = d.get("components", {})
            if comp not in comps:
                raise UserError(f"{where}: no component {comp!r}{did_you_mean(comp, list(comps) + ['run'])}")
            if key in COMPONENT_KEYS and key not in ("inputs", "outputs", "parameters"):
                comps[comp][key] = value
            else:
                from cosim.engine.model.paramcheck import check_parameter

                search = [self.base, *(self.base / q for q in self.run.get("python_path", []))]
                check_parameter(comp, comps[comp], key, [value], self.base, where, search=search)
                comps[comp].setdefault("parameters", {})[key] = value
        new = object.__new__(Scenario)
        new.source, new.base, new.data = self.source, self.base, _validate(d, self.source)
        return new

    def add_event(self, time: float, action: str, target: str, value: Any = None) -> Scenario:
        """A new scenario with one more event (an ``[[events]]`` entry), checked at once.

        Parameters
        ----------
        time : float
            When, in simulated seconds (within ``[run] start`` .. ``stop``).
        action : str
            ``"set"`` (a variable or parameter), ``"freeze"`` / ``"unfreeze"``
            (stop/resume adapting), ``"enable"`` / ``"disable"`` (a controller).
        target : str
            ``"component.variable"`` for ``"set"``, else the component name.
        value : optional
            The value for ``"set"``.

        Returns
        -------
        Scenario
            A new scenario; this one is unchanged (as :meth:`set`).

        Raises
        ------
        UserError
            An unknown action (with a did-you-mean), a time outside the run, a
            ``"set"`` without a value or with a malformed target.
        """
        event: dict[str, Any] = {"time": time, "action": action, "target": target}
        if value is not None:
            event["value"] = value
        d = self.to_dict()
        d.setdefault("events", []).append(event)
        new = object.__new__(Scenario)
        new.source, new.base, new.data = self.source, self.base, _validate(d, self.source)
        return new

    # convenient read access
    @property
    def run(self) -> dict[str, Any]:
        """The ``[run]`` table (``name``, ``start``, ``stop``, ``step``, ``record_every``, ``output``)."""
        return self.data["run"]

    @property
    def name(self) -> str:
        """The scenario's name (``[run] name``, default: the file name)."""
        return self.run["name"]

    @property
    def components(self) -> dict[str, dict[str, Any]]:
        """Component name -> its table (``fmu`` or ``block``, ``parameters``, ...)."""
        return self.data["components"]

    def __repr__(self) -> str:
        return f"Scenario({self.name!r}, components={list(self.components)}, source={self.source!r})"


def load_scenario(path: str | Path) -> Scenario:
    """Read and structurally validate a TOML scenario file (``UserError`` on any problem).

    Parameters
    ----------
    path : str or path
        The scenario file.

    Returns
    -------
    Scenario
    """
    path = Path(path)
    from cosim.engine.ssp import is_ssp, scenario_dict

    if is_ssp(path):  # an SSP alone: its system with its default experiment
        # the .ssp absolute: the table names it relative to its own folder otherwise (runs/x/a.ssp twice)
        return Scenario(scenario_dict(path.resolve()), str(path), path.resolve().parent)
    data = read_toml(path, "scenario file")
    try:
        return Scenario(data, str(path), path.resolve().parent)
    except RecursionError:
        raise UserError(f"{path}: tables or arrays nested too deeply to be a scenario.") from None


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """A TOML file as a dict; ``UserError`` naming the file for every way reading it can fail.

    Parameters
    ----------
    path
        The file.
    what
        What it should be ("scenario file", "sweep file"), for the messages.
    """
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{what} {str(path)!r} is a folder, not a file.")
    if not path.exists():
        raise UserError(f"{what} {str(path)!r} does not exist.")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise UserError(f"{what} {str(path)!r} cannot be read: {exc.strerror}.") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UserError(
            f"{path}: not a text file (byte {exc.start} is not UTF-8); a {what} is TOML text."
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML: {exc}.") from None
    except RecursionError:
        raise UserError(f"{path}: tables or arrays nested too deeply.") from None


def _check_name(name: str, source: str) -> None:
    """A run name names its folder: one file-name component, not too long, no path."""
    where = f"{source}: [run] key 'name'"
    if not name or name in (".", "..") or "/" in name or "\\" in name or "\0" in name:
        raise UserError(
            f"{where}: {name!r} must be a plain name (no '/', '\\' or '..'); it names the run folder."
        )
    if len(name.encode()) > MAX_NAME_BYTES:
        raise UserError(
            f"{where}: {len(name)} characters is too long for a folder name (at most {MAX_NAME_BYTES} bytes)."
        )


def _check_table(tbl: dict[str, Any], spec: dict[str, tuple[tuple[type, ...], bool]], where: str) -> None:
    for key, value in tbl.items():
        if key not in spec:
            raise UserError(f"{where} key {key!r}: unknown key{did_you_mean(key, spec)}")
        types, _ = spec[key]
        if isinstance(value, bool) and bool not in types:
            ok = False
        else:
            ok = isinstance(value, types)
        if not ok:
            raise UserError(f"{where} key {key!r}: must be {_tname(types)}, got {value!r}.")
    for key, (_, required) in spec.items():
        if required and key not in tbl:
            raise UserError(f"{where}: missing required key {key!r}.")


#: the communication step must be at least this many units in the last place of the run's times
TIME_ULPS = 1024


def _check_time_resolution(run: dict[str, Any], source: str) -> None:
    """Refuse a step too fine for float64 times at the run's magnitude (``t = start + n h``).

    Below about one unit in the last place of ``max(|start|, |stop|)`` successive times coincide (the
    recorder would drop the repeated ones); below :data:`TIME_ULPS` of them each time is off by more
    than 0.1 % of a step.
    """
    ulp = math.ulp(max(abs(run["start"]), abs(run["stop"])))
    if run["step"] < TIME_ULPS * ulp:
        raise UserError(
            f"{source}: [run] key 'step': {run['step']:g} s is below the resolution of the run's times "
            f"(float64 resolves {ulp:.3g} s at t = {max(abs(run['start']), abs(run['stop'])):g} s; "
            f"the step must be at least {TIME_ULPS * ulp:.3g} s); choose a larger step or a start nearer 0."
        )


def _validate(d: dict[str, Any], source: str) -> dict[str, Any]:
    if not isinstance(d, dict):
        raise UserError(f"{source}: a scenario must be a table/dict, got {type(d).__name__}.")
    for key, value in d.items():
        extra = plugins.tables()
        if key not in TOP_KEYS and key not in extra:
            raise UserError(f"{source}: unknown table [{key}]{did_you_mean(key, [*TOP_KEYS, *extra])}")
        if not isinstance(value, TOP_KEYS.get(key, dict)):
            kind = _TYPE_NAMES[TOP_KEYS.get(key, dict)]
            raise UserError(f"{source}: [{key}] must be {kind}, got {value!r}.")
    if "run" not in d:
        raise UserError(f"{source}: missing [run] table (with at least stop and step).")
    run = d["run"]
    _check_table(run, RUN_KEYS, f"{source}: [run]")
    run.setdefault("name", Path(source).stem if source != "<dict>" else "scenario")
    run.setdefault("start", 0.0)
    run.setdefault("record_every", 1)
    run.setdefault("output", f"runs/{run['name']}")
    _check_name(run["name"], source)
    try:
        run["start"], run["stop"], run["step"] = float(run["start"]), float(run["stop"]), float(run["step"])
    except OverflowError:  # an integer beyond any float
        raise UserError(f"{source}: [run] start, stop and step must be finite numbers of seconds.") from None
    for key in ("start", "stop", "step"):
        if not math.isfinite(run[key]):
            raise UserError(
                f"{source}: [run] key {key!r}: must be a finite number of seconds, got {run[key]}."
            )
    if "timeout" in run and not (math.isfinite(run["timeout"]) and run["timeout"] > 0):
        raise UserError(f"{source}: [run] key 'timeout': must be a positive number of seconds.")
    if run["step"] <= 0:
        raise UserError(
            f"{source}: [run] key 'step': the communication step must be > 0, got {run['step']!r}."
        )
    if run["stop"] <= run["start"]:
        raise UserError(f"{source}: [run] key 'stop': must be later than start ({run['start']}).")
    if run["record_every"] < 1:
        raise UserError(f"{source}: [run] key 'record_every': must be >= 1.")
    steps = (run["stop"] - run["start"]) / run["step"]
    if not (steps <= MAX_STEPS or run.get("allow_long", False)):
        raise UserError(
            f"{source}: [run] key 'step': {run['step']:g} s makes {steps:.3g} communication steps, more "
            f"than {MAX_STEPS:.0e}; check step and stop, or set [run] allow_long = true."
        )
    _check_time_resolution(run, source)  # also makes steps finite
    if run["record_every"] > max(1, round(steps)):
        # beyond the run it records the first point only; beyond 64 bits the C loop would wrap it
        raise UserError(
            f"{source}: [run] key 'record_every': {run['record_every']} is more than the run's "
            f"{round(steps)} communication steps; choose at most {max(1, round(steps))}."
        )
    if not all(isinstance(p, str) for p in run.get("python_path", [])):
        raise UserError(f"{source}: [run] key 'python_path': must be an array of folder names (strings).")
    if run.get("engine", "native") not in ("native", "python"):
        raise UserError(
            f"{source}: [run] key 'engine': must be \"native\" or \"python\", got {run['engine']!r}."
        )
    if run.get("schedule", SCHEDULES[0]) not in SCHEDULES:
        raise UserError(
            f"{source}: [run] key 'schedule': must be \"gauss-seidel\" or \"jacobi\", got {run['schedule']!r}"
            f"{did_you_mean(str(run['schedule']), SCHEDULES)}"
        )
    rt = run.get("realtime", False)
    if not isinstance(rt, bool) and not (math.isfinite(rt) and rt > 0):
        raise UserError(f"{source}: [run] key 'realtime': must be a positive factor (1.0: simulated time at "
                        f"wall-clock speed) or true/false, got {rt!r}.")
    if run.get("overrun", OVERRUN_POLICIES[0]) not in OVERRUN_POLICIES:
        raise UserError(
            f"{source}: [run] key 'overrun': must be \"catch-up\" or \"slip\", got {run['overrun']!r}"
            f"{did_you_mean(str(run['overrun']), OVERRUN_POLICIES)}"
        )
    comps = d.setdefault("components", {})
    if not comps:
        raise UserError(f"{source}: no [components.<name>] table; a scenario needs at least one component.")
    for name, comp in comps.items():
        where = f"{source}: [components.{name}]"
        # names may contain '.' (an imported SSP's nested systems: "sub.plant"), but no name may be
        # another's prefix before a '.', so "component.port" references stay unambiguous
        if any(o.startswith(name + ".") for o in comps):
            raise UserError(f"{where}: the name is ambiguous next to the component(s) it prefixes or extends "
                            "with a '.'; rename one of them.")
        if not isinstance(comp, dict):
            raise UserError(f"{where}: must be a table, got {comp!r}.")
        _check_table(comp, COMPONENT_KEYS, where)
        if ("fmu" in comp) == ("block" in comp):
            raise UserError(
                f"{where}: needs exactly one of 'fmu' (an FMU name or file) or 'block' (a Python block)."
            )
        if comp.get("fmi_version", 2) not in (2, 3):
            raise UserError(f"{where} key 'fmi_version': must be 2 or 3, got {comp['fmi_version']!r}.")
        if comp.get("kind", "cs") not in ("cs", "me"):
            raise UserError(f'{where} key \'kind\': must be "cs" or "me", got {comp["kind"]!r}.')
        for tbl in ("inputs", "outputs"):
            for alias, var in comp.get(tbl, {}).items():
                if not isinstance(var, str):
                    raise UserError(
                        f"{where} key '{tbl}.{alias}': must be a variable name (string), got {var!r}."
                    )
        comp.setdefault("parameters", {})
    for i, con in enumerate(d.setdefault("connections", [])):
        where = f"{source}: [[connections]] #{i + 1}"
        if not isinstance(con, dict):
            raise UserError(f"{where}: must be a table.")
        _check_table(con, CONNECTION_KEYS, where)
        for key in ("from", "to"):
            _split_ref(con[key], where, key)
        for key in ("factor", "offset"):
            if key in con and not math.isfinite(con[key]):
                raise UserError(f"{where} key {key!r}: must be a finite number, got {con[key]!r}.")
    for i, ev in enumerate(d.setdefault("events", [])):
        where = f"{source}: [[events]] #{i + 1}"
        if not isinstance(ev, dict):
            raise UserError(f"{where}: must be a table.")
        _check_table(ev, EVENT_KEYS, where)
        if ev["action"] not in ACTIONS:
            raise UserError(
                f"{where} key 'action': unknown action {ev['action']!r}{did_you_mean(ev['action'], ACTIONS)}"
            )
        if ev["action"] == "set":
            _split_ref(ev["target"], where, "target")
            if "value" not in ev:
                raise UserError(f"{where}: action \"set\" needs a 'value'.")
        if not (run["start"] <= ev["time"] <= run["stop"]):
            raise UserError(
                f"{where} key 'time': {ev['time']} is outside the run [{run['start']}, {run['stop']}]."
            )
    for alias, ref in d.setdefault("record", {}).items():
        where = f"{source}: [record]"
        if alias == "time":
            raise UserError(f"{where} key 'time': 'time' is always recorded; choose another alias.")
        if not isinstance(ref, str):
            raise UserError(f'{where} key {alias!r}: must be "component.port", got {ref!r}.')
        _split_ref(ref, where, alias)
    for name, table in plugins.tables().items():
        if name in d and table.check is not None:
            table.check(d, source)
    return d


def _split_ref(ref: str, where: str, key: str) -> tuple[str, str]:
    comp, dot, port = ref.partition(".")
    if not dot or not comp or not port:
        raise UserError(f'{where} key {key!r}: {ref!r} must be "component.port".')
    return comp, port


def split_ref(ref: str, components=()) -> tuple[str, str]:
    """``"component.port"`` -> (component, port); the longest name of ``components`` that prefixes
    ``ref`` before a '.' wins (imported SSP components are named like ``sub.plant``), else the first '.'."""
    best = ""
    for name in components:
        if len(name) > len(best) and ref.startswith(name + "."):
            best = name
    if best:
        return best, ref[len(best) + 1 :]
    comp, _, port = ref.partition(".")
    return comp, port
