"""A pythonfmu test FMU that kills its process on purpose (built by tests/test_cosim_crash.py).

Output ``y`` = 2 * ``u`` delayed by one step, like ``faulty_plant.py``.  The
doStep at ``crash_at`` (s) does not return: ``mode`` 1 reads address 0
(SIGSEGV, as a native bug in a vendor's FMU would), 2 calls ``abort()``
(SIGABRT, a failed assertion in C).
"""

import ctypes
import os

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real


class CrashingPlant(Fmi2Slave):
    description = "test FMU that crashes its process on purpose"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.crash_at = 1.0
        self.mode = 1
        self.register_variable(Real("u", causality=Fmi2Causality.input, start=0.0))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(
            Real(
                "crash_at", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable, start=1.0
            )
        )
        self.register_variable(
            Integer("mode", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable, start=1)
        )

    def do_step(self, current_time, step_size):
        if current_time >= self.crash_at - 1e-9:
            if self.mode == 1:
                ctypes.string_at(0)
            elif self.mode == 2:
                os.abort()
        self.y = 2.0 * self.u
        return True
