"""Write a scenario as an SSP 1.0 package: FMUs, connections, parameters (``cosim export-ssp``).

The package holds ``SystemStructure.ssd`` (one flat system: a component per
FMU, connectors for the connected and output variables, a connection per
scenario connection with ``factor``/``offset`` as ``ssc:LinearTransformation``),
the FMUs under ``resources/`` and every parameter value in
``resources/parameters.ssv``, bound on the root system with hierarchical
names (``dist.omega_1``).  What SSP 1.0 has no element for (the
communication step, ``record_every``, the ``[record]`` aliases and
``[[events]]``) goes into one annotation of the default experiment, which
cosim's import reads back and other tools ignore (SSD: Annotations).

A block is written only if it has an FMU form: ``Sum`` with two inputs and
``Gain`` become the ``Sum2`` FMU (``fmus/c/sum.c``, same arithmetic, bit for
bit).  Other blocks are left out, with the connections, records and events
that touch them; :class:`ExportReport` says which.  A connection with
``delay = true`` has no SSP form and is refused.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

from cosim.engine.errors import UserError
from cosim.engine.fmi.archive import ArchiveInfo, check_fmu_archive
from cosim.engine.model import plugins
from cosim.engine.model.paramcheck import expand_fmu_parameters, resolve_fmu_path
from cosim.engine.model.scenario import Scenario, split_ref
from cosim.engine.ssp.read import ANNOTATION, COSIM_NS, INTEGER, REAL
from cosim.engine.ssp.safexml import NS

_DATE = (1980, 1, 1, 0, 0, 0)


@dataclass
class _Entry:
    info: ArchiveInfo
    kind: str | None
    port_var: dict[str, str]  # scenario port name (alias or variable) -> FMU variable
    parameters: dict[str, Any]
    source: str = ""


@dataclass
class ExportReport:
    """What ``export_ssp`` wrote and what it left out (and why)."""

    path: Path
    components: list[str]
    connections: int
    parameters: int
    left_out: dict[str, str] = field(default_factory=dict)  # component -> why
    dropped: list[str] = field(default_factory=list)  # connections/records/events that touched left-out parts


def _fmu_form(block: str, params: dict[str, Any]) -> tuple[str, dict[str, float], dict[str, str]] | None:
    """(FMU name, its parameters, block port -> FMU variable) of a block with an FMU form, else None."""
    if block == "Sum":
        signs = [float(s) for s in params.get("signs", (1.0, 1.0))]
        if len(signs) == 2:
            return "Sum2", {"k1": signs[0], "k2": signs[1]}, {"in1": "in1", "in2": "in2", "out": "out"}
        if len(signs) == 1:
            return "Sum2", {"k1": signs[0], "k2": 0.0}, {"in1": "in1", "out": "out"}
        return None
    if block == "Gain":
        return "Sum2", {"k1": float(params.get("k", 1.0)), "k2": 0.0}, {"in": "in1", "out": "out"}
    return None


def _port_map(comp: dict[str, Any], info: ArchiveInfo) -> dict[str, str]:
    pv = {v.name: v.name for v in info.model_description.modelVariables}
    for table in ("inputs", "outputs"):
        pv.update(comp.get(table, {}))
    return pv


def _real(x: float) -> str:
    return repr(float(x))  # shortest repr: reads back to the same double


def export_ssp(scenario: Scenario, out: str | Path) -> ExportReport:
    """Write ``scenario`` as an SSP at ``out``; ``UserError`` for what cannot be written at all."""
    out = Path(out)
    src = scenario.source
    entries: dict[str, _Entry] = {}
    left_out: dict[str, str] = {}
    for name, comp in scenario.components.items():
        where = f"{src}: [components.{name}]"
        if "fmu" in comp:
            path = resolve_fmu_path(comp["fmu"], comp, scenario.base, where)
            info = check_fmu_archive(path, where)
            arrays = [v.name for v in info.model_description.modelVariables if getattr(v, "dimensions", None)]
            if arrays:  # SSP 1.0 connectors and parameter values are scalars
                raise UserError(
                    f"{where}: FMU {path.name!r} has FMI 3 array variables ({', '.join(arrays[:4])}); "
                    "export-ssp writes scalar connectors and parameters only (SSP 1.0): run this "
                    "scenario from its TOML file instead."
                )
            params = expand_fmu_parameters(comp, scenario.base, where, None)
            unresolved = [k for k in plugins.fmu_parameters(comp["fmu"])[0] if k in params]
            if unresolved:  # a value only a run makes (G0 = "identified")
                raise UserError(
                    f"{where} key 'parameters.{unresolved[0]}' = {params[unresolved[0]]!r} is made by a "
                    "run; export the scenario with the value that run wrote (a model JSON)."
                )
            entries[name] = _Entry(info, comp.get("kind"), _port_map(comp, info), params)
            continue
        form = _fmu_form(comp["block"], comp["parameters"])
        study_form = plugins.fmu_forms().get(comp["block"])
        if form is None and study_form is not None:
            try:  # a study's block with an FMU of its own (the adaptive controller)
                form = study_form(dict(comp["parameters"]), scenario.run["step"], scenario.base, where)
            except UserError as exc:
                left_out[name] = f"block {comp['block']!r}: {exc}"
                continue
        if form is None:
            left_out[name] = f"block {comp['block']!r} has no FMU form"
            continue
        fmu_name, params, ports = form
        info = check_fmu_archive(resolve_fmu_path(fmu_name, {}, scenario.base, where), where)
        entries[name] = _Entry(info, "cs", ports, params)

    # one resources/ file per distinct FMU
    by_sha: dict[str, str] = {}
    used: set[str] = set()
    for e in entries.values():
        if e.info.sha256 not in by_sha:
            stem, n = e.info.path.stem, 1
            fname = f"resources/{stem}.fmu"
            while fname in used:
                n += 1
                fname = f"resources/{stem}_{n}.fmu"
            used.add(fname)
            by_sha[e.info.sha256] = fname
        e.source = by_sha[e.info.sha256]

    dropped: list[str] = []
    connectors: dict[str, dict[str, str]] = {n: {} for n in entries}  # comp -> variable -> kind

    def var_of(cname: str, port: str) -> str | None:
        e = entries[cname]
        return e.port_var.get(port)

    conns = []
    for i, con in enumerate(scenario.data["connections"]):
        (a, ap), (b, bp) = (
            split_ref(con["from"], scenario.components),
            split_ref(con["to"], scenario.components),
        )
        label = f"[[connections]] #{i + 1} ({con['from']} -> {con['to']})"
        if a not in entries or b not in entries:
            dropped.append(f"{label}: touches {a if a not in entries else b!r}, which is left out")
            continue
        if con.get("delay"):
            raise UserError(
                f"{src}: {label} has delay = true; SSP has no one-step delay element, so the system "
                "cannot be exported as it runs. Remove the delay (or break the loop with a component) first."
            )
        va, vb = var_of(a, ap), var_of(b, bp)
        if va is None or vb is None:
            raise UserError(
                f"{src}: {label}: no variable {ap if va is None else bp!r}; run cosim validate first."
            )
        connectors[a][va] = "output"
        connectors[b][vb] = "input"
        conns.append((a, va, b, vb, float(con.get("factor", 1.0)), float(con.get("offset", 0.0))))
    # every Real output is a connector (tools show and record connectors)
    for name, e in entries.items():
        for v in e.info.model_description.modelVariables:
            if v.causality == "output" and v.type in REAL:
                connectors[name].setdefault(v.name, "output")

    records: dict[str, str] = {}
    for alias, ref in scenario.data["record"].items():
        c, p = split_ref(ref, scenario.components)
        if c not in entries or var_of(c, p) is None:
            dropped.append(
                f"[record] {alias} = {ref!r}: {c!r} is left out"
                if c not in entries
                else f"[record] {alias} = {ref!r}: not an FMU variable"
            )
            continue
        records[alias] = f"{c}.{var_of(c, p)}"
    events = []
    for i, ev in enumerate(scenario.data["events"]):
        target = ev["target"]
        c, p = split_ref(target, scenario.components) if ev["action"] == "set" else (target, "")
        if c not in entries:
            dropped.append(f"[[events]] #{i + 1} ({ev['action']} {target}): {c!r} is left out")
            continue
        events.append({**ev, "target": f"{c}.{var_of(c, p) or p}" if ev["action"] == "set" else c})

    parameters = []
    for name, e in entries.items():
        variables = {v.name: v for v in e.info.model_description.modelVariables}
        for pname, value in e.parameters.items():
            var = variables.get(e.port_var.get(pname, pname))
            if var is None:
                raise UserError(
                    f"{src}: [components.{name}] key 'parameters.{pname}': the FMU has no such variable; "
                    "run cosim validate first."
                )
            parameters.append((f"{name}.{var.name}", var.type, value))

    fmu_files = {f"the FMU of [components.{n}]": e.info.path for n, e in entries.items()}
    _refuse_own_input(out, scenario, fmu_files)  # before anything is written
    ssd = _ssd(scenario, entries, connectors, conns, bool(parameters), records, events)
    ssv = _ssv(scenario.name, parameters)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        _add(z, "SystemStructure.ssd", ssd.encode())
        if parameters:
            _add(z, "resources/parameters.ssv", ssv.encode())
        for sha, fname in sorted(by_sha.items(), key=lambda kv: kv[1]):
            info = next(e.info for e in entries.values() if e.info.sha256 == sha)
            _add(z, fname, info.path.read_bytes())
    tmp.replace(out)
    return ExportReport(out, list(entries), len(conns), len(parameters), left_out, dropped)


def _files_read(scenario: Scenario) -> dict[str, Path]:
    """What the scenario reads, by what it is: its own file and every string of its tables that names
    an existing file (a model JSON, an SSP or SSV of ``[system]``, a user block's module)."""
    from cosim.engine.model.paramcheck import _module_file  # noqa: PLC0415 - the lookup blocks use

    found: dict[str, Path] = {}
    if scenario.source != "<dict>":
        found["the scenario itself"] = Path(scenario.source)
    search = [scenario.base, *(scenario.base / q for q in scenario.run.get("python_path", []))]

    def walk(value: Any, key: str) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(v, f"{key}.{k}" if key else str(k))
        elif isinstance(value, list):
            for i, v in enumerate(value):
                walk(v, f"{key}[{i}]")
        elif isinstance(value, str) and value and "\0" not in value and len(value) < 4096:
            p = Path(value) if Path(value).is_absolute() else scenario.base / value
            try:
                is_file = p.is_file()
            except OSError:  # a name too long to be a path, ...: not a file it reads
                is_file = False
            if is_file:
                found.setdefault(f"a file the scenario reads ({key} = {value!r})", p)
            mod, colon, cls = value.partition(":")
            if key.endswith(".block") and colon and cls:
                f = _module_file(mod, search)
                if f is not None:
                    found.setdefault(f"the module of {key} = {value!r}", f)

    walk(scenario.data, "")
    return found


def _refuse_own_input(out: Path, scenario: Scenario, fmus: dict[str, Path]) -> None:
    """``UserError`` when ``out`` is a folder, or the scenario itself or a file it reads: writing the
    package there would replace the input with a zip (``cosim export-ssp s.toml s.toml``)."""
    if out.is_dir():
        raise UserError(f"cosim export-ssp: {out.resolve()} is a folder; give the .ssp file to write.")
    if not out.exists():
        return
    for what, path in {**fmus, **_files_read(scenario)}.items():  # the most specific name first
        try:
            same = os.path.samefile(out, path)
        except OSError:
            continue
        if same:
            raise UserError(
                f"cosim export-ssp: the output {out.resolve()} is {what}; writing the package there "
                "would replace it. Give another output file (e.g. one ending in .ssp)."
            )


def _add(z: zipfile.ZipFile, name: str, data: bytes) -> None:
    info = zipfile.ZipInfo(name, date_time=_DATE)  # fixed time stamps: the same scenario, the same bytes
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o644 << 16
    z.writestr(info, data)


def _ssd(scenario: Scenario, entries, connectors, conns, has_params: bool, records, events) -> str:
    q = quoteattr
    run = scenario.run
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<ssd:SystemStructureDescription xmlns:ssc="{NS["ssc"]}" xmlns:ssd="{NS["ssd"]}" '
        f'version="1.0" name={q(scenario.name)} generationTool="jitter-cosim cosim export-ssp">',
        f"  <ssd:System name={q(scenario.name)}>",
    ]
    if has_params:
        lines += [
            "    <ssd:ParameterBindings>",
            '      <ssd:ParameterBinding source="resources/parameters.ssv"/>',
            "    </ssd:ParameterBindings>",
        ]
    lines.append("    <ssd:Elements>")
    for name, e in entries.items():
        impl = {"cs": ' implementation="CoSimulation"', "me": ' implementation="ModelExchange"'}.get(
            e.kind or "", ""
        )
        lines.append(
            f'      <ssd:Component name={q(name)} type="application/x-fmu-sharedlibrary" '
            f"source={q(e.source)}{impl}>"
        )
        if connectors[name]:
            lines.append("        <ssd:Connectors>")
            for var, kind in connectors[name].items():
                lines.append(
                    f"          <ssd:Connector name={q(var)} kind={q(kind)}><ssc:Real/></ssd:Connector>"
                )
            lines.append("        </ssd:Connectors>")
        lines.append("      </ssd:Component>")
    lines.append("    </ssd:Elements>")
    if conns:
        lines.append("    <ssd:Connections>")
        for a, va, b, vb, f, o in conns:
            head = (
                f"      <ssd:Connection startElement={q(a)} startConnector={q(va)} "
                f"endElement={q(b)} endConnector={q(vb)}"
            )
            if f == 1.0 and o == 0.0:
                lines.append(head + "/>")
            else:
                lines += [
                    head + ">",
                    f'        <ssc:LinearTransformation factor="{_real(f)}" offset="{_real(o)}"/>',
                    "      </ssd:Connection>",
                ]
        lines.append("    </ssd:Connections>")
    lines.append("  </ssd:System>")
    lines += [
        f'  <ssd:DefaultExperiment startTime="{_real(run["start"])}" stopTime="{_real(run["stop"])}">',
        "    <ssd:Annotations>",
        f'      <ssc:Annotation type="{ANNOTATION}">',
        f'        <cosim:Run xmlns:cosim="{COSIM_NS}" step="{_real(run["step"])}" '
        f'recordEvery="{run["record_every"]}">',
    ]
    for alias, ref in records.items():
        lines.append(f"          <cosim:Record alias={q(alias)} ref={q(ref)}/>")
    for ev in events:
        attrs = f'time="{_real(ev["time"])}" action={q(ev["action"])} target={q(ev["target"])}'
        if "value" in ev:
            v = ev["value"]
            typ = (
                "Boolean"
                if isinstance(v, bool)
                else "Integer"
                if isinstance(v, int)
                else "Real"
                if isinstance(v, float)
                else "String"
            )
            text = str(v).lower() if isinstance(v, bool) else _real(v) if isinstance(v, float) else str(v)
            attrs += f" value={q(text)} type={q(typ)}"
        lines.append(f"          <cosim:Event {attrs}/>")
    if scenario.data.get("report"):  # the hints the summary and the report measure with (windows, ...)
        text = json.dumps(scenario.data["report"], sort_keys=True, allow_nan=False)
        lines.append(f"          <cosim:Report json={q(text)}/>")
    lines += [
        "        </cosim:Run>",
        "      </ssc:Annotation>",
        "    </ssd:Annotations>",
        "  </ssd:DefaultExperiment>",
        "</ssd:SystemStructureDescription>",
        "",
    ]
    return "\n".join(lines)


def _ssv(name: str, parameters: list[tuple[str, str, Any]]) -> str:
    q = quoteattr
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<ssv:ParameterSet xmlns:ssv="{NS["ssv"]}" xmlns:ssc="{NS["ssc"]}" version="1.0" name={q(name)}>',
        "  <ssv:Parameters>",
    ]
    for pname, vtype, value in parameters:
        if vtype in REAL or vtype == "Float32":
            body = f'<ssv:Real value="{_real(value)}"/>'
        elif vtype in INTEGER or vtype == "Enumeration":
            body = f'<ssv:Integer value="{int(value)}"/>'
        elif vtype == "Boolean":
            body = f'<ssv:Boolean value="{"true" if value else "false"}"/>'
        else:
            body = f"<ssv:String value={q(str(value))}/>"
        lines.append(f"    <ssv:Parameter name={q(pname)}>{body}</ssv:Parameter>")
    lines += ["  </ssv:Parameters>", "</ssv:ParameterSet>", ""]
    return "\n".join(lines)


__all__ = ["ExportReport", "export_ssp"]
