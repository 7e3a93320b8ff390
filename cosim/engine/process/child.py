"""The child side of :mod:`cosim.engine.process.isolate`: where FMUs and user blocks run.

``python -m cosim.engine.process.child REQUEST RESULT``
    Reads the pickled request (``{"op": "run" | "validate", "scenario", ...,
    "sys_path", "cwd"}``, or ``{"op": "call", "target": "module:function", "args",
    "kwargs", ...}``), runs it and writes a pickled ``(kind, value)`` to
    ``RESULT`` (atomically): ``("result", RunResult, a validation
    summary or the call's value)``, or the error to raise in the parent (``"UserError"``,
    ``"SimulationError"``, ``"KeyboardInterrupt"``, ``"error"`` with a
    traceback).  No result file means the process died; the parent then
    recovers the run folder.
``python -m cosim.engine.process.child --server MODULE...``
    The fork server: imports the modules once, then forks one child per
    request line on stdin (``{"request", "result", "tmp", "log"}``) and
    replies ``{"pid": n}`` and then ``{"rc": code}`` on stdout.

Every child dies with its parent (``PR_SET_PDEATHSIG``; a spawned child also
watches its stdin pipe).  While it runs, ``faulthandler`` writes a native
crash's Python traceback to ``crash.log`` (in the run folder; in the child's
temporary folder when validating or calling) after lines naming the component being
called; the parent reads them to name the component whose FMU crashed.
"""

from __future__ import annotations

import contextlib
import ctypes
import faulthandler
import importlib
import json
import os
import pickle
import signal
import sys
import tempfile
import threading
import traceback
from pathlib import Path
from typing import Any, NoReturn

_PR_SET_PDEATHSIG = 1
#: SIGINTs seen (the first interrupts the run; later ones are ignored so the run folder is written whole)
_SEEN: list[int] = []


def die_with_parent(parent: int) -> None:
    """Be killed when ``parent`` ends (Linux); exit at once if it already has."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:
        os._exit(1)


def _watch_stdin() -> None:
    """End of stdin means the parent is gone (where PR_SET_PDEATHSIG does not exist)."""

    def watch() -> None:
        try:
            while os.read(0, 4096):
                pass
        except OSError:
            pass
        os.kill(os.getpid(), signal.SIGKILL)

    threading.Thread(target=watch, name="cosim-parent-watch", daemon=True).start()


def _one_interrupt() -> None:
    """The first SIGINT interrupts the run; later ones are ignored.

    Ctrl-C in a terminal reaches the child twice: from the terminal and from
    the supervising parent.
    """

    def handler(signum, frame):
        if not _SEEN:
            _SEEN.append(signum)
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)


def _setup(tmp: str) -> None:
    _one_interrupt()
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    os.environ["TMPDIR"] = tmp
    tempfile.tempdir = tmp  # extracted FMUs go to the folder the parent removes, whatever happens


def _outcome(req: dict[str, Any], tmp: Path) -> tuple[str, Any]:
    try:
        from cosim.engine import run as cosim_run
        from cosim.engine.output import runfolder
    except KeyboardInterrupt:  # Ctrl-C while the simulation stack is still being imported
        return "KeyboardInterrupt", "interrupted"
    from cosim.engine.errors import SimulationError, UserError

    if req["op"] == "run":
        folder = Path(req["out"])
        folder.mkdir(parents=True, exist_ok=True)
    else:
        folder = tmp
    log_path = folder / runfolder.CRASH_LOG
    try:
        log = open(log_path, "a")  # noqa: SIM115 - must stay open until the process ends or the run does
    except OSError:
        log = None
    if log is not None:
        faulthandler.enable(file=log, all_threads=False)

        def note(text: str) -> None:
            try:
                log.write(text)
                log.flush()
            except OSError:
                pass

        cosim_run._plan_hook = lambda plan: note(runfolder.plan_line(plan))
        cosim_run._component_hook = lambda name: note(runfolder.component_line(name))
    if req["op"] == "run":
        from cosim.engine.process import priority  # noqa: PLC0415

        cosim_run._priority_hook = priority.request   # [run] rt_priority: asked here, in the child only
    try:
        if req["op"] == "call":
            module, _, name = req["target"].partition(":")
            return "result", getattr(importlib.import_module(module), name)(*req["args"], **req["kwargs"])
        if req["op"] == "run":
            return "result", cosim_run.run_scenario(
                req["scenario"], out_dir=folder, progress=req["progress"], lock=False
            )
        system = cosim_run.validate_scenario(req["scenario"])
        return "result", {
            "components": len(system.components),
            "connections": len(system.connections),
            "order": [f"{c}.{p}" for c, p in system.read_order()],  # the ports a step reads
        }
    except UserError as exc:
        return "UserError", str(exc)
    except SimulationError as exc:
        return "SimulationError", str(exc)
    except KeyboardInterrupt as exc:
        return "KeyboardInterrupt", str(exc) or "interrupted"
    except Exception:  # a bug: the parent reports it as a failure with the traceback
        return "error", traceback.format_exc()
    finally:
        if log is not None:
            faulthandler.disable()
            log.close()
            log_path.unlink(missing_ok=True)


def serve(request: str, result: str, tmp: str) -> int:
    """Run one request and write its outcome; the body of every child."""
    with open(request, "rb") as f:
        req = pickle.load(f)
    sys.path[:] = req["sys_path"]  # the parent's: blocks given as "module:Class" import the same
    try:
        os.chdir(req["cwd"])
    except OSError:
        pass
    outcome = _outcome(req, Path(tmp))
    part = f"{result}.part"
    with open(part, "wb") as f:
        pickle.dump(outcome, f)
    os.replace(part, result)
    return 0


def run_forked(req: dict[str, str], parent: int) -> NoReturn:
    """The body of a forked child (of the fork server, or of the supervising process itself).

    ``req``: ``request``, ``result``, ``tmp`` and ``log`` (a file for stdout and stderr, or "").
    Leaves with ``os._exit``: no atexit hook or buffered output of the parent runs twice.
    """
    code = 1
    try:
        die_with_parent(parent)
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        os.close(devnull)
        if req["log"]:
            fd = os.open(req["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(fd, 1)
            os.dup2(fd, 2)
            os.close(fd)
        _setup(req["tmp"])
        code = serve(req["request"], req["result"], req["tmp"])
        trace_imports()
    except BaseException:  # noqa: BLE001 - report anything, then leave without running atexit hooks
        traceback.print_exc()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def trace_imports() -> None:
    """With ``COSIM_TRACE_IMPORTS=FILE``, write the modules this child has loaded (one per line).

    How to see what a run really imports (the start-up cost of a child); the tests use it to
    keep plotting, solver and table libraries out of a run.
    """
    path = os.environ.get("COSIM_TRACE_IMPORTS")
    if path:
        with contextlib.suppress(OSError), open(path, "w") as f:
            f.write("\n".join(sorted(sys.modules)) + "\n")


def server_main(preload: list[str]) -> int:
    """The fork server (see the module doc)."""
    die_with_parent(int(os.environ.get("COSIM_PARENT_PID", os.getppid())))
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the supervisor decides; its children handle it
    for name in ["cosim.engine.run", *preload]:
        try:
            __import__(name)
        except Exception:  # noqa: BLE001 - a module that fails here fails in the run, with its message
            pass
    return serve_requests(sys.stdin.buffer, sys.stdout.buffer)


def forked_server(requests: int, replies: int, parent: int, tmp: str) -> NoReturn:
    """A fork server forked from its supervisor (which imported the stack): requests and replies
    on the two pipe descriptors; every other descriptor inherited is closed first (another
    server's pipe or a folder's lock held here would outlive their owner's release)."""
    code = 1
    try:
        die_with_parent(parent)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        for fd in map(int, os.listdir("/proc/self/fd") if os.path.isdir("/proc/self/fd") else ()):
            if fd > 2 and fd not in (requests, replies):
                with contextlib.suppress(OSError):
                    os.close(fd)
        os.environ["TMPDIR"] = tmp
        tempfile.tempdir = tmp
        code = serve_requests(os.fdopen(requests, "rb"), os.fdopen(replies, "wb", buffering=0))
    except BaseException:  # noqa: BLE001 - report anything, then leave without running atexit hooks
        traceback.print_exc()
    finally:
        os._exit(code)


def serve_requests(inp: Any, out: Any) -> int:
    """The server's loop: fork one child per request line, reply its pid and then its exit code."""
    me = os.getpid()
    for line in inp:
        req = json.loads(line)
        pid = os.fork()
        if pid == 0:  # the run's own process
            run_forked(req, me)
        if not _reply(out, {"pid": pid}):  # the supervisor is gone: still reap the child
            os.waitpid(pid, 0)
            break
        status = os.waitpid(pid, 0)[1]
        if not _reply(out, {"rc": os.waitstatus_to_exitcode(status)}):
            break
    return 0


def _reply(out: Any, msg: dict[str, Any]) -> bool:
    try:
        out.write(json.dumps(msg).encode() + b"\n")
        out.flush()
    except BrokenPipeError:
        return False
    return True


def main(argv: list[str]) -> int:
    """Entry point of the child process: run one request, or serve requests with ``--server``.

    Parameters
    ----------
    argv : list of str
        The request and result file names, or ``--server`` and its arguments.
    """
    if argv and argv[0] == "--server":
        return server_main(argv[1:])
    die_with_parent(int(os.environ.get("COSIM_PARENT_PID", os.getppid())))
    _watch_stdin()
    request, result = argv[0], argv[1]
    tmp = str(Path(result).parent)
    _setup(tmp)
    code = serve(request, result, tmp)
    trace_imports()
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
