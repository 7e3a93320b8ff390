"""One run of a sweep, isolated in its own process, and its completion marker.

The Dask task :func:`execute_run` never runs FMU code in the worker itself:
each run goes through the engine's one isolation mechanism,
:func:`cosim.engine.process.isolate.run_isolated`, so a sweep run inherits every
fault behaviour of ``cosim run``: its folder is locked, a crash ends that run
only (its folder recovered, status ``crashed``), a run longer than the
sweep's ``timeout`` is stopped (``timed out``, rows kept), a child never
outlives its worker.  ``COSIM_SWEEP_ISOLATION`` chooses ``fork`` (default on
POSIX: a fork server per worker thread that imports the simulation stack
once, then forks a child per run) or ``spawn`` (a fresh ``python`` per run).

The marker ``sweep_result.json`` (key, status, message, wall time, steps,
metrics) is written last and atomically: a folder without it is an
unfinished run, whatever else it holds.  The metrics are computed in the
worker after the run, from the run folder's files (no FMU is loaded for them).
"""

from __future__ import annotations

import json
import shutil
import signal
import time
from pathlib import Path
from typing import Any

from cosim.engine.errors import SimulationError, UserError
from cosim.engine.output import runfolder
from cosim.engine.output.runfolder import write_json_atomic
from cosim.engine.process import isolate
from cosim.study.plugin import RUN_STACK

#: Statuses of a run that is done for good (not re-run on resume).
FINISHED = ("ok", "failed")
#: The completion marker in each run folder.
MARKER = "sweep_result.json"
#: The run process's stdout/stderr, in each run folder.
RUN_LOG = "sweep_run.log"
#: Signals that mean "stopped from outside", not "this run is broken": such a run is re-run.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL, signal.SIGHUP)
#: Modules the fork server imports once, so that forked runs start at once (the run's stack only:
#: the metrics are computed by the task, not in the run's process)
PRELOAD = RUN_STACK


def read_result(run_dir: Path, key: str, retry_failed: bool = False) -> dict[str, Any] | None:
    """The completion marker of a run folder, if it is for this key and finished.

    With ``retry_failed``, a failed run does not count as finished.
    """
    try:
        res = json.loads((Path(run_dir) / MARKER).read_text())
    except (OSError, ValueError):
        return None
    if res.get("key") != key or res.get("status") not in FINISHED:
        return None
    if retry_failed and res.get("status") != "ok":
        return None
    return res


def run_metrics_flat(run_dir: Path) -> dict[str, float]:
    """``cosim.study.metrics.run_metrics`` as one flat dict for the sweep's wide table:
    ``"metric@window"`` (``"atten_dB[37.3]@steady"`` for a metric at a frequency) -> value."""
    from cosim.study.metrics import attenuation_metric, run_metrics

    tidy = run_metrics(run_dir)
    out: dict[str, float] = {}
    for window, metric, freq, value in zip(tidy["window"], tidy["metric"], tidy["frequency"], tidy["value"],
                                           strict=True):
        name = metric if freq != freq else attenuation_metric(float(freq)).replace("atten_dB", metric)
        try:
            out[f"{name}@{window}"] = float(value)
        except (TypeError, ValueError):
            out[f"{name}@{window}"] = float("nan")
    return out


def robustness_task(run_dir: str) -> dict[str, Any]:
    """Robustness figures of a finished run (``cosim.study.report.robustness_of``), kept in its marker.

    They depend on the design (plant, G0, N, lam, frequencies, v0), not on the
    simulation, and cost a convex program of a few seconds: computed once per
    run folder, in the worker process itself (no FMU is loaded here), whose
    cache shares one design between the runs that have the same.
    """
    from cosim.study.metrics import load_run
    from cosim.study.robustness import robustness_metrics, robustness_of

    marker = Path(run_dir) / MARKER
    res = json.loads(marker.read_text())
    try:
        rob = robustness_of(load_run(run_dir))
        res["robustness"] = {f"{k}@run": v for k, v in robustness_metrics(rob).items()} if rob else {}
    except Exception as exc:  # noqa: BLE001 - a figure we cannot compute is left out and said so
        res["robustness"] = {}
        res["robustness_error"] = f"{type(exc).__name__}: {exc}"
    write_json_atomic(marker, res)
    return res


def _changed_fmus(run_dir: Path, expected: dict[str, str]) -> str:
    """Components whose FMU, as the run loaded it (run.json), is not the one the key was made of.

    A rebuild between expanding the sweep and running it would otherwise file
    the results of one FMU under the key of another.
    """
    try:
        loaded = json.loads((run_dir / "run.json").read_text()).get("fmus", {}) or {}
    except (OSError, ValueError):
        return ""
    bad = [c for c, h in expected.items() if c in loaded and loaded[c].get("sha256") not in (None, h)]
    return ", ".join(bad)


def _log_tail(path: Path, n: int = 12) -> str:
    try:
        lines = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return " | ".join(lines[-n:])


def _clear(run_dir: Path) -> None:
    """Remove what an interrupted attempt left in the folder (its lock is held: the lock file stays)."""
    for p in run_dir.iterdir():
        if p.name == runfolder.LOCK:
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


def execute_run(task: dict[str, Any]) -> dict[str, Any]:
    """Run one scenario in a process of its own and return its marker dict (the Dask task).

    ``task``: ``index``, ``key``, ``scenario`` (resolved dict), ``source``,
    ``run_dir``, ``timeout`` (s or None), ``cwd``, ``fmu_hashes`` (component
    -> sha256 the key was made of; a run that loaded another file is
    ``stale``, not finished).  A run that crashed or timed out is a failed
    run (its folder says why); one stopped from outside (SIGINT, SIGTERM,
    SIGKILL) leaves no marker, so a re-run redoes it.
    """
    from cosim.engine.model.scenario import Scenario  # noqa: PLC0415

    run_dir = Path(task["run_dir"])
    result: dict[str, Any] = {"key": task["key"], "index": task["index"], "steps": 0, "metrics": {}}
    t0 = time.perf_counter()
    with runfolder.locked(run_dir) as run_dir:
        _clear(run_dir)
        try:
            sc = Scenario.from_dict(task["scenario"], source=task["source"])
            res = isolate.run_isolated(
                sc,
                run_dir,
                timeout=task.get("timeout"),
                log=run_dir / RUN_LOG,
                mode=isolate.isolation_mode(),
                preload=PRELOAD,
                threads=1,  # the parallelism is across runs
                lock=False,
            )
        except (UserError, SimulationError) as exc:  # bad input found when the system is built, ...
            result.update(status="failed", message=str(exc), wall_time=time.perf_counter() - t0)
            write_json_atomic(run_dir / MARKER, result)
            return result
        result.update(steps=int(res.steps or 0), wall_time=res.wall_time)
        stopped = res.signum is not None and res.signum in [int(s) for s in STOP_SIGNALS]
        if res.status == "interrupted" or (stopped and res.status == "crashed"):
            result.update(status="interrupted", message=res.message or "interrupted")
            return result  # no marker: not finished
        status = res.status if res.status in ("ok", "failed") else "failed"  # crashed, timed out
        result.update(status=status, message=str(res.message or ""))
        changed = _changed_fmus(run_dir, task.get("fmu_hashes", {}))
        if changed:
            result.update(
                status="stale",
                message=f"FMU file changed since the sweep computed its key: {changed}; run the sweep again",
            )
        if result["status"] == "ok":
            t1 = time.perf_counter()
            try:
                result["metrics"] = run_metrics_flat(run_dir)
            except Exception as exc:  # noqa: BLE001 - the run is fine; say why its metrics are missing
                result["message"] = f"metrics unavailable: {type(exc).__name__}: {exc}"
            result["metrics_wall_time"] = time.perf_counter() - t1
        write_json_atomic(run_dir / MARKER, result)
        return result
