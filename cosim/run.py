"""Run a scenario: build the system, drive the compiled step plan, write the run folder.

``run_scenario(scenario, out_dir=None, progress=False) -> RunResult`` never
raises for a simulation failure (status ``"failed"``, the FMU's message in
``message``, results so far in ``signals.parquet``); bad input raises
``cosim.errors.UserError`` before anything runs.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import platform
import signal
import sys
import threading
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from cosim.errors import SimulationError, UserError
from cosim.fmu import FMUComponent
from cosim.master import Plan, StepFailure, describe_failure
from cosim.recorder import Recorder
from cosim.scenario import Scenario, load_scenario, split_ref
from cosim.system import System, build_system

#: steps per call into the compiled loop between progress updates
_CHUNK = 20000
_PACKAGES = ("fmpy", "numpy", "scipy", "control", "pandas", "pyarrow", "numba", "pythonfmu")


@dataclass
class RunResult:
    status: str  # "ok" | "failed" | "interrupted"
    out_dir: Path
    message: str
    wall_time: float
    steps: int


def versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for p in _PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            pass
    return out


def _identify(scenario: Scenario, out_dir: Path) -> Path | None:
    if "identify" not in scenario.data:
        return None
    try:
        from cosim.identify import identify_for_scenario
    except ImportError:
        raise UserError(
            f"{scenario.source}: [identify] needs cosim.identify, which is not available in this build."
        ) from None
    return Path(identify_for_scenario(scenario, out_dir))


def run_scenario(
    scenario: Scenario | str | Path, out_dir: str | Path | None = None, progress: bool = False
) -> RunResult:
    """Run ``scenario`` and write ``signals.parquet`` and ``run.json`` into ``out_dir``.

    Parameters
    ----------
    scenario
        A ``Scenario`` or a path to a TOML scenario file.
    out_dir
        The run folder; default: the scenario's ``[run] output`` (relative to the current directory).
    progress
        Show a tqdm progress bar.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    out = Path(out_dir if out_dir is not None else scenario.run["output"])
    out.mkdir(parents=True, exist_ok=True)
    identified = _identify(scenario, out)
    system = build_system(scenario, identified)
    try:
        probe_steps(system)
        return _simulate(system, out, progress, identified)
    finally:
        system.free()


def validate_scenario(scenario: Scenario | str | Path) -> System:
    """All checks of a run, no run: structure, FMU archives, variables, graph, step size (probed)."""
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    identified = None
    if "identify" in scenario.data and any(
        c.get("parameters", {}).get("G0") == "identified" for c in scenario.components.values()
    ):
        # the identified model does not exist before the run: validate against the nominal G0 instead
        scenario = scenario.copy()
        for name, c in scenario.components.items():
            if c.get("parameters", {}).get("G0") == "identified":
                scenario.set(f"{name}.G0", "NominalPlant3")
    system = build_system(scenario, identified)
    try:
        probe_steps(system)
    finally:
        system.free()
    return system


def probe_steps(system: System) -> None:
    """Ask each Co-Simulation FMU (a separate, throw-away instance) to take one step of size h.

    FMI 2.0 has no attribute that declares the step sizes an FMU accepts, so
    the honest check is to try: an FMU that refuses h with error/discard is
    reported as bad input (exit 2) before the run starts.
    """
    run = system.scenario.run
    for name, c in system.fmus().items():
        if c.kind != "cs" or getattr(c.md.coSimulation, "canBeInstantiatedOnlyOncePerProcess", False):
            continue  # ME steps are the master's; a once-per-process FMU cannot have a throw-away twin
        probe = FMUComponent(name, c.info, "cs", None, None, c.parameters, c.where)
        try:
            probe.instantiate(run["start"], run["stop"], instance_name=f"{name}_probe")
            args = (True, *probe.do_args) if probe.fmi3 else (1,)
            s = probe.raw_do(probe.handle, run["start"], run["step"], *args)
            if s > 1:
                raise UserError(
                    f"{c.where}: the FMU refuses the communication step [run] step = {run['step']:g} s "
                    f"(fmiDoStep returned status {s}){probe.last_log()}. Choose a step size it "
                    "accepts."
                )
        except SimulationError as exc:
            raise UserError(
                f"{c.where}: the FMU cannot be initialized with these parameters: {exc}"
            ) from None
        finally:
            probe.free()


def _simulate(system: System, out: Path, progress: bool, identified: Path | None) -> RunResult:
    scenario = system.scenario
    run = scenario.run
    t0, h, k = run["start"], run["step"], run["record_every"]
    n_total = int(round((run["stop"] - t0) / h))
    aliases = list(scenario.data["record"])
    started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    recorder = Recorder(out / "signals.parquet", aliases)
    plan = Plan(system, recorder)
    events: dict[int, list[dict[str, Any]]] = {}
    for ev in scenario.data["events"]:
        events.setdefault(int(round((ev["time"] - t0) / h)), []).append(ev)
    status, message, n_done = "ok", "", 0
    tic = time.perf_counter()
    bar = None
    r = 0
    old_term = _trap_sigterm()
    try:
        for c in system.fmus().values():
            c.instantiate(t0, run["stop"])
        plan.bind()
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=n_total, unit="step", unit_scale=True, leave=False, disable=None)
        cap = recorder.capacity
        n = 0
        stops = sorted(set(events) | {n_total})
        while n <= n_total:
            for ev in events.get(n, ()):
                _apply_event(system, ev)
            if n == n_total:
                if r >= cap:
                    recorder.flush(r)
                    r = 0
                if n_total % k == 0:
                    r = plan.final_point(n, r)
                n_done = n
                break
            nxt = min(s for s in stops if s > n)
            first_rec = -(-n // k)  # ceil(n / k): index of the next recorded point
            n1 = min(nxt, n + _CHUNK, (first_rec + cap - r) * k)
            if n1 <= n:
                recorder.flush(r)
                r = 0
                continue
            r = plan.run_steps(n, n1, r)
            if bar is not None:
                bar.update(n1 - n)
            n = n1
            n_done = n
            if r >= cap:
                recorder.flush(r)
                r = 0
    except StepFailure as exc:
        r = getattr(exc, "cosim_rows", r)
        n_done = getattr(exc, "cosim_step", n_done)
        status, message = "failed", describe_failure(system, plan.names, exc)
    except SimulationError as exc:
        status, message = "failed", str(exc)
    except KeyboardInterrupt as exc:
        r = getattr(exc, "cosim_rows", r)
        n_done = getattr(exc, "cosim_step", n_done)
        status, message = "interrupted", f"interrupted at t = {t0 + n_done * h:.9g} s"
    except Exception as exc:  # a block raising, a solver error: the run failed, results so far are kept
        r = getattr(exc, "cosim_rows", r)
        n_done = getattr(exc, "cosim_step", n_done)
        status, message = "failed", f"{type(exc).__name__} at t = {t0 + n_done * h:.9g} s: {exc}"
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
        if bar is not None:
            bar.close()
        try:
            recorder.flush(r)
        finally:
            recorder.close()
        system.free()
    wall = time.perf_counter() - tic
    _write_run_json(out, system, status, message, wall, n_done, started, identified)
    return RunResult(status, out, message, wall, n_done)


def _trap_sigterm():
    """Turn SIGTERM (a killed worker, a timeout) into KeyboardInterrupt so the results so far are kept."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise KeyboardInterrupt("SIGTERM")

    return signal.signal(signal.SIGTERM, handler)


def _apply_event(system: System, ev: dict[str, Any]) -> None:
    if ev["action"] == "set":
        cname, var = split_ref(ev["target"])
        c = system.components[cname]
        if isinstance(c, FMUComponent):
            try:
                c.set_value(var, ev["value"])
            except Exception as exc:
                raise SimulationError(
                    f"event at t = {ev['time']}: setting {ev['target']} = {ev['value']!r} "
                    f"failed ({exc}){c.last_log()}"
                ) from None
        elif hasattr(c, "set"):
            c.set(var, ev["value"])
        else:
            setattr(c, var, ev["value"])
    else:
        getattr(system.components[ev["target"]], ev["action"])()


def _jsonable(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    return x


def _write_run_json(
    out: Path,
    system: System,
    status: str,
    message: str,
    wall: float,
    steps: int,
    started: str,
    identified: Path | None,
) -> None:
    fmus = {
        n: {
            "path": str(c.info.path.resolve()),
            "guid": c.md.guid,
            "sha256": c.info.sha256,
            "fmi_version": c.info.fmi_version,
            "kind": c.kind,
        }
        for n, c in system.fmus().items()
    }
    doc = {
        "scenario": _jsonable(system.scenario.to_dict()),
        "status": status,
        "message": message,
        "wall_time": wall,
        "steps": steps,
        "fmus": fmus,
        "versions": versions(),
        "started": started,
        "source": system.scenario.source,
    }
    if identified is not None:
        doc["identified_model"] = str(identified)
    (out / "run.json").write_text(json.dumps(doc, indent=2))
