"""One run of a sweep, isolated in its own process, and its completion marker.

The Dask task :func:`execute_run` never runs FMU code in the worker itself.
Each run executes in a process of its own, so native code that crashes (a
segfault in a vendor's FMU) ends that run only; the run is recorded as
failed with the signal and the end of its log.

Two ways to get that process (``COSIM_SWEEP_ISOLATION``):

``fork`` (default on POSIX)
    One *run server* per worker thread: a Python subprocess that imports the
    simulation stack once (fmpy, numba kernels, pandas, pyarrow: ~2 s) and
    then ``os.fork()``-s a fresh child per run.  The child has its own address
    space, like a new process, without paying the imports again.  The server
    itself never loads an FMU or starts a thread pool, so forking it is safe.
``spawn``
    A new ``python`` process per run (slower start, nothing shared).

The marker ``sweep_result.json`` (key, status, message, wall time, steps,
metrics) is written last and atomically: a folder without it is an
unfinished run, whatever else it holds.
"""

from __future__ import annotations

import json
import os
import select
import shutil
import signal
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any

from cosim.engine.errors import UserError

#: Statuses of a run that is done for good (not re-run on resume).
FINISHED = ("ok", "failed")
#: The completion marker in each run folder.
MARKER = "sweep_result.json"
#: Signals that mean "stopped from outside", not "this run is broken": such a run is re-run.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL, signal.SIGHUP)
#: Modules the run server imports once, so that forked runs start at once.
PRELOAD = (
    "numpy",
    "scipy.linalg",
    "pandas",
    "pyarrow.parquet",
    "fmpy",
    "control",
    "controller.adaptive",
    "cosim.engine.run",
    "cosim.study.metrics",
)


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write JSON so that a reader sees the old file or the whole new one, never half."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(obj, indent=1, sort_keys=True, default=str))
    os.replace(tmp, path)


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


def child_main(spec_path: str) -> int:
    """Body of a run's own process: run the scenario, compute its metrics, write the marker."""
    spec = json.loads(Path(spec_path).read_text())
    run_dir = Path(spec["run_dir"])
    result: dict[str, Any] = {"key": spec["key"], "index": spec["index"], "steps": 0, "metrics": {}}
    t0 = time.perf_counter()
    try:
        from cosim.engine.run import run_scenario
        from cosim.engine.scenario import Scenario

        sc = Scenario.from_dict(spec["scenario"], source=spec["source"])
        res = run_scenario(sc, out_dir=run_dir, progress=False)
        result.update(status=str(res.status), message=str(res.message or ""), steps=int(res.steps or 0))
    except UserError as exc:  # bad input found when the system is built (a value the FMU refuses, ...)
        result.update(status="failed", message=str(exc))
    except KeyboardInterrupt:
        result.update(status="interrupted", message="interrupted")
    except Exception as exc:  # noqa: BLE001 - e.g. an FMU binary that does not load: this run fails, said why
        traceback.print_exc()  # the whole story stays in sweep_run.log
        result.update(status="failed", message=f"{type(exc).__name__}: {exc}")
    result["wall_time"] = time.perf_counter() - t0
    changed = _changed_fmus(run_dir, spec.get("fmu_hashes", {}))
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
    return 0


def child_env() -> dict[str, str]:
    """Environment of run processes: this package importable, one thread per run."""
    root = str(Path(__file__).resolve().parents[3])
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    # The parallelism is across runs; threads inside one run would only oversubscribe the cores.
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        env[var] = "1"
    return env


# --- the run server (fork isolation) -------------------------------------------------------


def server_main() -> int:
    """The run server: read ``{"spec", "log", "cwd"}`` lines on stdin, fork one child per line.

    Replies on stdout: ``{"pid": n}`` when the child started, then
    ``{"rc": code}`` (negative: killed by that signal) when it ended.  Exits on
    end of input, i.e. when its worker goes away.
    """
    for name in PRELOAD:
        try:
            __import__(name)
        except Exception:  # noqa: BLE001 - a module that fails here fails in the run, with its message
            pass
    out = sys.stdout.buffer
    for line in sys.stdin.buffer:
        req = json.loads(line)
        out.flush()
        pid = os.fork()
        if pid == 0:  # the run's own process
            code = 1
            try:
                fd = os.open(req["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
                os.dup2(fd, 1)
                os.dup2(fd, 2)
                os.close(fd)
                devnull = os.open(os.devnull, os.O_RDONLY)
                os.dup2(devnull, 0)
                signal.signal(signal.SIGINT, signal.default_int_handler)
                if req.get("cwd"):
                    os.chdir(req["cwd"])
                code = child_main(req["spec"])
            except BaseException:  # noqa: BLE001 - report anything, then leave without running atexit hooks
                traceback.print_exc()
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(code)
        _reply(out, {"pid": pid})  # if the worker is gone, still reap the child below
        status = os.waitpid(pid, 0)[1]
        if not _reply(out, {"rc": os.waitstatus_to_exitcode(status)}):
            break
    return 0


def _reply(out: Any, msg: dict[str, Any]) -> bool:
    """Send one reply line; False when the worker is gone (then the server just ends)."""
    try:
        out.write(json.dumps(msg).encode() + b"\n")
        out.flush()
    except BrokenPipeError:
        return False
    return True


_SERVER_CODE = "import sys; from cosim.study.sweep.execute import server_main; sys.exit(server_main())"
_CHILD_CODE = (
    "import sys; from cosim.study.sweep.execute import child_main; sys.exit(child_main(sys.argv[1]))"
)


class _Server:
    """The worker's handle on its run server: start it, send a run, wait for its end."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _SERVER_CODE],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=child_env(),
            bufsize=0,
        )
        self.buf = b""

    def alive(self) -> bool:
        return self.proc.poll() is None

    def _line(self, deadline: float | None) -> dict[str, Any] | None:
        """Next reply, or None on timeout; raises EOFError when the server died."""
        fd = self.proc.stdout.fileno()
        while b"\n" not in self.buf:
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            ready, _, _ = select.select([fd], [], [], wait)
            if not ready:
                return None
            chunk = os.read(fd, 65536)
            if not chunk:
                raise EOFError("run server ended")
            self.buf += chunk
        line, self.buf = self.buf.split(b"\n", 1)
        return json.loads(line)

    def run(self, spec: Path, log: Path, cwd: str | None, timeout: float | None) -> int | None:
        """Exit code of the run's process (negative: signal); None when it timed out (then killed)."""
        self.proc.stdin.write(json.dumps({"spec": str(spec), "log": str(log), "cwd": cwd}).encode() + b"\n")
        pid = self._line(None)["pid"]
        deadline = None if timeout is None else time.monotonic() + timeout
        reply = self._line(deadline)
        if reply is None:
            os.kill(pid, signal.SIGKILL)
            self._line(None)
            return None
        return int(reply["rc"])


_SERVERS = threading.local()


def _run_forked(spec: Path, log: Path, cwd: str | None, timeout: float | None) -> int | None:
    server = getattr(_SERVERS, "server", None)
    if server is None or not server.alive():
        server = _SERVERS.server = _Server()
    try:
        return server.run(spec, log, cwd, timeout)
    except (EOFError, BrokenPipeError, OSError):
        # The server itself went away (stopped from outside): this run did not finish.
        _SERVERS.server = None
        return -int(signal.SIGTERM)


def _run_spawned(spec: Path, log: Path, cwd: str | None, timeout: float | None) -> int | None:
    with log.open("w") as f:
        proc = subprocess.Popen(
            [sys.executable, "-c", _CHILD_CODE, str(spec)],
            stdout=f,
            stderr=subprocess.STDOUT,
            env=child_env(),
            cwd=cwd or None,
        )
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return None


def isolation() -> str:
    """``fork`` or ``spawn`` (``COSIM_SWEEP_ISOLATION``; fork where the OS has it)."""
    mode = os.environ.get("COSIM_SWEEP_ISOLATION", "fork" if hasattr(os, "fork") else "spawn")
    if mode not in ("fork", "spawn"):
        raise UserError(f"COSIM_SWEEP_ISOLATION={mode!r}: use 'fork' or 'spawn'")
    return mode


def _log_tail(path: Path, n: int = 12) -> str:
    try:
        lines = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return " | ".join(lines[-n:])


def _recover(run_dir: Path, signum: int) -> None:
    """Keep what a crashed run simulated: its signals.parquet and a run.json saying "crashed"."""
    from cosim.engine.run import recover_run  # noqa: PLC0415

    try:
        recover_run(run_dir, signum)
    except Exception:  # noqa: BLE001 - recovery is best effort; the run is reported failed either way
        pass


def execute_run(task: dict[str, Any]) -> dict[str, Any]:
    """Run one scenario in a process of its own and return its marker dict (the Dask task).

    ``task``: ``index``, ``key``, ``scenario`` (resolved dict), ``source``,
    ``run_dir``, ``timeout`` (s or None), ``cwd``, ``fmu_hashes`` (component
    -> sha256 the key was made of; a run that loaded another file is
    ``stale``, not finished).  A run process killed by a
    crash signal (SIGSEGV, SIGABRT, ...) is a failed run; one stopped from
    outside (SIGINT, SIGTERM, SIGKILL) leaves no marker, so a re-run redoes it.
    """
    run_dir = Path(task["run_dir"])
    if run_dir.exists():  # leftovers of an interrupted attempt
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    spec = run_dir / "sweep_spec.json"
    write_json_atomic(spec, task)
    log = run_dir / "sweep_run.log"
    t0 = time.perf_counter()
    runner = _run_forked if isolation() == "fork" else _run_spawned
    rc = runner(spec, log, task.get("cwd"), task.get("timeout"))
    marker = run_dir / MARKER
    if rc == 0 and marker.is_file():
        return json.loads(marker.read_text())
    result = {
        "key": task["key"],
        "index": task["index"],
        "steps": 0,
        "metrics": {},
        "wall_time": time.perf_counter() - t0,
    }
    if rc is None:
        result.update(status="failed", message=f"timed out after {task['timeout']} s")
    elif rc < 0 and -rc in [int(s) for s in STOP_SIGNALS]:
        result.update(status="interrupted", message=f"run process stopped by {signal.Signals(-rc).name}")
        return result  # no marker: not finished
    elif rc < 0:
        name = signal.Signals(-rc).name
        result.update(status="failed", message=f"run process crashed ({name}): {_log_tail(log)}")
        _recover(run_dir, -rc)
    else:
        result.update(status="failed", message=f"run process exited with code {rc}: {_log_tail(log)}")
    write_json_atomic(marker, result)
    return result
