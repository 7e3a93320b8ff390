"""Test FMUs made by the project itself (issue 12): one per master feature, built with fmus.package.

Each spec uses the project's FMI wrappers and common core (fmus/c/) with a test model file
``fmus/c/test_*.c``; archives go to ``fmus/_build/test/fmi<v>_<kind>/<name>.fmu`` and are rebuilt
only when their content hash changes.
"""

from __future__ import annotations

from pathlib import Path

from cosim.fmus import package
from cosim.fmus.modeldesc import Dimension, Structure, Variable

BUILD = Path(package.__file__).resolve().parent / "_build" / "test"

MODE_ITEMS = (("low", 1), ("mid", 2), ("high", 3))
#: FMI 3 integer widths of the types FMU: (type, input vr, output vr)
WIDTHS = tuple((t, 30 + j, 40 + j) for j, t in enumerate(("Int8", "UInt8", "Int16", "UInt16", "UInt32",
                                                           "Int64", "UInt64")))


def types_spec(fmi_version: int) -> package.FmuSpec:
    """TypedPorts (fmus/c/test_types.c): inputs and outputs of every FMI type of the version."""
    fmi3 = fmi_version == 3
    enum = {"declared_type": "Mode", "items": MODE_ITEMS}
    v = [
        Variable("time", 0, "independent", "continuous", description="simulation time", unit="s"),
        Variable("u", 1, "input", "continuous", "Float64", "real input", start=0.0),
        Variable("k_in", 2, "input", "discrete", "Int32", "integer input", start=0),
        Variable("b_in", 3, "input", "discrete", "Boolean", "boolean input", start=False),
        Variable("s_in", 4, "input", "discrete", "String", "string input", start="a"),
        Variable("e_in", 5, "input", "discrete", "Enumeration", "enumeration input", start=1, **enum),
        Variable("count", 10, "output", "discrete", "Int32", "k0 + steps taken while enabled"),
        Variable("k_out", 11, "output", "discrete", "Int32", "2 k_in + count"),
        Variable("b_out", 12, "output", "discrete", "Boolean", "not b_in"),
        Variable("flag", 13, "output", "discrete", "Boolean", "count is odd"),
        Variable("label", 14, "output", "discrete", "String", "tag + s_in + ':' + count"),
        Variable("mode", 15, "output", "discrete", "Enumeration", "1 + count mod 3", **enum),
        Variable("e_out", 16, "output", "discrete", "Enumeration", "e_in", **enum),
        Variable("y", 17, "output", "continuous", "Float64", "u + k_in + b_in + e_in + gain count",
                 unit="rad"),
        Variable("k0", 50, "parameter", "fixed", "Int32", "first count", start=0),
        Variable("tag", 51, "parameter", "fixed", "String", "label prefix", start="T"),
        Variable("enabled", 52, "parameter", "tunable", "Boolean", "count steps", start=True),
        Variable("gain", 53, "parameter", "tunable", "Float64", "gain of count in y", start=0.0),
    ]
    outs = [(10, []), (11, [2]), (12, [3]), (13, []), (14, [4]), (15, []), (16, [5]), (17, [1, 2, 3, 5])]
    if fmi3:
        v += [Variable("f32_in", 20, "input", "continuous", "Float32", "float32 input", start=0.0),
              Variable("f32_out", 21, "output", "continuous", "Float32", "0.5 f32_in + count", unit="rad")]
        outs.append((21, [20]))
        for t, vin, vout in WIDTHS:
            w = t.lower()
            v += [Variable(f"{w}_in", vin, "input", "discrete", t, f"{t} input", start=0),
                  Variable(f"{w}_out", vout, "output", "discrete", t, f"{w}_in + count (wrapping)")]
            outs.append((vout, [vin]))
        v += [Variable("bin_in", 60, "input", "discrete", "Binary", "binary input", start="cafe"),
              Variable("bin_out", 61, "output", "discrete", "Binary", "bin_in + one byte count mod 256")]
        outs.append((61, [60]))
    return package.FmuSpec(
        name="TypedPorts", fmi_version=fmi_version, kind="cs",
        description="Test FMU: a port of every FMI variable type (fmus/c/test_types.c)",
        model_sources=("test_types.c",), model_headers=(), variables=v,
        structure=Structure(outputs=outs), stop_time=1.0, step_size=0.1)


def build(spec: package.FmuSpec) -> Path:
    """The archive of ``spec`` (built unless current)."""
    out = BUILD / f"fmi{spec.fmi_version}_{spec.kind}" / f"{spec.name}.fmu"
    package.build(spec, out)
    return out


def types_fmu(fmi_version: int) -> Path:
    return build(types_spec(fmi_version))


def steps_spec(fmi_version: int, fixed_internal_step: float | None = None) -> package.FmuSpec:
    """StepSizes (fmus/c/test_steps.c): y = integral of u by Euler in internal steps; step limits."""
    v = [
        Variable("time", 0, "independent", "continuous", description="simulation time", unit="s"),
        Variable("u", 1, "input", "continuous", "Float64", "rate", start=0.0),
        Variable("y", 2, "output", "continuous", "Float64", "integral of u (Euler)"),
        Variable("steps", 3, "output", "discrete", "Int32", "internal steps taken"),
        Variable("internal_step", 4, "parameter", "fixed", "Float64", "fixed internal step (0: doStep's)",
                 start=fixed_internal_step or 0.0, unit="s"),
        Variable("max_step", 5, "parameter", "fixed", "Float64", "largest doStep accepted (0: any)",
                 start=0.0, unit="s"),
        Variable("stop_at", 6, "parameter", "fixed", "Float64", "terminateSimulation at this time (0: never)",
                 start=0.0, unit="s"),
    ]
    name = "FixedStep" if fixed_internal_step else "StepSizes"
    return package.FmuSpec(
        name=name, fmi_version=fmi_version, kind="cs",
        description="Test FMU: internal step and step limits (fmus/c/test_steps.c)",
        model_sources=("test_steps.c",), model_headers=(), variables=v,
        structure=Structure(outputs=[(2, []), (3, [])]), stop_time=1.0, step_size=0.1,
        generated={"test_steps_config.h": f"#define INTERNAL_STEP_START {fixed_internal_step or 0.0!r}\n"},
        fixed_internal_step=fixed_internal_step if fmi_version == 3 else None)


def steps_fmu(fmi_version: int, fixed_internal_step: float | None = None) -> Path:
    return build(steps_spec(fmi_version, fixed_internal_step))


#: ArraySS start values (the numbers of fmus/c/test_array_ss.c): n = 3 states, m = 2 inputs, r = 2 outputs
ARRAY_SS_START = {
    "n": 3, "m": 2, "r": 2,
    "A": ((-1.0, 2.0, 0.0), (-2.0, -1.0, 0.5), (0.0, 0.0, -3.0)),
    "B": ((1.0, 0.0), (0.0, 1.0), (0.5, -0.5)),
    "C": ((1.0, 0.0, 1.0), (0.0, 1.0, -1.0)),
    "D": ((0.0, 0.0), (0.1, 0.0)),
    "x0": (1.0, -0.5, 0.25),
}
#: ArraySS's bounds (fmus/c/test_array_ss.c): n <= 64, m, r <= 16
ARRAY_SS_NMAX, ARRAY_SS_IOMAX = 64, 16


def array_ss_spec() -> package.FmuSpec:
    """ArraySS (fmus/c/test_array_ss.c): FMI 3 array state space, structural n, m, r, exact ZOH steps."""
    st = ARRAY_SS_START
    n, m, r = Dimension(vr=10), Dimension(vr=11), Dimension(vr=12)

    def flat(a):
        return tuple(x for row in a for x in row) if isinstance(a[0], tuple) else tuple(a)

    def struct(name, vr, what):
        return Variable(name, vr, "structuralParameter", "fixed", "UInt64", what, start=st[name], min=1)

    def matrix(name, vr, dims, what):
        return Variable(name, vr, "parameter", "fixed", "Float64", what, start=flat(st[name]),
                        dimensions=dims)

    v = [
        Variable("time", 0, "independent", "continuous", description="simulation time", unit="s"),
        Variable("u", 1, "input", "continuous", "Float64", "inputs", start=(0.0,) * st["m"], dimensions=(m,),
                 unit="rad"),
        Variable("y", 2, "output", "continuous", "Float64", "outputs C x + D u", dimensions=(r,), unit="rad"),
        struct("n", 10, "number of states"),
        struct("m", 11, "number of inputs"),
        struct("r", 12, "number of outputs"),
        matrix("A", 20, (n, n), "state matrix"),
        matrix("B", 21, (n, m), "input matrix"),
        matrix("C", 22, (r, n), "output matrix"),
        matrix("D", 23, (r, m), "feedthrough matrix"),
        matrix("x0", 24, (n,), "initial state"),
    ]
    return package.FmuSpec(
        name="ArraySS", fmi_version=3, kind="cs",
        description="Test FMU: array state space with structural parameters (fmus/c/test_array_ss.c)",
        model_sources=("test_array_ss.c", "expm.c"), model_headers=("expm.h",), variables=v,
        structure=Structure(outputs=[(2, [1])]), stop_time=1.0, step_size=0.01)


def array_ss_fmu() -> Path:
    return build(array_ss_spec())


# --- Model Exchange with events (fmus/c/test_bounce.c, test_staircase.c, test_quantizer.c) ---------


def _me_spec(name: str, fmi_version: int, source: str, description: str, variables: list[Variable],
             structure: Structure, stop_time: float, step_size: float, step_events: bool = False
             ) -> package.FmuSpec:
    return package.FmuSpec(
        name=name, fmi_version=fmi_version, kind="me", description=description,
        model_sources=(source,), model_headers=(), variables=variables, structure=structure,
        stop_time=stop_time, step_size=step_size, step_events=step_events)


def bounce_spec(fmi_version: int) -> package.FmuSpec:
    """BouncingMass (fmus/c/test_bounce.c): a state event from the indicator z = h; terminateSimulation
    at the ``max_bounces``-th bounce (0: never)."""
    v = [
        Variable("time", 0, "independent", "continuous", description="simulation time", unit="s"),
        Variable("h", 1, "output", "continuous", "Float64", "height above the floor"),
        Variable("v", 2, "output", "continuous", "Float64", "velocity (up)", derivative=1),
        Variable("der(v)", 3, "local", "continuous", "Float64", "acceleration", derivative=2),
        Variable("z", 4, "local", "continuous", "Float64", "event indicator: h (1 at rest)"),
        Variable("bounces", 5, "output", "discrete", "Int32", "impacts so far"),
        Variable("h0", 10, "parameter", "fixed", "Float64", "initial height", start=1.0),
        Variable("v0", 11, "parameter", "fixed", "Float64", "initial velocity", start=0.0),
        Variable("g", 12, "parameter", "fixed", "Float64", "gravity", start=9.81),
        Variable("e", 13, "parameter", "fixed", "Float64", "coefficient of restitution", start=0.7,
                 min=0.0, max=1.0),
        Variable("v_min", 14, "parameter", "fixed", "Float64", "slowest rebound (else at rest)",
                 start=0.1),
        Variable("max_bounces", 15, "parameter", "fixed", "Int32",
                 "terminateSimulation at this bounce (0: never)", start=0),
    ]
    structure = Structure(outputs=[(1, []), (2, []), (5, [])], derivatives=[(2, None), (3, None)],
                          initial_unknowns=[(1, None), (2, None), (3, None), (5, None)],
                          event_indicators=[(4, None)])
    return _me_spec("BouncingMass", fmi_version, "test_bounce.c",
                    "Test FMU: a bouncing mass, state event z = h (fmus/c/test_bounce.c)", v, structure,
                    3.0, 0.01)


def staircase_spec(fmi_version: int) -> package.FmuSpec:
    """Staircase (fmus/c/test_staircase.c): y steps by 1 every T s (time events), area' = y + u."""
    v = [
        Variable("time", 0, "independent", "continuous", description="simulation time", unit="s"),
        Variable("u", 1, "input", "continuous", "Float64", "added to the area's rate", start=0.0),
        Variable("y", 2, "output", "discrete", "Float64", "y0 + steps taken"),
        Variable("area", 3, "output", "continuous", "Float64", "integral of y + u"),
        Variable("der(area)", 4, "local", "continuous", "Float64", "y + u", derivative=3),
        Variable("k", 5, "output", "discrete", "Int32", "steps taken"),
        Variable("T", 10, "parameter", "fixed", "Float64", "period of the steps", start=0.25, unit="s"),
        Variable("y0", 11, "parameter", "fixed", "Float64", "first level", start=0.0),
    ]
    structure = Structure(outputs=[(2, []), (3, []), (5, [])], derivatives=[(4, None)],
                          initial_unknowns=[(2, None), (3, None), (4, None), (5, None)])
    return _me_spec("Staircase", fmi_version, "test_staircase.c",
                    "Test FMU: a staircase, time events every T (fmus/c/test_staircase.c)", v, structure,
                    2.0, 0.01)


def quantizer_spec(fmi_version: int) -> package.FmuSpec:
    """Quantizer (fmus/c/test_quantizer.c): x' = a cos(omega t) + u; q = quantized x, updated in
    step events (completedIntegratorStep asks for event mode once |x - q| >= quantum)."""
    v = [
        Variable("time", 0, "independent", "continuous", description="simulation time", unit="s"),
        Variable("u", 1, "input", "continuous", "Float64", "added to x's rate", start=0.0),
        Variable("x", 2, "output", "continuous", "Float64", "the continuous state"),
        Variable("der(x)", 3, "local", "continuous", "Float64", "a cos(omega t) + u", derivative=2),
        Variable("q", 4, "output", "discrete", "Float64", "x quantized at the integrator's steps"),
        Variable("updates", 5, "output", "discrete", "Int32", "step events that changed q"),
        Variable("a", 10, "parameter", "fixed", "Float64", "amplitude of x's rate", start=1.0),
        Variable("omega", 11, "parameter", "fixed", "Float64", "angular frequency", start=3.141592653589793,
                 unit="rad/s"),
        Variable("quantum", 12, "parameter", "fixed", "Float64", "quantization step", start=0.1),
    ]
    structure = Structure(outputs=[(2, []), (4, []), (5, [])], derivatives=[(3, None)],
                          initial_unknowns=[(2, None), (3, None), (4, None), (5, None)])
    return _me_spec("Quantizer", fmi_version, "test_quantizer.c",
                    "Test FMU: a quantizer, step events (fmus/c/test_quantizer.c)", v, structure, 2.0, 0.01,
                    step_events=True)


def bounce_fmu(fmi_version: int) -> Path:
    return build(bounce_spec(fmi_version))


def staircase_fmu(fmi_version: int) -> Path:
    return build(staircase_spec(fmi_version))


def quantizer_fmu(fmi_version: int) -> Path:
    return build(quantizer_spec(fmi_version))


def saturation_spec(fmi_version: int) -> package.FmuSpec:
    """Saturation (fmus/c/test_saturation.c): y = u limited to [u_min, u_max], its mode a discrete
    state changed in events only; the event indicators u - u_max, u - u_min depend on the input."""
    v = [
        Variable("time", 0, "independent", "continuous", description="simulation time", unit="s"),
        Variable("u", 1, "input", "continuous", "Float64", "input", start=0.0),
        Variable("y", 2, "output", "continuous", "Float64", "u limited by the mode"),
        Variable("x", 3, "output", "continuous", "Float64", "integral of y"),
        Variable("der(x)", 4, "local", "continuous", "Float64", "y", derivative=3),
        Variable("mode", 5, "output", "discrete", "Int32", "+1 above u_max, -1 below u_min, else 0"),
        Variable("z1", 6, "local", "continuous", "Float64", "event indicator u - u_max"),
        Variable("z2", 7, "local", "continuous", "Float64", "event indicator u - u_min"),
        Variable("u_max", 10, "parameter", "fixed", "Float64", "upper limit", start=1.0),
        Variable("u_min", 11, "parameter", "fixed", "Float64", "lower limit", start=-1.0),
    ]
    structure = Structure(outputs=[(2, [1]), (3, []), (5, [])], derivatives=[(4, None)],
                          initial_unknowns=[(2, None), (3, None), (4, None), (5, None)],
                          event_indicators=[(6, None), (7, None)])
    return _me_spec("Saturation", fmi_version, "test_saturation.c",
                    "Test FMU: a saturation with input-dependent event indicators (fmus/c/test_saturation.c)",
                    v, structure, 2.0, 0.01)


def saturation_fmu(fmi_version: int) -> Path:
    return build(saturation_spec(fmi_version))


# --- FMUs as other tools write them (issue 23) ----------------------------------------------------

#: the DefaultExperiment tolerance of Stiff (fmus/c/test_stiff.c)
STIFF_TOLERANCE = 1e-4


def stiff_spec(fmi_version: int, kind: str) -> package.FmuSpec:
    """Stiff (fmus/c/test_stiff.c): x' = -lambda (x - cos t) + u; its result depends on the tolerance the
    master gives (CS: backward Euler in ceil(h / sqrt(tol)) internal steps; ME: the master's solver)."""
    v = [
        Variable("time", 0, "independent", "continuous", description="simulation time", unit="s"),
        Variable("u", 1, "input", "continuous", "Float64", "added to x's rate", start=0.0),
        Variable("y", 2, "output", "continuous", "Float64", "the state x"),
        Variable("tol", 3, "output", "continuous", "Float64", "the relative tolerance given (0: none)"),
        Variable("lambda", 10, "parameter", "fixed", "Float64", "stiffness", start=1000.0, unit="1/s"),
        Variable("discard_at", 11, "parameter", "fixed", "Float64", "Discard every step ending after this "
                 "(0: never)", start=0.0, unit="s"),
    ]
    if kind == "me":
        v.insert(4, Variable("der(y)", 4, "local", "continuous", "Float64", "x'", derivative=2))
        structure = Structure(outputs=[(2, []), (3, [])], derivatives=[(4, None)],
                              initial_unknowns=[(2, None), (3, None), (4, None)])
    else:
        structure = Structure(outputs=[(2, []), (3, [])])
    return package.FmuSpec(
        name="Stiff", fmi_version=fmi_version, kind=kind,
        description="Test FMU: stiff, its result depends on the tolerance (fmus/c/test_stiff.c)",
        model_sources=("test_stiff.c",), model_headers=(), variables=v, structure=structure,
        stop_time=0.05, step_size=0.01, tolerance=STIFF_TOLERANCE)


def stiff_fmu(fmi_version: int, kind: str = "cs") -> Path:
    return build(stiff_spec(fmi_version, kind))
