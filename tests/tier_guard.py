"""The guard of the fast tier: ``make test-fast`` (``COSIM_TEST_TIER=fast``) runs in process only.

A test not marked ``@pytest.mark.process`` that starts a Python process (``subprocess``,
``multiprocessing``, ``os.posix_spawn``) or forks, in its own code or in any fixture it uses, fails
and says to mark it.  Other programs (the C compiler for a build the cache lacks, git) may run.
tests/conftest.py registers these hooks; tests/test_tier_guard.py checks them.
"""

from __future__ import annotations

import contextlib
import multiprocessing.util
import os
import subprocess
import sys

import pytest

__all__ = ["pytest_runtest_call", "pytest_runtest_makereport", "pytest_runtest_setup",
           "pytest_runtest_teardown"]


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


def _guarded(item: pytest.Item) -> bool:
    return os.environ.get("COSIM_TEST_TIER") == "fast" and not item.get_closest_marker("process")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item):
    """In ``make test-fast``, a test not marked ``process`` may start no Python process (fixtures too)."""
    if not _guarded(item):
        return (yield)
    with _in_process_only(item):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    if not _guarded(item):
        return (yield)
    with _in_process_only(item):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item, nextitem):
    if not _guarded(item):
        return (yield)
    with _in_process_only(item):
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
