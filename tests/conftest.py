"""Fixtures about our FMUs: built once per session, opened through fmpy with the log captured.

And the guard of the fast tier (tests/tier_guard.py): with ``COSIM_TEST_TIER=fast`` (``make
test-fast``) a test not marked ``process`` that starts a Python process or forks fails and says to
mark it, so the tier stays in-process and fast.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi2 import defaultCallbacks as _fmi2_defaults
from fmpy.fmi3 import FMU3Slave

# the guard of the fast tier: its hooks, registered by being names of this conftest
from tier_guard import (  # noqa: F401
    pytest_runtest_call,
    pytest_runtest_makereport,
    pytest_runtest_setup,
    pytest_runtest_teardown,
)

from cosim import fmus

_UNZIPPED: dict[str, str] = {}


class FmuInstance:
    """One Co-Simulation instance of an FMU through fmpy (FMI 2.0 or 3.0), with its log captured."""

    def __init__(self, path, name="inst", token=None, logging_on=False, start_time=0.0, initialize=True,
                 parameters=None, logs=None):
        path = str(path)
        self.md = read_model_description(path)
        self.version = int(self.md.fmiVersion[0])
        if path not in _UNZIPPED:
            _UNZIPPED[path] = extract(path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.type = {v.name: v.type for v in self.md.modelVariables}
        self.logs: list[tuple[int, str, str]] = [] if logs is None else logs
        ident = self.md.coSimulation.modelIdentifier
        if self.version == 2:
            self.fmu = FMU2Slave(guid=token or self.md.guid, unzipDirectory=_UNZIPPED[path],
                                 modelIdentifier=ident, instanceName=name)
            cb = fmi2CallbackFunctions()
            self._logger = fmi2CallbackLoggerTYPE(
                # FMI 2.0 messages are printf formats: undo the '%%' escaping for reading
                lambda env, inst, status, cat, msg: self.logs.append(
                    (status, cat.decode(), msg.decode().replace("%%", "%"))))
            cb.logger = self._logger
            cb.allocateMemory = _fmi2_defaults.allocateMemory
            cb.freeMemory = _fmi2_defaults.freeMemory
            self._callbacks = cb
            self.fmu.instantiate(callbacks=cb, loggingOn=logging_on)
        else:
            self.fmu = FMU3Slave(guid=token or self.md.instantiationToken, unzipDirectory=_UNZIPPED[path],
                                 modelIdentifier=ident, instanceName=name)
            self.fmu.instantiate(loggingOn=logging_on, logMessage=lambda env, status, cat, msg:
                                 self.logs.append((status, cat.decode(), msg.decode())))
        self.freed = False
        if parameters:
            self.set(**parameters)
        if initialize:
            self.initialize(start_time)

    def initialize(self, start_time=0.0):
        if self.version == 2:
            self.fmu.setupExperiment(startTime=start_time)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=start_time)
        self.fmu.exitInitializationMode()

    def set(self, **values):
        for name, value in values.items():
            vr = [self.vr[name]]
            if self.type[name] in ("Real", "Float64"):
                (self.fmu.setReal if self.version == 2 else self.fmu.setFloat64)(vr, [float(value)])
            else:
                (self.fmu.setInteger if self.version == 2 else self.fmu.setInt32)(vr, [int(value)])

    def get(self, *names):
        vrs = [self.vr[n] for n in names]
        return list((self.fmu.getReal if self.version == 2 else self.fmu.getFloat64)(vrs))

    def step(self, t, h):
        self.fmu.doStep(t, h)

    def errors(self):
        return [m for s, _, m in self.logs if s >= 3]

    def free(self):
        if not self.freed:
            self.fmu.freeInstance()
            self.freed = True


@pytest.fixture
def open_fmu():
    """Factory: ``open_fmu(path, **kw) -> FmuInstance``; every instance is freed at teardown."""
    opened: list[FmuInstance] = []

    def factory(path, **kw):
        inst = FmuInstance(path, **kw)
        opened.append(inst)
        return inst

    yield factory
    for inst in opened:
        try:
            inst.free()
        except Exception:
            pass


@pytest.fixture(scope="session")
def built_fmus():
    """Build all FMUs once (no-op when current); returns {(name, fmi_version, kind): path}."""
    fmus.build_all()
    from cosim.fmus.build import target_path, targets

    return {t: target_path(*t) for t in targets()}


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
