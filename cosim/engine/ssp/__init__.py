"""SSP (System Structure and Parameterization): systems of FMUs in, and out, of the engine.

Import: an .ssp archive or unpacked folder becomes the engine's scenario
tables (``read.import_ssp``), so the same System and step plan run it:

- ``cosim run vendor.ssp`` runs the system alone with its default experiment
  (:func:`scenario_dict`);
- a scenario's ``[system] ssp = "vendor.ssp"`` (optional ``ssv = [...]`` and
  ``variant``) imports the system and adds the TOML's own components,
  connections, records and events (:func:`expand_system`).

Export: ``write.export_ssp(scenario, out)`` writes the FMU components,
connections and parameters of a scenario as an .ssp (``cosim export-ssp``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cosim.engine.errors import UserError
from cosim.engine.model.suggest import did_you_mean
from cosim.engine.ssp.package import SSD
from cosim.engine.ssp.read import Imported, import_ssp

#: [system] keys a scenario may give -> (types, required)
SYSTEM_KEYS = {"ssp": ((str,), True), "ssv": ((list,), False), "variant": ((str,), False)}
#: a system without a DefaultExperiment runs from start to start + DEFAULT_SPAN s in steps of
#: DEFAULT_SPAN * DEFAULT_STEP_FRACTION, as fmpy.ssp.simulate_ssp does
DEFAULT_SPAN = 1.0
DEFAULT_STEP_FRACTION = 1e-2


def is_ssp(path: str | Path) -> bool:
    """An .ssp file or a folder with ``SystemStructure.ssd`` (what ``cosim run`` takes besides TOML)."""
    p = Path(path)
    return p.suffix.lower() == ".ssp" or (p.is_dir() and (p / SSD).is_file())


def scenario_dict(path: str | Path) -> dict[str, Any]:
    """The scenario of ``cosim run vendor.ssp``: the system alone, with its default experiment."""
    p = Path(path)
    return {"run": {"name": p.stem if p.suffix else p.name}, "system": {"ssp": str(p)}}


def expand_system(d: dict[str, Any], source: str, base: Path) -> dict[str, Any]:
    """Replace a scenario's ``[system]`` table by the imported components, connections, records and events.

    The imported components come first (SSD names, nested systems as
    ``sub.plant``); the TOML's components, connections, events follow.  A TOML
    component with an imported name may give only ``parameters`` (they
    override the SSP's values).  ``[run]`` keys the TOML leaves out come from
    the SSP's default experiment; ``[record]`` defaults to the SSP's outputs.
    The table is rewritten to say what was imported, and a table that already
    says so is left alone, so re-validating a scenario does not import twice.
    """
    sysd = d.get("system")
    if not isinstance(sysd, dict):
        raise UserError(f"{source}: [system] must be a table, got {sysd!r}.")
    if "imported" in sysd:
        return d
    where = f"{source}: [system]"
    for key, value in sysd.items():
        if key not in SYSTEM_KEYS:
            raise UserError(f"{where} key {key!r}: unknown key{did_you_mean(key, SYSTEM_KEYS)}")
        if not isinstance(value, SYSTEM_KEYS[key][0]):
            raise UserError(
                f"{where} key {key!r}: must be {'a string' if key != 'ssv' else 'an array of paths'}, "
                f"got {value!r}."
            )
    if "ssp" not in sysd:
        raise UserError(f"{where}: missing required key 'ssp' (the .ssp file or SSP folder to import).")
    for s in sysd.get("ssv", []):
        if not isinstance(s, str):
            raise UserError(f"{where} key 'ssv': every entry must be a path (string), got {s!r}.")

    def resolve(p: str) -> Path:
        q = Path(p)
        return q if q.is_absolute() else base / q

    path = resolve(sysd["ssp"])
    ssv = [resolve(s) for s in sysd.get("ssv", [])]
    imp: Imported = import_ssp(path, ssv, sysd.get("variant"), where)
    comps = d.get("components", {})
    if not isinstance(comps, dict):
        raise UserError(f"{source}: [components] must be a table, got {comps!r}.")
    merged = dict(imp.components)
    for name, c in comps.items():
        if name in merged:
            if isinstance(c, dict) and set(c) <= {"parameters"} and isinstance(c.get("parameters", {}), dict):
                merged[name] = {
                    **merged[name],
                    "parameters": {**merged[name]["parameters"], **c.get("parameters", {})},
                }
                continue
            raise UserError(
                f"{source}: [components.{name}]: {name!r} is a component of the imported SSP {str(path)!r}; "
                "choose another name, or give only its 'parameters' to override the SSP's values."
            )
        merged[name] = c
    d["components"] = merged
    for key, extra in (("connections", imp.connections), ("events", imp.events)):
        mine = d.get(key, [])
        if isinstance(mine, list):  # anything else is reported by the scenario's own validation
            d[key] = extra + mine
    run = d.setdefault("run", {})
    notes = list(imp.notes)
    if isinstance(run, dict):
        for key, value in imp.run.items():
            run.setdefault(key, value)
        # fmpy's simulate_ssp defaults (stop 1 s, step a hundredth of it); OMSimulator's are the same
        start = run.get("start", 0.0)
        if "stop" not in run and isinstance(start, int | float):
            run["stop"] = start + DEFAULT_SPAN
            notes.append(f"the SSP has no DefaultExperiment stopTime: stop = start + {DEFAULT_SPAN:g} s "
                         "(fmpy's default); give [run] stop to choose")
        numbers = isinstance(run.get("stop"), int | float) and isinstance(start, int | float)
        if "step" not in run and numbers:
            run["step"] = (run["stop"] - start) * DEFAULT_STEP_FRACTION
            notes.append(f"neither the SSP nor its FMUs give a step size: step = (stop - start) / "
                         f"{1 / DEFAULT_STEP_FRACTION:g} = {run['step']:g} s (fmpy's default); "
                         "give [run] step to choose")
    if "record" not in d:
        d["record"] = dict(imp.record)
    if "report" not in d and imp.report:
        d["report"] = dict(imp.report)
    d["system"] = {
        "ssp": str(path),
        "ssv": [str(p) for p in ssv],
        "variant": imp.variant,
        "imported": list(imp.components),
        "unmatched": imp.unmatched,
        "notes": notes,  # what was read leniently or defaulted (one line each)
    }
    return d


__all__ = ["SYSTEM_KEYS", "expand_system", "import_ssp", "is_ssp", "scenario_dict"]
