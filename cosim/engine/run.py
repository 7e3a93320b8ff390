"""Run a scenario: build the system, drive the compiled step plan, write the run folder.

``run_scenario(scenario, out_dir=None, progress=False) -> RunResult`` never
raises for a simulation failure (status ``"failed"``, the FMU's message in
``message``, results so far in ``signals.parquet``); bad input raises
``cosim.engine.errors.UserError`` before anything runs.

Native FMU code can still kill the process (a segfault, an abort).  Whatever
was recorded up to then is on disk anyway (``cosim.engine.recorder`` streams to a
crash-safe Arrow IPC file and a memory-mapped buffer), ``run.json`` says
``"running"`` from the start, and :func:`recover_run` turns such a folder into
a normal one with status ``"crashed"``.  :func:`run_scenario_isolated` runs
the simulation in a child process (``python -m cosim.engine.child``) and does
that recovery itself: ``cosim run`` and ``cosim paper`` use it, so a crashing
FMU ends one run with a clear message and never the caller.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import pickle
import platform
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

from cosim.engine import plugins
from cosim.engine.blocks import provenance, set_parameter, source_hashes
from cosim.engine.errors import SimulationError, UserError
from cosim.engine.fmu import FMUComponent
from cosim.engine.native_loop import crashed_component as _native_crashed_component
from cosim.engine.native_loop import make_plan
from cosim.engine.plan import Plan, StepFailure, describe_failure
from cosim.engine.progress import SimProgress
from cosim.engine.recorder import STREAM_SUFFIX, TAIL_SUFFIX, Recorder, recover_signals
from cosim.engine.result import RunResult
from cosim.engine.scenario import Scenario, load_scenario, split_ref
from cosim.engine.system import System, build_system

#: most steps per call into the compiled loop between progress updates (fewer for slow FMUs)
_CHUNK = 20000
#: a chunk taking longer than this (s) is halved, so progress and the time-based flush keep up
_CHUNK_WALL = 0.25
#: the folder holding this package, for the child process's import path
_ROOT = Path(__file__).resolve().parents[2]
#: called with the bound Plan before the loop starts (the isolated child records the plan's lines)
_plan_hook: Callable[[Plan], None] | None = None
#: signals meaning the process crashed in native code (as opposed to being stopped from outside)
CRASH_SIGNALS = (signal.SIGSEGV, signal.SIGABRT, signal.SIGBUS, signal.SIGFPE, signal.SIGILL)
_PACKAGES = ("fmpy", "numpy", "scipy", "control", "pandas", "pyarrow", "numba", "pythonfmu")


def versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for p in _PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            pass
    return out


def _prepare(scenario: Scenario, out_dir: Path) -> dict[str, Any]:
    """Run the pre-run hooks of the scenario's extra tables (``cosim.engine.plugins``); their context."""
    context: dict[str, Any] = {}
    for name, table in plugins.tables().items():
        if name in scenario.data and table.prepare is not None:
            context.update(table.prepare(scenario, out_dir))
    return context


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
    out = run_folder(scenario, out_dir)
    out.mkdir(parents=True, exist_ok=True)
    context = _prepare(scenario, out)
    system = build_system(scenario, context)
    try:
        probe_steps(system)
        return _simulate(system, out, progress, context)
    finally:
        system.free()


def run_folder(scenario: Scenario, out_dir: str | Path | None = None) -> Path:
    """The run folder: ``out_dir``, else ``[run] output`` (relative to the current directory)."""
    return Path(out_dir if out_dir is not None else scenario.run["output"])


def validate_scenario(scenario: Scenario | str | Path) -> System:
    """All checks of a run, no run: structure, FMU archives, variables, graph, step size (probed)."""
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    for name, table in plugins.tables().items():
        if name in scenario.data and table.for_validation is not None:
            scenario = table.for_validation(scenario)
    system = build_system(scenario)
    try:
        probe_steps(system, model_exchange=True)
    finally:
        system.free()
    return system


def probe_steps(system: System, model_exchange: bool = False) -> None:
    """Probe each FMU with a throw-away twin: its parameters, the ports the run reads, one step of h.

    FMI 2.0 has no attribute that declares the step sizes an FMU accepts, so
    the honest check is to try: an FMU that refuses h with error/discard, or
    fails to initialize or to give a port the run uses, is reported as bad
    input (exit 2) before the run starts (``FMUComponent.probe``).  Model-Exchange
    FMUs are probed only when ``model_exchange`` (``cosim validate``): a run
    integrates them itself.
    """
    run = system.scenario.run
    used: dict[str, list[str]] = {}
    for con in system.connections:
        used.setdefault(con.src[0], []).append(con.src[1])
    for _, cname, port in system.records:
        used.setdefault(cname, []).append(port)
    for name, c in system.fmus().items():
        if c.kind == "me" and not model_exchange:
            continue
        if getattr(c.md.coSimulation if c.kind == "cs" else c.md.modelExchange,
                   "canBeInstantiatedOnlyOncePerProcess", False):
            continue  # a once-per-process FMU cannot have a throw-away twin
        ports = [p for p in dict.fromkeys(used.get(name, [])) if p in c.output_ports or p in c.input_ports]
        c.probe(run["start"], run["stop"], run["step"], ports)


def _simulate(system: System, out: Path, progress: bool, context: dict[str, Any]) -> RunResult:
    scenario = system.scenario
    run = scenario.run
    t0, h, k = run["start"], run["step"], run["record_every"]
    n_total = int(round((run["stop"] - t0) / h))
    aliases = list(scenario.data["record"])
    started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    # run.json first: a process that dies from here on leaves a folder recover_run understands
    _write_run_json(out, system, "running", "", 0.0, 0, started, context)
    columns = system.record_columns()  # each recorded port's type and unit
    recorder = Recorder(
        out / "signals.parquet", aliases, types=[t for _, t, _ in columns], units=[u for _, _, u in columns]
    )
    plan, not_native = make_plan(system, recorder)   # the C loop where every part has a native form
    context.setdefault("run_json", {}).update(engine=plan.engine if hasattr(plan, "engine") else "python",
                                              **({"engine_note": not_native} if not_native else {}))
    events: dict[int, list[dict[str, Any]]] = {}
    for ev in scenario.data["events"]:
        events.setdefault(int(round((ev["time"] - t0) / h)), []).append(ev)
    status, message, n_done = "ok", "", 0
    tic = time.perf_counter()
    bar = None
    loop_time = 0.0  # inside the compiled loop only: the per-step cost, without loading or compiling
    r = 0
    old_term = _trap_sigterm()
    try:
        for c in system.fmus().values():
            c.instantiate(t0, run["stop"])
        plan.bind()
        if _plan_hook is not None:
            _plan_hook(plan)
        if progress:
            bar = SimProgress(t0, run["stop"], scenario.name)
        cap = recorder.capacity
        chunk = 1000  # grows to _CHUNK within a few calls when the FMUs are fast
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
            n1 = min(nxt, n + chunk, (first_rec + cap - r) * k)
            if n1 <= n:
                recorder.flush(r)
                r = 0
                continue
            c0 = time.perf_counter()
            r = plan.run_steps(n, n1, r)
            dt = time.perf_counter() - c0
            loop_time += dt
            # chunk boundaries do not change results (the loop is the same), only how often we look up
            if dt > _CHUNK_WALL and chunk > 64:
                chunk //= 2
            elif dt < 0.2 * _CHUNK_WALL and chunk < _CHUNK and n1 - n == chunk:
                chunk = min(_CHUNK, 2 * chunk)
            if bar is not None:
                bar.update(t0 + n1 * h)
            n = n1
            n_done = n
            if r >= cap or (r and recorder.due()):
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
            if hasattr(plan, "close"):
                plan.close()
        system.free()
    wall = time.perf_counter() - tic
    _write_run_json(out, system, status, message, wall, n_done, started, context, {"loop_time": loop_time})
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
        cname, var = split_ref(ev["target"], system.components)
        c = system.components[cname]
        if isinstance(c, FMUComponent):
            try:
                c.set_value(var, ev["value"])
            except Exception as exc:
                raise SimulationError(
                    f"event at t = {ev['time']}: setting {ev['target']} = {ev['value']!r} "
                    f"failed ({exc}){c.last_log()}"
                ) from None
        else:
            try:
                set_parameter(c, var, ev["value"])
            except Exception as exc:
                raise SimulationError(
                    f"event at t = {ev['time']}: setting {ev['target']} = {ev['value']!r} failed: {exc}"
                ) from None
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
    context: dict[str, Any],
    extra: dict[str, Any] | None = None,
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
        "project": provenance(),
        "blocks": source_hashes(system.components),  # SHA-256 of each user block's source file
        "started": started,
        "source": system.scenario.source,
    }
    doc.update(extra or {})
    doc.update(context.get("run_json", {}))  # what the tables' hooks want on record
    (out / "run.json").write_text(json.dumps(doc, indent=2))


# --- crash recovery and the isolated run -------------------------------------------------------------

#: faulthandler's native traceback of a crashed child, in the run folder (first line: the plan's lines)
CRASH_LOG = "crash.log"
_PLAN_LINES = "cosim plan lines: "
_PLAN_CALL = re.compile(r"\b(?:set|get|do|ex|cout|cupd|bout|bupd)(\d+)\(")
_PLAN_FRAME = re.compile(r'File "<cosim step plan>", line (\d+)')


def plan_owners(plan: Plan) -> dict[int, str]:
    """Line number of the compiled step plan -> the component whose function that line calls."""
    owners = {}
    for no, line in enumerate(plan.source.splitlines(), 1):
        m = _PLAN_CALL.search(line)
        if m:
            owners[no] = plan.names[int(m.group(1))]
    return owners


def _crashed_component(log: Path) -> str | None:
    """The component whose call was running when the process died, from crash.log (or None)."""
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return None
    owners: dict[str, str] = {}
    for line in text.splitlines():
        if line.startswith(_PLAN_LINES):
            try:
                owners = json.loads(line[len(_PLAN_LINES):])
            except ValueError:
                owners = {}
    m = _PLAN_FRAME.search(text)  # faulthandler prints the most recent call first
    return owners.get(m.group(1)) if m else None


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def recover_run(
    run_dir: str | Path,
    signum: int | None = None,
    exit_code: int | None = None,
    wall_time: float | None = None,
) -> RunResult | None:
    """Make the folder of a run whose process died a normal run folder with status ``"crashed"``.

    What the recorder's working files hold (the complete batches of
    ``signals.arrows``, then the rows of ``signals.tail`` after them) becomes
    ``signals.parquet``; ``run.json`` gets status ``"crashed"`` and a message
    naming the signal (``signum``) or exit code if known, the component whose
    FMU was being called (from ``crash.log``, written by the isolated child)
    and the time up to which results are kept.

    Parameters
    ----------
    run_dir
        The run folder.
    signum, exit_code
        How the process ended, if known (``-returncode`` of a child killed by a signal).
    wall_time
        The run's wall time, if known; default: from ``started`` to the last write.

    Returns
    -------
    The run's result, or None when the folder is not that of a dead run (no
    working files and ``run.json`` not ``"running"``): nothing is changed then.
    """
    run_dir = Path(run_dir)
    signals = run_dir / "signals.parquet"
    working = [signals.with_suffix(s) for s in (STREAM_SUFFIX, TAIL_SUFFIX)]
    try:
        doc: dict[str, Any] = json.loads((run_dir / "run.json").read_text())
    except (OSError, ValueError):
        doc = {}
    if doc.get("status") != "running" and not any(p.exists() for p in working):
        return None
    scen = doc.get("scenario", {})
    record = list(scen.get("record", {}))
    schema = None
    if record:
        import pyarrow as pa

        schema = pa.schema([(c, pa.float64()) for c in ["time", *record]])
    recover_signals(signals, schema)
    t_last = None
    if signals.exists():
        import pyarrow.parquet as pq

        times = pq.read_table(signals, columns=["time"]).column(0)
        if len(times):
            t_last = float(times[-1].as_py())
    run = scen.get("run", {})
    t0, h = float(run.get("start", 0.0)), run.get("step")
    steps = int(round((t_last - t0) / h)) if t_last is not None and h else 0
    log = run_dir / CRASH_LOG
    comp = _crashed_component(log) or _native_crashed_component(signals)
    signals.with_suffix(".where").unlink(missing_ok=True)
    when = f"t ≈ {t_last:.9g} s" if t_last is not None else "the start, before the first recorded point"
    if signum is not None and signum in [int(s) for s in CRASH_SIGNALS]:
        if comp is None:
            who = "native code"
        else:
            who = f"the FMU of component {comp!r}" if comp in doc.get("fmus", {}) else f"component {comp!r}"
        what = f"{who} crashed the process ({_signal_name(signum)}) at {when}"
    elif signum is not None:
        what = f"the run process was killed by {_signal_name(signum)} at {when}"
    elif exit_code is not None:
        what = f"the run process exited with code {exit_code} at {when}"
    else:
        what = f"the run process died at {when}"
    if t_last is not None:
        kept = f"results up to t = {t_last:.9g} s kept in {signals}"
    else:
        kept = "nothing was recorded"
    native = f" (native traceback in {log})" if log.exists() and log.stat().st_size else ""
    message = f"{what}; {kept}{native}"
    if wall_time is None:
        try:
            began = _dt.datetime.fromisoformat(doc["started"]).timestamp()
            wall_time = max(0.0, max(p.stat().st_mtime for p in run_dir.iterdir()) - began)
        except (KeyError, ValueError, OSError):
            wall_time = float("nan")
    doc.update(status="crashed", message=message, wall_time=wall_time, steps=steps)
    (run_dir / "run.json").write_text(json.dumps(_jsonable(doc), indent=2))
    return RunResult("crashed", run_dir, message, wall_time, steps)


def run_scenario_isolated(
    scenario: Scenario | str | Path, out_dir: str | Path | None = None, progress: bool = False
) -> RunResult:
    """:func:`run_scenario` in a child process, so that native code crashing ends the run, not the caller.

    The child (``python -m cosim.engine.child``) inherits stdout/stderr (the
    progress bar) and the process group (Ctrl-C reaches it directly; SIGINT
    and SIGTERM sent to this process alone are forwarded).  Its result comes
    back through a pipe; ``UserError`` and ``SimulationError`` are raised here
    as they would be in process.  A child that dies (a segfault in an FMU,
    SIGKILL) leaves its folder to :func:`recover_run`: status ``"crashed"``,
    the results up to then in ``signals.parquet``.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    out = run_folder(scenario, out_dir)
    out.mkdir(parents=True, exist_ok=True)
    payload = pickle.dumps(
        {"scenario": scenario, "out": str(out), "progress": progress, "sys_path": list(sys.path)}
    )
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(_ROOT), env.get("PYTHONPATH")) if p)
    tic = time.perf_counter()
    rfd, wfd = os.pipe()
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "cosim.engine.child", str(wfd)],
            stdin=subprocess.PIPE,
            pass_fds=(wfd,),
            env=env,
        )
    except BaseException:
        os.close(rfd)
        raise
    finally:
        os.close(wfd)
    old = _forward_signals(proc)
    try:
        try:
            proc.stdin.write(payload)
            proc.stdin.close()
        except BrokenPipeError:
            pass
        with os.fdopen(rfd, "rb") as f:
            data = f.read()
        rc = proc.wait()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    wall = time.perf_counter() - tic
    if data:
        kind, value = pickle.loads(data)
        if kind == "result":
            return value
        if kind == "UserError":
            raise UserError(value)
        if kind == "SimulationError":
            raise SimulationError(value)
        if kind == "KeyboardInterrupt":
            raise KeyboardInterrupt(value)
        raise SimulationError(f"the run process failed: {value}")
    res = recover_run(out, -rc if rc < 0 else None, rc if rc >= 0 else None, wall)
    if res is not None:
        return res
    try:  # died after its folder was complete (run.json final): that is the result
        doc = json.loads((out / "run.json").read_text())
        return RunResult(doc["status"], out, doc["message"], doc["wall_time"], doc["steps"])
    except (OSError, ValueError, KeyError):
        pass
    how = f"by {_signal_name(-rc)}" if rc < 0 else f"with exit code {rc}"
    log = out / CRASH_LOG
    native = f" (native traceback in {log})" if log.exists() and log.stat().st_size else ""
    message = f"the run process died {how} before the simulation started (loading the FMUs){native}"
    doc = {
        "scenario": _jsonable(scenario.to_dict()),
        "status": "crashed",
        "message": message,
        "wall_time": wall,
        "steps": 0,
        "fmus": {},
        "versions": versions(),
        "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "source": scenario.source,
    }
    (out / "run.json").write_text(json.dumps(doc, indent=2))
    return RunResult("crashed", out, message, wall, 0)


def _forward_signals(proc: subprocess.Popen) -> dict[int, Any]:
    """Pass SIGINT/SIGTERM on to the child while it runs; returns the handlers to restore."""
    if threading.current_thread() is not threading.main_thread():
        return {}

    def forward(signum, frame):
        try:
            proc.send_signal(signum)
        except ProcessLookupError:
            pass

    return {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
