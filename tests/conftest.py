"""Fixtures about our FMUs: built once per session, opened through fmpy with the log captured.

And the guard of the fast tier (tests/tier_guard.py): with ``COSIM_TEST_TIER=fast`` (``make
test-fast``) a test not marked ``process`` that starts a Python process or forks fails and says to
mark it, so the tier stays in-process and fast.
"""

from __future__ import annotations

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi2 import defaultCallbacks as _fmi2_defaults
from fmpy.fmi3 import FMU3Slave

# the guard of the fast tier and the session's hygiene: hooks and a fixture, registered by being
# names of this conftest
from tier_guard import (  # noqa: F401
    _no_process_left_behind,
    pytest_configure,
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
