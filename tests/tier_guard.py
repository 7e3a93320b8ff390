"""The guard of the fast tier: ``make test-fast`` (``COSIM_TEST_TIER=fast``) runs in process only.

A test not marked ``@pytest.mark.process`` that starts a Python process (``subprocess``,
``multiprocessing``, ``os.posix_spawn``) or forks, in its own code or in any fixture it uses, fails
and says to mark it.  Other programs (the C compiler for a build the cache lacks, git) may run.

And the hygiene of every session: no tqdm monitor thread (see :func:`pytest_configure`), and no
process left behind when the session ends (:func:`_no_process_left_behind`).
tests/conftest.py registers these hooks; tests/test_tier_guard.py checks them.
"""

from __future__ import annotations

import contextlib
import multiprocessing.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

__all__ = ["_no_process_left_behind", "pytest_configure", "pytest_runtest_call", "pytest_runtest_makereport",
           "pytest_runtest_setup", "pytest_runtest_teardown"]


def _is_python(argv0: object) -> bool:
    """Whether ``argv0`` names a Python interpreter or our CLI (the C compiler, git, ... may run)."""
    name = str(argv0).split()[0] if str(argv0).strip() else ""
    return "python" in os.path.basename(name) or name == sys.executable or "cosim" in name


@contextlib.contextmanager
def _in_process_only(item: pytest.Item):
    """Refuse Python processes and forks while ``item`` runs a phase (setup, call or teardown).

    Patched at the lowest common points, so that a module- or session-scoped fixture (set up before
    any function-scoped fixture could patch anything), ``from subprocess import Popen``,
    ``multiprocessing`` (fork, spawn or forkserver) and ``os.posix_spawn`` are all caught.  A refusal
    raises, and is also remembered: a test whose code swallows the exception still fails saying why.
    """
    refused = item.stash.setdefault(_REFUSED, [])

    def refuse(what: str) -> None:
        refused.append(what)
        raise RuntimeError(f"{item.nodeid} starts {what}: mark it @pytest.mark.process "
                           "(`make test-fast` runs in process only)")

    real_execute = subprocess.Popen._execute_child
    real_spawnv = multiprocessing.util.spawnv_passfds
    real = {name: getattr(os, name) for name in ("fork", "forkpty", "posix_spawn", "posix_spawnp")
            if hasattr(os, name)}

    def execute_child(self, args, executable, *rest, **kw):
        argv0 = executable or (args[0] if isinstance(args, (list, tuple)) else args)
        if _is_python(argv0):
            refuse(f"a Python process ({argv0})")
        return real_execute(self, args, executable, *rest, **kw)

    def spawnv_passfds(path, args, passfds):
        refuse(f"a multiprocessing process ({path})")

    def spawn(name):
        def guarded(path, *a, **kw):
            if _is_python(path):
                refuse(f"a Python process ({path}, os.{name})")
            return real[name](path, *a, **kw)
        return guarded

    subprocess.Popen._execute_child = execute_child
    multiprocessing.util.spawnv_passfds = spawnv_passfds
    for name in real:
        setattr(os, name, spawn(name) if name.startswith("posix") else
                (lambda *a, _n=name, **k: refuse(f"a forked process (os.{_n})")))
    try:
        yield
    finally:
        subprocess.Popen._execute_child = real_execute
        multiprocessing.util.spawnv_passfds = real_spawnv
        for name, fn in real.items():
            setattr(os, name, fn)


_REFUSED = pytest.StashKey[list]()


def _guarded(item: pytest.Item):
    """The guard for a phase of ``item``: in the fast tier unless it is marked ``process``."""
    if os.environ.get("COSIM_TEST_TIER") == "fast" and not item.get_closest_marker("process"):
        return _in_process_only(item)
    return contextlib.nullcontext()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item):
    """In ``make test-fast``, a test not marked ``process`` may start no Python process (fixtures too)."""
    with _guarded(item):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    with _guarded(item):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item, nextitem):
    with _guarded(item):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    """A refused process start fails the test even where its code caught the exception."""
    report = yield
    refused = item.stash.get(_REFUSED, None)
    if refused and not report.failed:
        report.outcome = "failed"
        report.longrepr = (f"{item.nodeid} starts {refused[0]}: mark it @pytest.mark.process "
                           "(`make test-fast` runs in process only)")
    item.stash[_REFUSED] = []  # each phase reports its own refusals
    return report


# --- one thread, and no process left behind ----------------------------------------------------------


def pytest_configure(config):
    """No tqdm monitor thread in the test process (tqdm starts one for every bar, even a disabled one).

    With a second thread alive, ``cosim.engine.process.isolate.default_mode`` isolates runs through
    a fork server instead of forking directly (a thread could hold a lock at the fork): after the
    first in-process sweep every later in-process run would take the other path, and the server
    of the main thread would live until the interpreter exits (CI's ``ResourceWarning: subprocess
    ... is still running`` and unclosed FileIO).  Tests then run as one-threaded user code does.
    """
    import tqdm

    tqdm.tqdm.monitor_interval = 0


#: helpers that live as long as this process by design (multiprocessing's, ended by our exit)
_HELPERS = ("multiprocessing.resource_tracker", "multiprocessing.forkserver")


def _live_children() -> list[str]:
    """``pid cmdline`` of each running (not zombie) child of this process, from /proc (helpers not)."""
    me, out = os.getpid(), []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            stat = (p / "stat").read_text().rsplit(")", 1)[1].split()
            if int(stat[1]) == me and stat[0] != "Z":
                cmd = (p / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                if not any(h in cmd for h in _HELPERS):
                    out.append(f"{p.name} {cmd}")
        except (OSError, ValueError, IndexError):
            continue  # ended while we looked
    return out


@pytest.fixture(scope="session", autouse=True)
def _no_process_left_behind():
    """After the session's last test: stop the fork server a run may have left in this thread, and
    fail (an error at that test's teardown, also under pytest-xdist) on any other live child."""
    yield
    isolate = sys.modules.get("cosim.engine.process.isolate")
    server = getattr(getattr(isolate, "_SERVERS", None), "server", None)
    if server is not None:
        server.stop()
        isolate._SERVERS.server = None
    left = _live_children()
    if left:
        pytest.fail("processes left behind by the tests (no process may outlive its test):\n  "
                    + "\n  ".join(left), pytrace=False)
