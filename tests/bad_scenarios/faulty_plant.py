"""A pythonfmu test FMU that misbehaves on purpose (built by tests/test_cosim_errors.py).

Output ``y`` = 2 * ``u`` delayed by one step.  From ``fail_at`` on it
misbehaves according to ``mode``: 1 -> doStep returns an error with a log
message, 2 -> the output becomes NaN.  ``PickyPlant`` (picky_plant.py)
refuses every communication step but 1 ms.
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status


class FaultyPlant(Fmi2Slave):
    description = "test FMU that fails on purpose"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.fail_at = 0.01
        self.mode = 1
        self.register_variable(Real("u", causality=Fmi2Causality.input, start=0.0))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(
            Real(
                "fail_at", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable, start=0.01
            )
        )
        self.register_variable(
            Integer("mode", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable, start=1)
        )

    def do_step(self, current_time, step_size):
        if current_time + step_size > self.fail_at + 1e-12:
            if self.mode == 1:
                self.log(f"FaultyPlant: solver diverged at t={current_time:.6f}", Fmi2Status.error)
                return False
            if self.mode == 2:
                self.y = float("nan")
                return True
        self.y = 2.0 * self.u
        return True
