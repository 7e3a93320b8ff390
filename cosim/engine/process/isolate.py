"""Run and validate scenarios in a child process, supervised: the one isolation mechanism.

Native FMU code and user blocks never run in the caller's process.
``cosim run``, ``cosim validate``, ``cosim paper`` and every sweep run go
through :func:`run_isolated` / :func:`validate_isolated` (a study's measurement outside a run
through :func:`call_isolated`), so they share every behaviour below.

The child
    ``direct`` (default where the OS forks and the caller runs no other
    thread): this process imports the engine (:func:`warm_up`) and forks the
    child, which starts warm: no second interpreter start or import chain.
    ``fork``: a *fork server* (one per calling thread) that imports the
    simulation stack once and forks a child per run (the default in a
    process with threads, where forking the caller itself is unsafe; sweeps).
    ``spawn``: a fresh ``python -m cosim.engine.process.child`` (``COSIM_ISOLATION=spawn``).
    Either way the child dies with its parent (``PR_SET_PDEATHSIG`` on
    Linux, plus a pipe watch for a spawned child): no orphan is possible.
Supervision
    SIGINT/SIGTERM to the parent (or :func:`request_stop` from another
    thread) asks the child to stop (SIGINT); a child that has not ended
    :data:`GRACE` seconds later is killed.  A run longer than ``timeout``
    seconds (``[run] timeout``, ``cosim run --timeout``) is stopped the same
    way.  Whatever the child did meanwhile (an FMU that crashes while it is
    shut down, one that turns the interrupt into an error), the run's status
    is ``interrupted`` or ``timed out`` and the rows recorded up to then are
    in ``signals.parquet``.
Leftovers
    The child's temporary folder (extracted FMUs, the request and result
    files) is removed when it ends, however it ends; folders of dead
    processes found at start are removed too (:func:`sweep_stale_tmp`).
"""

from __future__ import annotations

import atexit
import contextlib
import importlib
import json
import os
import pickle
import queue
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from cosim.engine.errors import SimulationError, UserError
from cosim.engine.output import runfolder
from cosim.engine.output.result import RunResult

#: seconds a child asked to stop gets before it is killed
GRACE = 2.0
#: prefixes of temporary folders (``<prefix><pid>_...``), so that those of dead processes can be found
TMP_PREFIXES = ("cosim_run_", "cosim_fmu_")
#: the folder holding this package, for the child process's import path
_ROOT = Path(__file__).resolve().parents[3]
#: set by request_stop(): every supervised child of this process is asked to stop
_STOP = threading.Event()
_POLL = 0.05


def request_stop() -> None:
    """Ask every running child of this process to stop (e.g. from the main thread on Ctrl-C)."""
    _STOP.set()


def clear_stop() -> None:
    """Forget a Ctrl-C seen earlier, before the next supervised run."""
    _STOP.clear()


# --- temporary folders -----------------------------------------------------------------------------


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_stale_tmp(tmp: str | None = None) -> list[Path]:
    """Remove the temporary folders that processes now dead left in TMPDIR; returns them."""
    removed = []
    base = Path(tmp or tempfile.gettempdir())
    try:
        entries = list(base.iterdir())
    except OSError:
        return removed
    for p in entries:
        for prefix in TMP_PREFIXES:
            if not p.name.startswith(prefix):
                continue
            pid = p.name[len(prefix):].split("_", 1)[0]
            if pid.isdigit() and not _alive(int(pid)) and p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
                removed.append(p)
    return removed


def child_env(tmp: Path, threads: int | None = None) -> dict[str, str]:
    """Environment of a child: this package importable, its own TMPDIR, ``threads`` per thread pool."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(_ROOT), env.get("PYTHONPATH")) if p)
    env["TMPDIR"] = str(tmp)
    env["COSIM_PARENT_PID"] = str(os.getpid())
    if threads:
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
            env[var] = str(threads)
    return env


# --- the child handles -----------------------------------------------------------------------------


class _Spawned:
    """A ``python -m cosim.engine.process.child`` process."""

    def __init__(self, request: Path, result: Path, tmp: Path, log: Path | None, threads: int | None) -> None:
        env = child_env(tmp, threads)
        out = open(log, "w") if log is not None else None  # noqa: SIM115 - closed in wait()
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "cosim.engine.process.child", str(request), str(result)],
                stdin=subprocess.PIPE,  # the child watches it: end of file = this process is gone
                stdout=out,
                stderr=subprocess.STDOUT if out is not None else None,
                env=env,
            )
        finally:
            if out is not None:
                out.close()
        self.pid = self.proc.pid

    def wait(self, timeout: float) -> int | None:
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def signal(self, signum: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            self.proc.send_signal(signum)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.proc.stdin.close()


def _flush_std() -> None:
    """Before a fork: or the child would write this process's buffered output again."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()


class _Pid:
    """A process by its id and, once known, its exit code (``rc``)."""

    pid: int
    rc: int | None = None

    def _reap(self) -> int | None:
        """The exit code if our child ``pid`` has ended (without waiting)."""
        if self.rc is None:
            with contextlib.suppress(ChildProcessError):
                pid, status = os.waitpid(self.pid, os.WNOHANG)
                if pid:
                    self.rc = os.waitstatus_to_exitcode(status)
        return self.rc

    def signal(self, signum: int) -> None:
        if self.rc is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signum)


class _ForkedServerProcess(_Pid):
    """The ``Popen`` face (stdin, stdout, poll, wait) of a fork server forked from this process."""

    def __init__(self, pid: int, stdin: Any, stdout: Any) -> None:
        self.pid, self.stdin, self.stdout = pid, stdin, stdout
        self.rc = None

    def poll(self) -> int | None:
        return self._reap()

    def wait(self, timeout: float) -> int:
        deadline = time.monotonic() + timeout
        while self.poll() is None:
            if time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(f"fork server {self.pid}", timeout)
            time.sleep(0.005)
        return self.rc  # type: ignore[return-value]


class _Server:
    """A fork server: a Python process that imports ``preload`` once and forks one child per request.

    ``fork=True``: the server is forked from this process (which must run one thread and has
    imported ``preload`` itself, :func:`server_pool`): no interpreter start, no imports.
    """

    def __init__(self, preload: tuple[str, ...], threads: int | None, fork: bool = False) -> None:
        self.tmp = Path(tempfile.mkdtemp(prefix=f"cosim_run_{os.getpid()}_server_"))
        self.buf = b""
        if fork:
            from cosim.engine.process import child  # noqa: PLC0415

            r_req, w_req = os.pipe()
            r_rep, w_rep = os.pipe()
            parent = os.getpid()
            _flush_std()
            pid = os.fork()
            if pid == 0:
                child.forked_server(r_req, w_rep, parent, str(self.tmp))  # never returns
            os.close(r_req)
            os.close(w_rep)
            self.proc: Any = _ForkedServerProcess(pid, os.fdopen(w_req, "wb", buffering=0),
                                                  os.fdopen(r_rep, "rb", buffering=0))
            return
        env = child_env(self.tmp, threads)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "cosim.engine.process.child", "--server", *preload],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
            bufsize=0,
        )

    def alive(self) -> bool:
        return self.proc.poll() is None

    def line(self, timeout: float | None) -> dict[str, Any] | None:
        """Next reply, or None after ``timeout`` s; raises EOFError when the server died."""
        fd = self.proc.stdout.fileno()
        deadline = None if timeout is None else time.monotonic() + timeout
        while b"\n" not in self.buf:
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            ready, _, _ = select.select([fd], [], [], wait)
            if not ready:
                return None
            chunk = os.read(fd, 65536)
            if not chunk:
                raise EOFError("fork server ended")
            self.buf += chunk
        line, self.buf = self.buf.split(b"\n", 1)
        return json.loads(line)

    def stop(self) -> None:
        with contextlib.suppress(OSError):
            self.proc.stdin.close()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=5)
        with contextlib.suppress(OSError):
            self.proc.stdout.close()
        shutil.rmtree(self.tmp, ignore_errors=True)


class _Forked(_Pid):
    """A child forked by a :class:`_Server`."""

    def __init__(self, server: _Server, request: Path, result: Path, tmp: Path, log: Path | None) -> None:
        self.server = server
        msg = {"request": str(request), "result": str(result), "tmp": str(tmp), "log": str(log or "")}
        server.proc.stdin.write(json.dumps(msg).encode() + b"\n")
        reply = server.line(None)
        self.pid = int(reply["pid"])
        self.rc: int | None = None

    def wait(self, timeout: float) -> int | None:
        if self.rc is None:
            try:
                reply = self.server.line(timeout)
            except EOFError:  # the server was killed from outside: so was its child
                self.rc = -int(signal.SIGKILL)
                return self.rc
            if reply is not None:
                self.rc = int(reply["rc"])
        return self.rc

    def close(self) -> None:
        pass


class _Direct(_Pid):
    """A child forked from this process itself (:func:`default_mode` says when that is safe)."""

    def __init__(self, request: Path, result: Path, tmp: Path, log: Path | None) -> None:
        from cosim.engine.process import child  # noqa: PLC0415

        req = {"request": str(request), "result": str(result), "tmp": str(tmp), "log": str(log or "")}
        parent = os.getpid()
        _flush_std()
        self.pid = os.fork()
        if self.pid == 0:
            child.run_forked(req, parent)  # never returns
        self.rc = None
        try:  # a descriptor that becomes readable when the child ends (Linux 5.3+)
            self._fd: int | None = os.pidfd_open(self.pid)
        except (AttributeError, OSError):
            self._fd = None

    def wait(self, timeout: float) -> int | None:
        if self.rc is not None:
            return self.rc
        if self._fd is not None:
            select.select([self._fd], [], [], timeout)
            return self._reap()
        deadline = time.monotonic() + timeout
        while self._reap() is None and time.monotonic() < deadline:
            time.sleep(0.002)
        return self.rc

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


_SERVERS = threading.local()
#: every per-thread server started here, stopped at this process's exit (a thread's server outlives
#: the thread: a later thread may be given it from no pool, but nothing else would stop it)
_STARTED: list[_Server] = []


def _stop_started() -> None:
    for server in _STARTED:
        server.stop()
    _STARTED.clear()


#: servers made ahead by :func:`server_pool`, taken by the first threads that need one
_POOL: queue.SimpleQueue | None = None


def _server(preload: tuple[str, ...], threads: int | None) -> _Server:
    server = getattr(_SERVERS, "server", None)
    if server is None or not server.alive():
        server = None
        pool = _POOL
        while pool is not None and server is None:
            try:
                server = pool.get_nowait()
            except queue.Empty:
                break
            if not server.alive():
                server = None
        if server is None:
            server = _Server(preload, threads)
            if not _STARTED:  # the first server of this process (the list is emptied only at exit)
                atexit.register(_stop_started)
            _STARTED.append(server)
        _SERVERS.server = server
    return server


@contextlib.contextmanager
def server_pool(n: int, preload: tuple[str, ...], threads: int | None = None) -> Iterator[None]:
    """``n`` fork servers for the threads of a local executor, ready before its threads start.

    In a process that runs one thread (a ``cosim sweep``), this process imports ``preload`` and
    forks the servers: no interpreter start and no import chain per server; elsewhere they are
    spawned as without a pool.  The servers are stopped when the block ends.
    """
    global _POOL
    fork = hasattr(os, "fork") and threading.active_count() == 1 and isolation_mode() == "fork"
    if fork:
        warm_up()
        for name in preload:
            with contextlib.suppress(Exception):
                importlib.import_module(name)
    servers = [_Server(preload, threads, fork=fork) for _ in range(max(0, n))]
    pool: queue.SimpleQueue = queue.SimpleQueue()
    for server in servers:
        pool.put(server)
    _POOL = pool
    try:
        yield
    finally:
        _POOL = None
        for server in servers:
            server.stop()


def default_mode() -> str:
    """How a run or validation is isolated unless the caller says (``COSIM_ISOLATION`` overrides).

    ``direct`` where it is safe: the OS forks and this process runs one thread (a thread
    holding a lock at the fork would leave it locked in the child for good); ``fork``
    (a fork server) in a process with threads; ``spawn`` where the OS cannot fork.
    """
    mode = os.environ.get("COSIM_ISOLATION")
    if mode:
        if mode not in ("direct", "fork", "spawn"):
            raise UserError(f"COSIM_ISOLATION={mode!r}: use 'direct', 'fork' or 'spawn'")
        return mode
    if not hasattr(os, "fork"):
        return "spawn"
    return "direct" if threading.active_count() == 1 else "fork"


def warm_up(scenario: Any = None) -> None:
    """Import here what a child needs, before it is forked: the engine and the scenario's block kinds.

    Only installed studies' registered kinds are imported (their import paths); a user's
    ``"module:Class"`` block is imported in the child alone, as user code never runs here.
    A module that fails to import fails in the child, with its message.
    """
    from cosim.engine.model import blocks, paramcheck, plugins  # noqa: PLC0415

    blocks.start_provenance()  # afresh for this call (the checkout may have changed); git runs meanwhile
    with contextlib.suppress(Exception):
        import cosim.engine.run  # noqa: F401, PLC0415
    runfolder.versions()  # read once here, inherited by every child
    kinds = plugins.block_kinds()
    for name, comp in (scenario.components if scenario is not None else {}).items():
        if not isinstance(comp, dict):
            continue
        kind = kinds.get(comp.get("block"))
        if kind is not None:
            with contextlib.suppress(Exception):
                kind.factory, kind.signature  # noqa: B018 - resolving imports them
        fmu = comp.get("fmu")
        if isinstance(fmu, str) and not fmu.lower().endswith(".fmu"):
            # a built-in FMU: its build specification (realizations, state nominals; tens of ms)
            # is made here once, and every child finds it checked current (a build runs the
            # compiler in its own process; nothing of the FMU is loaded here)
            with contextlib.suppress(Exception):
                paramcheck.resolve_fmu_path(fmu, comp, scenario.base, name)
    blocks.provenance()  # the git processes have run meanwhile


def isolation_mode() -> str:
    """``fork`` or ``spawn`` for sweeps (``COSIM_SWEEP_ISOLATION``; fork where the OS has it)."""
    mode = os.environ.get("COSIM_SWEEP_ISOLATION", "fork" if hasattr(os, "fork") else "spawn")
    if mode not in ("fork", "spawn"):
        raise UserError(f"COSIM_SWEEP_ISOLATION={mode!r}: use 'fork' or 'spawn'")
    return mode


# --- supervision -----------------------------------------------------------------------------------


@contextlib.contextmanager
def _stop_on_signals(flag: threading.Event):
    """In the main thread, SIGINT/SIGTERM set ``flag`` (the supervisor then stops the child)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        flag.set()

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _caller_interrupted() -> bool:
    """Whether the main thread ended by Ctrl-C (an uncaught ``KeyboardInterrupt``) while this thread
    supervises a child.

    Only the main thread sees SIGINT; the interpreter then waits for this (non-daemon) thread before
    it exits, so a child hung in native code kept the script alive for good (issue 24 item 20).
    A main thread that ended normally is waited for, as Python waits for every thread.
    """
    main = threading.main_thread()
    if main.is_alive() or threading.current_thread() is main:
        return False
    return isinstance(getattr(sys, "last_exc", None) or getattr(sys, "last_value", None), KeyboardInterrupt)


class Outcome:
    """How a supervised child ended: its reply (if any), its exit code and why it was stopped."""

    def __init__(
        self, reply: tuple[str, Any] | None, rc: int, stopped: str | None, wall: float, component: str | None
    ) -> None:
        self.reply = reply
        self.component = component  # named by the child's crash log in its temporary folder
        self.rc = rc
        self.stopped = stopped  # None | "interrupted" | "timed out"
        self.wall = wall


def _supervise(
    op: dict[str, Any],
    timeout: float | None,
    log: Path | None,
    mode: str,
    preload: tuple[str, ...],
    threads: int | None,
) -> Outcome:
    """Run ``op`` in a child; stop it on a signal, :func:`request_stop` or ``timeout``.

    Never raises for what the child does; its temporary folder is removed however it ends.
    """
    sweep_stale_tmp()
    tmp = Path(tempfile.mkdtemp(prefix=f"cosim_run_{os.getpid()}_"))
    request, result = tmp / "request.pickle", tmp / "result.pickle"
    try:
        with open(request, "wb") as f:
            pickle.dump({**op, "sys_path": list(sys.path), "cwd": os.getcwd()}, f)
        flag = threading.Event()
        tic = time.perf_counter()
        with _stop_on_signals(flag):
            if mode == "direct":
                child: _Spawned | _Forked | _Direct = _Direct(request, result, tmp, log)
            elif mode == "fork":
                try:
                    child = _Forked(_server(preload, threads), request, result, tmp, log)
                except (EOFError, BrokenPipeError, OSError):
                    _SERVERS.server = None  # a dead server: start a new one, once
                    child = _Forked(_server(preload, threads), request, result, tmp, log)
            else:
                child = _Spawned(request, result, tmp, log, threads)
            stopped, asked, killed = None, 0.0, False
            deadline = None if timeout is None else time.monotonic() + timeout
            try:
                while True:
                    rc = child.wait(_POLL)
                    if rc is not None:
                        break
                    t = time.monotonic()
                    if stopped is None:
                        if flag.is_set() or _STOP.is_set() or _caller_interrupted():
                            stopped = "interrupted"
                        elif deadline is not None and t > deadline:
                            stopped = "timed out"
                        if stopped is not None:
                            child.signal(signal.SIGINT if stopped == "interrupted" else signal.SIGTERM)
                            asked = t
                    elif not killed and t - asked > GRACE:
                        child.signal(signal.SIGKILL)  # it ignored the request: a hung native call
                        killed = True
            except BaseException:
                child.signal(signal.SIGKILL)
                child.wait(30)
                raise
            finally:
                child.close()
            if stopped is None and (flag.is_set() or _STOP.is_set()):
                # a Ctrl-C reaches the child's process group too: the child may end (or crash while
                # shutting down) before this loop looked at the flag; the run was still interrupted
                stopped = "interrupted"
        wall = time.perf_counter() - tic
        reply = None
        try:
            with open(result, "rb") as f:
                reply = pickle.load(f)
        except (OSError, EOFError, pickle.UnpicklingError):
            pass
        component = runfolder.crashed_component(tmp / runfolder.CRASH_LOG)
        return Outcome(reply, rc, stopped, wall, component)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# --- runs ------------------------------------------------------------------------------------------


def run_isolated(
    scenario: Any,
    out_dir: str | Path | None = None,
    progress: bool = False,
    timeout: float | None = None,
    log: str | Path | None = None,
    mode: str | None = None,
    preload: tuple[str, ...] = (),
    threads: int | None = None,
    lock: bool = True,
) -> RunResult:
    """:func:`cosim.engine.run.run_scenario` in a supervised child process.

    Parameters
    ----------
    scenario
        A ``Scenario`` or a scenario file.
    out_dir
        The run folder (default ``[run] output``); locked for the whole run (a
        second run into it is refused, exit 2).
    progress
        The child's progress bar (it inherits stderr).
    timeout
        Seconds; default ``[run] timeout``.  A longer run ends ``timed out``.
    log
        File for the child's stdout/stderr (default: inherited).
    mode
        ``"direct"``, ``"fork"`` (a fork server per calling thread) or ``"spawn"``, see the
        module doc; default :func:`default_mode`.
    preload
        Modules the fork server imports once.
    threads
        Threads per numeric library in the child (sweeps: 1, the parallelism is across runs).
    lock
        Take the folder's lock (False: the caller holds it).

    Returns
    -------
    RunResult; ``UserError`` and ``SimulationError`` of the child are raised
    here as they would be in process.  A child that dies leaves its folder to
    :func:`cosim.engine.output.runfolder.recover_run` (status ``crashed``).
    """
    from cosim.engine.model.scenario import Scenario, load_scenario  # noqa: PLC0415

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if timeout is None:
        timeout = scenario.run.get("timeout")
    if lock:
        with runfolder.locked(runfolder.run_folder(scenario, out_dir)) as out:
            return run_isolated(scenario, out, progress, timeout, log, mode, preload, threads, lock=False)
    out = runfolder.prepare_folder(runfolder.run_folder(scenario, out_dir))
    runfolder.remove_working_files(out)
    previous = runfolder.file_id(out / runfolder.RUN_JSON)  # a previous run's, if any
    op = {"op": "run", "scenario": scenario, "out": str(out), "progress": progress}
    if mode is None:
        mode = default_mode()
    if mode == "direct":
        warm_up(scenario)
    res = _supervise(op, timeout, Path(log) if log else None, mode, preload, threads)
    return _run_result(scenario, out, res, timeout, previous)


def run_scenario_isolated(
    scenario: Any,
    out_dir: str | Path | None = None,
    progress: bool = False,
    timeout: float | None = None,
) -> RunResult:
    """:func:`cosim.engine.run.run_scenario` in a supervised child process (:func:`run_isolated`).

    Native code crashing, hanging or being interrupted ends the run, never
    the caller: status ``crashed``, ``interrupted`` or ``timed out``, the
    results up to then in ``signals.parquet``.  ``UserError`` and
    ``SimulationError`` are raised here as they would be in process.
    """
    return run_isolated(scenario, out_dir, progress=progress, timeout=timeout)


def _run_result(
    scenario: Any, out: Path, res: Outcome, timeout: float | None, previous: tuple | None = None
) -> RunResult:
    """The run's result from how its child ended; the folder always ends up saying the same.

    ``previous`` identifies the run.json a previous run left (:func:`runfolder.file_id`): a child
    that died before it wrote its own must not be reported by the previous run's record.
    """
    kind, value = res.reply if res.reply is not None else (None, None)
    if res.stopped is not None:
        why = "interrupted" if res.stopped == "interrupted" else f"timed out after {timeout:g} s"
        if kind == "result" and value.status == res.stopped:
            return value
        if kind == "result" and value.status in ("interrupted", "failed", "crashed"):
            # stopped on request, whatever the FMU did while it was shut down: say what happened
            return _restate(out, value, res.stopped, why)
        rec = runfolder.recover_run(out, wall_time=res.wall, status=res.stopped, reason=why)
        if rec is not None:
            return rec
        if kind == "result":
            return _restate(out, value, res.stopped, why)
        return _early_end(scenario, out, res.stopped, f"{why} before the simulation started", res.wall)
    if kind == "result":
        return value
    _raise_errors(kind, value)
    if kind == "KeyboardInterrupt":  # interrupted from outside this process (the child alone)
        rec = runfolder.recover_run(out, wall_time=res.wall, status="interrupted", reason="interrupted")
        return rec or _early_end(scenario, out, "interrupted", "interrupted before the simulation started",
                                 res.wall)
    if kind == "error":
        raise SimulationError(f"the run process failed: {value}")
    rc = res.rc
    rec = runfolder.recover_run(out, -rc if rc < 0 else None, rc if rc >= 0 else None, res.wall)
    if rec is not None:
        return rec
    doc = runfolder.read_run_json(out) if runfolder.file_id(out / runfolder.RUN_JSON) != previous else {}
    if doc.get("status") not in (None, "running"):  # died after its folder was complete: that is the result
        return RunResult(doc["status"], out, doc.get("message", ""), doc.get("wall_time", res.wall),
                         doc.get("steps", 0))
    how = f"by {runfolder.signal_name(-rc)}" if rc < 0 else f"with exit code {rc}"
    comp = runfolder.crashed_component(out / runfolder.CRASH_LOG)
    where = f" (loading component {comp!r})" if comp else " (loading the FMUs)"
    log = out / runfolder.CRASH_LOG
    native = f" (native traceback in {log})" if runfolder.has_traceback(log) else ""
    if not native:
        log.unlink(missing_ok=True)
    message = f"the run process died {how} before the simulation started{where}{native}"
    return _early_end(scenario, out, "crashed", message, res.wall)


def _raise_errors(kind: str | None, value: Any) -> None:
    """Raise the child's UserError / SimulationError here, as in process."""
    if kind == "UserError":
        raise UserError(value)
    if kind == "SimulationError":
        raise SimulationError(value)


def _restate(out: Path, value: RunResult, status: str, why: str) -> RunResult:
    doc = runfolder.read_run_json(out)
    t = None
    if value.steps:
        run = doc.get("scenario", {}).get("run", {})
        t = float(run.get("start", 0.0)) + value.steps * float(run.get("step", 0.0))
    when = f" at t = {t:.9g} s" if t is not None else ""
    message = f"{why}{when}; results so far kept in {out / runfolder.SIGNALS}"
    if doc:
        doc.update(status=status, message=message)
        with contextlib.suppress(OSError):
            runfolder.write_run_json(out, doc)
    return RunResult(status, out, message, value.wall_time, value.steps)


def _early_end(scenario: Any, out: Path, status: str, message: str, wall: float) -> RunResult:
    """run.json of a run whose child ended before it wrote one (a previous run's results go)."""
    runfolder.remove_results(out)
    doc = {
        "scenario": scenario.to_dict(),
        "status": status,
        "message": message,
        "wall_time": wall,
        "steps": 0,
        "fmus": {},
        "versions": runfolder.versions(),
        "started": runfolder.now(),
        "source": scenario.source,
    }
    with contextlib.suppress(OSError):
        runfolder.write_run_json(out, doc)
    return RunResult(status, out, message, wall, 0)


# --- validation ------------------------------------------------------------------------------------


def validate_isolated(scenario: Any, timeout: float | None = None) -> dict[str, Any]:
    """:func:`cosim.engine.run.validate_scenario` in a supervised child; a summary of the system.

    Returns ``{"components": n, "connections": n, "order": ["comp.port", ...]}``.
    Bad input raises ``UserError`` (exit 2); a crash of native code raises
    ``SimulationError`` naming the component (exit 1); Ctrl-C raises
    ``KeyboardInterrupt`` (exit 130), also when an FMU hangs in its first step.
    """
    mode = default_mode()
    if mode == "direct":
        warm_up(scenario)
    res = _supervise({"op": "validate", "scenario": scenario}, timeout, None, mode, (), None)
    return _reply_value(res, timeout, f"validating {scenario.source}")


def call_isolated(target: str, *args: Any, what: str, timeout: float | None = None, **kwargs: Any) -> Any:
    """``target(*args, **kwargs)`` in a supervised child, for native code outside a run.

    What a scenario's run is to :func:`run_isolated`, one call is here: a study's measurement that
    steps an FMU outside any system (the FMU's native code must not run in the caller's process).

    Parameters
    ----------
    target : str
        ``"package.module:function"``, imported in the child.
    *args, **kwargs
        Its arguments (pickled; so is the value it returns).
    what : str
        What the call does, for messages: ``"measuring Fig. 2 from BeamPlant19.fmu"``.
    timeout : float, optional
        Seconds before the child is stopped.

    Returns
    -------
    object
        The function's value.  Its ``UserError`` / ``SimulationError`` are raised here; another
        exception, a crash or a timeout raises ``SimulationError`` saying ``what``; Ctrl-C raises
        ``KeyboardInterrupt``.
    """
    mode = default_mode()
    if mode == "direct":
        warm_up()
    res = _supervise({"op": "call", "target": target, "args": args, "kwargs": kwargs}, timeout, None, mode,
                     (), None)
    return _reply_value(res, timeout, what)


def _reply_value(res: Outcome, timeout: float | None, what: str) -> Any:
    """The value a validating or calling child replied, or its ending raised as the caller's error."""
    kind, value = res.reply if res.reply is not None else (None, None)
    if res.stopped == "interrupted":
        raise KeyboardInterrupt(f"interrupted while {what}")
    if res.stopped == "timed out":
        raise SimulationError(f"timed out after {timeout:g} s while {what}")
    if kind == "result":
        return value
    _raise_errors(kind, value)
    if kind == "KeyboardInterrupt":
        raise KeyboardInterrupt(value)
    if kind == "error":
        raise SimulationError(f"failed while {what}: {value}")
    rc = res.rc
    comp = res.component
    how = runfolder.signal_name(-rc) if rc < 0 else f"exit code {rc}"
    who = f"the FMU of component {comp!r}" if comp else "native code"
    raise SimulationError(f"{who} crashed the process ({how}) while {what}")
