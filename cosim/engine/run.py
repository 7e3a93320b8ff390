"""Run a scenario: build the system, drive the compiled step plan, write the run folder.

``run_scenario(scenario, out_dir=None, progress=False) -> RunResult`` never
raises for a simulation failure (status ``"failed"``, the FMU's message in
``message``, results so far in ``signals.parquet``); bad input raises
``cosim.engine.errors.UserError`` before anything runs.

The run folder's files, its lock and crash recovery are
``cosim.engine.output.runfolder``'s; running in a supervised child process (what
``cosim run``, ``validate``, ``paper`` and the sweep do) is
``cosim.engine.process.isolate``'s.  Their public names are re-exported here.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from cosim.engine.errors import SimulationError, Terminated
from cosim.engine.model import events as manipulator
from cosim.engine.model import plugins
from cosim.engine.model.blocks import provenance, source_hashes
from cosim.engine.model.scenario import Scenario, load_scenario
from cosim.engine.model.system import System, build_system
from cosim.engine.output import runfolder
from cosim.engine.output.progress import SimProgress
from cosim.engine.output.recorder import Recorder
from cosim.engine.output.result import RunResult
from cosim.engine.output.runfolder import (  # noqa: F401 - re-exported: the old home of these names
    CRASH_LOG,
    CRASH_SIGNALS,
    plan_owners,
    recover_run,
    run_folder,
    versions,
)
from cosim.engine.step.native_loop import make_plan
from cosim.engine.step.plan import Plan, StepFailure, describe_failure

#: most steps per call into the compiled loop between progress updates (fewer for slow FMUs)
_CHUNK = 20000
#: a chunk taking longer than this (s) is halved, so progress and the time-based flush keep up
_CHUNK_WALL = 0.25
#: called with the bound Plan before the loop starts (the isolated child records the plan's lines)
_plan_hook: Callable[[Plan], None] | None = None
#: asks for SCHED_FIFO and locked memory, returns what was refused (the isolated child sets it:
#: cosim.engine.process.priority.request); None in any other process, which keeps its scheduling
_priority_hook: Callable[[], list[str]] | None = None
#: called with a component's name before it is loaded or probed outside the plan (the child's crash log)
_component_hook: Callable[[str], None] | None = None


def _prepare(scenario: Scenario, out_dir: Path) -> dict[str, Any]:
    """Run the pre-run hooks of the scenario's extra tables (``model.plugins``); their context."""
    context: dict[str, Any] = {}
    for name, table in plugins.tables().items():
        if name in scenario.data and table.prepare is not None:
            context.update(table.prepare(scenario, out_dir))
    return context


def run_scenario(
    scenario: Scenario | str | Path,
    out_dir: str | Path | None = None,
    progress: bool = False,
    lock: bool = True,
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
    lock
        Hold the folder's lock while running (a second run into it is refused);
        False when the caller holds it (the isolated child's parent).
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if lock:
        with runfolder.locked(run_folder(scenario, out_dir)) as out:
            runfolder.remove_working_files(out)
            return run_scenario(scenario, out, progress, lock=False)
    began = time.perf_counter()   # the set-up phase starts (run.json "phases")
    out = runfolder.prepare_folder(runfolder.run_folder(scenario, out_dir))
    with one_blas_thread():
        context = _prepare(scenario, out)
        system = build_system(scenario, context)
        try:
            probe_steps(system)
            return _simulate(system, out, progress, context, began)
        finally:
            system.free()


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with the BLAS library (OpenBLAS, MKL, ...) on one thread, whatever the caller set.

    Determinism: a multi-threaded BLAS splits the products of larger matrices (the N = 20 filter
    banks of eq. (5) set up by the controller) across threads, and the partial sums round
    differently, so the same scenario and seed gave different bits under ``OPENBLAS_NUM_THREADS=1``
    and under the default pool (a forked child inherits its parent's pool).  One thread also costs
    nothing here: the run's matrices are small and a sweep already runs one process per core.
    """
    from threadpoolctl import threadpool_limits  # noqa: PLC0415 - 10 ms, only where a run starts

    with threadpool_limits(limits=1, user_api="blas"):
        yield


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
        if _component_hook is not None:
            _component_hook(name)
        c.probe(run["start"], run["stop"], run["step"], ports)


class _Loop:
    """Where the chunk loop is: the step reached, the rows in the recorder's buffer, the loop's time."""

    def __init__(self) -> None:
        # (steps done, rows in the recorder's buffer not yet flushed) in ONE attribute: a Ctrl-C lands
        # between two bytecodes, and with two attributes it could land after a chunk's rows were counted
        # and before its steps were (run.json said 16384 steps over 32384 rows)
        self.at = (0, 0)
        self.rt_priority = ""  # [run] rt_priority: what the OS granted or refused
        self.loop_time = 0.0  # inside the compiled loop only: the per-step cost, without loading or compiling
        self.c0: float | None = None  # when the running chunk of steps started
        self.first: float | None = None  # when the first step started (perf_counter): set-up ends
        self.last: float | None = None  # when the loop ended: the teardown starts

    @property
    def n_done(self) -> int:
        return self.at[0]

    @n_done.setter
    def n_done(self, n: int) -> None:
        self.at = (n, self.at[1])

    @property
    def r(self) -> int:
        return self.at[1]

    @r.setter
    def r(self, r: int) -> None:
        self.at = (self.at[0], r)


def _simulate(system: System, out: Path, progress: bool, context: dict[str, Any],
              began: float | None = None) -> RunResult:
    """The run proper: open the recorder, drive the plan, record how it ended (never raises for a failure).

    ``began``: when the set-up started (``perf_counter``; default now), for run.json's ``phases``.
    """
    started = runfolder.now()
    tic = time.perf_counter()
    began = tic if began is None else began
    opened = _open_recorder(system, out, started, context)
    if isinstance(opened, RunResult):
        return opened
    recorder = opened
    plan, not_native = make_plan(system, recorder)   # the C loop where every part has a native form
    context.setdefault("run_json", {}).update(engine=plan.engine,
                                              **({"engine_note": not_native} if not_native else {}))
    loop = _Loop()
    status, message = "ok", ""
    old_term = _trap_sigterm()
    try:
        _run_loop(system, plan, recorder, loop, progress)
    except BaseException as exc:  # every way the loop can end early keeps the rows it recorded
        status, message = _ended_by(exc, system, plan, loop)
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
        loop.last = loop.last or time.perf_counter()
        status, message = _close(system, plan, recorder, loop.r, status, message)
    wall = time.perf_counter() - tic
    try:
        extra: dict[str, Any] = {"loop_time": loop.loop_time, "phases": _phases(began, loop)}
        if loop.rt_priority:
            extra["rt_priority"] = loop.rt_priority
        if plan.pacer is not None:   # [run] realtime: lateness, overruns, achieved factor, compute per step
            extra["timing"] = plan.pacer.stats()
        _write_run_json(out, system, status, message, wall, loop.n_done, started, context, extra)
    except SimulationError as exc:
        if status != "failed":
            status, message = "failed", str(exc)
    return RunResult(status, out, message, wall, loop.n_done)


def _phases(began: float, loop: _Loop) -> dict[str, float]:
    """run.json ``phases``: seconds of set-up (building, probing, loading, compiling: up to the first step),
    of the loop (first step to the last, a paced run's schedule) and of the teardown (last flush, the
    Parquet file, closing the FMUs: up to this record)."""
    end = time.perf_counter()
    first = loop.first if loop.first is not None else (loop.last or end)
    last = loop.last or end
    return {"setup_s": first - began, "loop_s": last - first, "teardown_s": end - last}


def _open_recorder(system: System, out: Path, started: str, context: dict[str, Any]) -> Recorder | RunResult:
    """Write the "running" run.json, drop the previous run's signals, open the recorder.

    A full disk here ends the run "failed" before the first step (the returned RunResult).
    """
    aliases = [a for a, _, _ in system.records]  # an array records a column per element
    try:
        # run.json first: a process that dies from here on leaves a folder recover_run understands
        _write_run_json(out, system, "running", "", 0.0, 0, started, context)
        # the previous run's signals are not this run's: a run that records nothing must not show them
        runfolder.remove_results(out, run_json=False)
        columns = system.record_columns()  # each recorded port's type and unit
        return Recorder(
            out / runfolder.SIGNALS,
            aliases,
            types=[t for _, t, _ in columns],
            units=[u for _, _, u in columns],
        )
    except SimulationError as exc:  # a full disk before the first step
        system.free()
        with contextlib.suppress(OSError):
            _write_run_json(out, system, "failed", str(exc), 0.0, 0, started, context)
        return RunResult("failed", out, str(exc), 0.0, 0)


def _run_loop(system: System, plan: Plan, recorder: Recorder, loop: _Loop, progress: bool) -> None:
    """Instantiate the FMUs, bind the plan and step it in chunks from the first step to the last.

    Chunk boundaries do not change results (the compiled loop is the same), only how often the
    events, the progress bar and the time-based flush are looked at.
    """
    scenario = system.scenario
    run = scenario.run
    t0, h, k = run["start"], run["step"], run["record_every"]
    n_total = int(round((run["stop"] - t0) / h))
    events = manipulator.schedule(scenario.data["events"], t0, h)
    for name, c in system.fmus().items():
        if _component_hook is not None:
            _component_hook(name)
        c.instantiate(t0, run["stop"])
    plan.bind()
    if _plan_hook is not None:
        _plan_hook(plan)
    if run.get("rt_priority", False):   # after loading and compiling, just before the first step
        loop.rt_priority = _rt_priority()
    bar = SimProgress(t0, run["stop"], scenario.name) if progress else None
    try:
        cap = recorder.capacity
        chunk = 1000  # grows to _CHUNK within a few calls when the FMUs are fast
        # a paced run's chunk lasts its steps' wall time, known in advance: at most _CHUNK_WALL, so the
        # time-based flush (the rows a live reader sees, about once a second) keeps up at any step size
        paced = run.get("realtime", False)
        most = _CHUNK if paced is False else max(1, min(_CHUNK, int(_CHUNK_WALL * float(paced) / h)))
        chunk = min(chunk, most)
        n = 0
        stops = sorted(set(events) | {n_total})
        while n <= n_total:
            for ev in events.get(n, ()):
                manipulator.apply(system, ev)
            if n == n_total:
                if loop.r >= cap:
                    recorder.flush(loop.r)
                    loop.r = 0
                if n_total % k == 0:
                    loop.r = plan.final_point(n, loop.r)
                loop.n_done = n
                loop.last = time.perf_counter()
                return
            nxt = min(s for s in stops if s > n)
            first_rec = -(-n // k)  # ceil(n / k): index of the next recorded point
            n1 = min(nxt, n + chunk, (first_rec + cap - loop.r) * k)
            if n1 <= n:
                recorder.flush(loop.r)
                loop.r = 0
                continue
            loop.c0 = time.perf_counter()
            if loop.first is None:
                loop.first = loop.c0
            loop.at = (n1, plan.run_steps(n, n1, loop.r))   # rows and steps of the chunk at once
            dt = time.perf_counter() - loop.c0
            loop.c0 = None
            loop.loop_time += dt
            if dt > _CHUNK_WALL and chunk > 64:
                chunk //= 2
            elif dt < 0.2 * _CHUNK_WALL and chunk < most and n1 - n == chunk:
                chunk = min(most, 2 * chunk)
            if bar is not None:
                bar.update(t0 + n1 * h)
            n = n1
            if loop.r >= cap or (loop.r and recorder.due()):
                recorder.flush(loop.r)
                loop.r = 0
    finally:
        if bar is not None:
            bar.close()


def _ended_by(exc: BaseException, system: System, plan: Plan, loop: _Loop) -> tuple[str, str]:
    """The run's status and message for the exception that ended the loop; ``loop`` gets its rows.

    The plan attaches the rows in the buffer and the step reached to whatever it raises
    (``cosim_rows``, ``cosim_step``): with them no recorded row is lost, whatever the exception,
    also ``SystemExit`` from a block or a ``BaseException`` of its own.
    """
    run = system.scenario.run
    loop.at = (getattr(exc, "cosim_step", loop.n_done), getattr(exc, "cosim_rows", loop.r))
    t = run["start"] + loop.n_done * run["step"]
    if isinstance(exc, Terminated):  # the model ended the run (terminateSimulation): a normal end, rows kept
        if loop.c0 is not None:  # the chunk the model ended counts as loop time
            loop.loop_time += time.perf_counter() - loop.c0
        when = "in its step from" if exc.in_step else "at"
        return "terminated", (f"component {exc.component!r} requested terminateSimulation {when} "
                              f"t = {exc.t:.9g} s; recorded up to t = {t:.9g} s")
    if isinstance(exc, StepFailure):
        return "failed", describe_failure(system, plan.names, exc)
    if isinstance(exc, SimulationError):
        return "failed", str(exc)
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted", f"interrupted at t = {t:.9g} s"
    # a block raising (also SystemExit or its own BaseException), a solver error: failed, rows kept
    detail = f": {exc}" if str(exc) else ""
    return "failed", f"{type(exc).__name__} at t = {t:.9g} s{detail}"


def _close(system: System, plan: Plan, recorder: Recorder, r: int, status: str,
           message: str) -> tuple[str, str]:
    """Flush the last rows, close the recorder, the plan and the FMUs; a full disk fails the run."""
    try:
        try:
            recorder.flush(r)  # idempotent: rows a flush interrupted by a signal wrote are not written twice
        except SimulationError as exc:  # the disk is full: the loop's own failure comes first
            if status != "failed":
                status, message = "failed", str(exc)
        try:
            recorder.close()
        except SimulationError as exc:
            if status != "failed":
                status, message = "failed", str(exc)
    finally:
        plan.close()
        system.free()
    return status, message


def _rt_priority() -> str:
    """``[run] rt_priority``: ask (in the isolated child only); one warning on stderr where refused."""
    if _priority_hook is None:
        refused = ["not asked: the run is not in its own process (cosim run, or simulate(isolated=True))"]
    else:
        refused = _priority_hook()
    if not refused:
        return "granted: SCHED_FIFO, mlockall"
    note = "refused: " + "; ".join(refused)
    print(f"warning: [run] rt_priority {note}; the run goes on at normal priority", file=sys.stderr)
    return note


def _trap_sigterm():
    """Turn SIGTERM (a killed worker, a timeout) into KeyboardInterrupt so the results so far are kept."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise KeyboardInterrupt("SIGTERM")

    return signal.signal(signal.SIGTERM, handler)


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
            # what was given to fmi2SetupExperiment / fmi3EnterInitializationMode (None: toleranceDefined
            # false) and from where; Model Exchange: CVode's relative tolerance
            "tolerance": c.tolerance,
            "tolerance_from": c.tolerance_from,
            **({"cvode_rtol": c.me_rtol} if c.kind == "me" else {}),
        }
        for n, c in system.fmus().items()
    }
    doc = {
        "scenario": system.scenario.to_dict(),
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
        "source_path": runfolder.scenario_identity(system.scenario.source),
    }
    doc.update(extra or {})
    doc.update(context.get("run_json", {}))  # what the tables' hooks want on record
    try:
        runfolder.write_run_json(out, doc)
    except OSError as exc:
        err = runfolder.disk_error(exc, out / runfolder.RUN_JSON)
        if err is None:
            raise
        raise err from None
