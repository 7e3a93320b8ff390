"""The Disturbance FMU's interface: d(t) = ds(t) + v(t) of eq. (2).

The C model is ``c/disturbance.c``; this module declares its variables
(value references, units, ranges, descriptions) for the modelDescription.xml.
Value references: outputs d=1, ds=2, v=3; v0=4, noise_period=5, seed=6;
slot i (1..16), parameter p (a, omega, phi, t_on, t_off, drift = 0..5): 100 + 10 i + p.
"""

from __future__ import annotations

from .modeldesc import Structure, Variable
from .package import FmuSpec

NSLOT = 16
NOISE_PERIOD_MIN = 1e-9   # s; must match disturbance.c
# noise sample k = floor(t / noise_period + NOISE_TICK_GUARD); must match disturbance.c
NOISE_TICK_GUARD = 1e-6
SLOT_PARAMETERS = ("a", "omega", "phi", "t_on", "t_off", "drift")


def slot_vr(i: int, parameter: str) -> int:
    """Value reference of ``<parameter>_<i>`` (i = 1..16)."""
    return 100 + 10 * i + SLOT_PARAMETERS.index(parameter)


def variables() -> list[Variable]:
    v = [
        Variable("time", 0, "independent", "continuous", description="simulation time", unit="s"),
        Variable("d", 1, "output", "continuous", unit="1",
                 description="output disturbance d = ds + v, eq. (2)"),
        Variable("ds", 2, "output", "continuous", unit="1",
                 description="sum over active slots of a_i sin(phi_i + omega_i t + drift_i t^2/2)"),
        Variable("v", 3, "output", "continuous", unit="1",
                 description="bounded noise v0 (2 U(seed, k) - 1), held over noise_period, |v| <= v0"),
        Variable("v0", 4, "parameter", "tunable", unit="1", start=0.0, min=0.0,
                 description="noise bound: |v(t)| <= v0"),
        Variable("noise_period", 5, "parameter", "tunable", unit="s", start=1e-4, min=NOISE_PERIOD_MIN,
                 description="sample period of the held noise; sample k = floor(t/noise_period + 1e-6)"),
        Variable("seed", 6, "parameter", "tunable", type="Int32", start=0,
                 description="noise seed: same seed, same noise, whatever the communication step"),
    ]
    for i in range(1, NSLOT + 1):
        v += [
            Variable(f"a_{i}", slot_vr(i, "a"), "parameter", "tunable", unit="1", start=0.0,
                     description=f"amplitude of sinusoid {i}"),
            Variable(f"omega_{i}", slot_vr(i, "omega"), "parameter", "tunable", unit="rad/s", start=0.0,
                     min=0.0, description=f"frequency of sinusoid {i} at t = 0"),
            Variable(f"phi_{i}", slot_vr(i, "phi"), "parameter", "tunable", unit="rad", start=0.0,
                     description=f"phase of sinusoid {i} at t = 0"),
            Variable(f"t_on_{i}", slot_vr(i, "t_on"), "parameter", "tunable", unit="s", start=0.0,
                     description=f"sinusoid {i} is on for t_on_{i} <= t < t_off_{i}"),
            Variable(f"t_off_{i}", slot_vr(i, "t_off"), "parameter", "tunable", unit="s", start=1e30,
                     description=f"sinusoid {i} switches off at t_off_{i}"),
            Variable(f"drift_{i}", slot_vr(i, "drift"), "parameter", "tunable", unit="rad/s2", start=0.0,
                     description=f"frequency drift of sinusoid {i}: frequency omega_{i} + drift_{i} t"),
        ]
    return v


def disturbance_spec(fmi_version: int = 2) -> FmuSpec:
    """The :class:`~fmus.package.FmuSpec` of the Disturbance FMU (Co-Simulation)."""
    outs = [1, 2, 3]
    return FmuSpec(
        name="Disturbance", fmi_version=fmi_version, kind="cs",
        description=("Output disturbance d = ds + v of eq. (2): 16 switchable sinusoids with linear "
                     "frequency drift plus bounded, seeded, step-size independent noise"),
        model_sources=("disturbance.c",), model_headers=(),
        variables=variables(),
        structure=Structure(outputs=[(o, []) for o in outs], initial_unknowns=[(o, []) for o in outs]),
        stop_time=1.0, step_size=1e-4)
