"""The Sum2 FMU's interface: out = k1 in1 + k2 in2 (direct feedthrough).

The C model is ``c/sum.c``: the FMU form of cosim's ``Sum`` block with two
inputs (``signs = [k1, k2]``) and of ``Gain`` (``k1 = k``, ``k2 = 0``), used by
``cosim export-ssp`` so that the measurement sum y = G[u] + d of eq. (1) can be
written into an SSP as an FMU.  Value references: in1=1, in2=2, out=3, k1=4, k2=5.
"""

from __future__ import annotations

from .modeldesc import Structure, Variable
from .package import FmuSpec


def sum_spec(fmi_version: int = 2) -> FmuSpec:
    """The :class:`~fmus.package.FmuSpec` of the Sum2 FMU (Co-Simulation)."""
    variables = [
        Variable("time", 0, "independent", "continuous", description="simulation time", unit="s"),
        Variable("in1", 1, "input", "continuous", start=0.0, description="first input"),
        Variable("in2", 2, "input", "continuous", start=0.0, description="second input"),
        Variable("out", 3, "output", "continuous", description="k1 in1 + k2 in2"),
        Variable(
            "k1", 4, "parameter", "tunable", start=1.0, description="gain of in1 (the Sum block's signs[0])"
        ),
        Variable(
            "k2", 5, "parameter", "tunable", start=1.0, description="gain of in2 (the Sum block's signs[1])"
        ),
    ]
    return FmuSpec(
        name="Sum2",
        fmi_version=fmi_version,
        kind="cs",
        description=(
            "out = k1 in1 + k2 in2: the FMU form of cosim's two-input Sum block, e.g. y = G[u] + d of eq. (1)"
        ),
        model_sources=("sum.c",),
        model_headers=(),
        variables=variables,
        structure=Structure(outputs=[(3, [1, 2])], initial_unknowns=[(3, [1, 2])]),
        stop_time=1.0,
        step_size=1e-4,
    )
