"""The child side of :func:`cosim.engine.run.run_scenario_isolated`.

Invoked as ``python -m cosim.engine.child RESULT_FD``.

Reads a pickled ``{"scenario", "out", "progress", "sys_path"}`` from stdin,
runs :func:`cosim.engine.run.run_scenario` and writes a pickled ``(kind, value)``
to the file descriptor ``RESULT_FD``: ``("result", RunResult)``, or the
error to raise in the parent (``"UserError"``, ``"SimulationError"``,
``"KeyboardInterrupt"``, ``"error"`` with a traceback).  Nothing written
means the process died; the parent then calls :func:`cosim.engine.run.recover_run`.

While it runs, ``faulthandler`` writes a native crash's Python traceback to
``crash.log`` in the run folder, after one line mapping the compiled step
plan's line numbers to components; ``recover_run`` reads both to name the
component whose FMU crashed.  A run that ends normally removes the file.
"""

from __future__ import annotations

import faulthandler
import json
import os
import pickle
import signal
import sys
import traceback
from pathlib import Path
from typing import Any


def _one_interrupt() -> None:
    """The first SIGINT interrupts the run; later ones are ignored so the run folder is written whole.

    Ctrl-C in a terminal reaches the child twice: from the terminal and
    forwarded by the parent.
    """
    seen = []

    def handler(signum, frame):
        if not seen:
            seen.append(signum)
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)


def _outcome(payload: dict[str, Any]) -> tuple[str, Any]:
    from cosim.engine import run as cosim_run
    from cosim.engine.errors import SimulationError, UserError

    out = Path(payload["out"])
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / cosim_run.CRASH_LOG
    log = open(log_path, "a")  # noqa: SIM115 - must stay open until the process ends or the run does
    faulthandler.enable(file=log, all_threads=False)

    def plan_lines(plan) -> None:
        log.write(cosim_run._PLAN_LINES + json.dumps(cosim_run.plan_owners(plan)) + "\n")
        log.flush()

    cosim_run._plan_hook = plan_lines
    try:
        res = cosim_run.run_scenario(payload["scenario"], out_dir=out, progress=payload["progress"])
        return "result", res
    except UserError as exc:
        return "UserError", str(exc)
    except SimulationError as exc:
        return "SimulationError", str(exc)
    except KeyboardInterrupt as exc:
        return "KeyboardInterrupt", str(exc)
    except Exception:  # a bug: the parent reports it as a failure with the traceback
        return "error", traceback.format_exc()
    finally:
        faulthandler.disable()
        log.close()
        log_path.unlink(missing_ok=True)


def main() -> int:
    _one_interrupt()
    fd = int(sys.argv[1])
    os.set_inheritable(fd, False)  # a process an FMU starts must not hold the parent's read open
    payload = pickle.loads(sys.stdin.buffer.read())
    sys.path[:] = payload["sys_path"]  # the parent's: blocks given as "module:Class" import the same
    outcome = _outcome(payload)
    with os.fdopen(fd, "wb") as f:
        pickle.dump(outcome, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
