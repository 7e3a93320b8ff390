"""A pythonfmu test FMU with a fixed internal step: it refuses every communication step but 1 ms."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Real
from pythonfmu.enums import Fmi2Status


class PickyPlant(Fmi2Slave):
    description = "test FMU that only accepts a 1 ms communication step"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input, start=0.0))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        if abs(step_size - 1e-3) > 1e-12:
            self.log(
                f"PickyPlant: communication step {step_size:g} s not supported, use 0.001 s", Fmi2Status.error
            )
            return False
        self.y = self.u
        return True
