"""The MIMO LTI generator and the tip/tilt plant BeamPlant2x2 (issue 17, item 1).

BeamPlant2x2 is checked against an independent reference: scipy's matrix
exponential of the augmented matrix of its 2 x 2 spec diag(G_x, G_y) M(c),
with M(c) = [[1, c], [c, 1]] folded into B and D (the FMU applies M in C).
"""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.linalg
from cosim.fmus.lti import MixingParameter, build_lti_fmu, state_space_mimo
from cosim.fmus.plants import G2x2, Section, coupling_matrix, freqresp2x2, nominal_sections
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from cosim import fmus

H = 1e-4
NAMES_U, NAMES_Y = ["u_x", "u_y"], ["y_x", "y_y"]


def zoh_reference(sys: control.StateSpace, u: np.ndarray, h: float) -> np.ndarray:
    """y_k (k, p) for held inputs u_k (k, m), exact ZOH by scipy's expm."""
    A, B, C, D = (np.asarray(x, float) for x in (sys.A, sys.B, sys.C, sys.D))
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A * h, B * h
    E = scipy.linalg.expm(M)
    Phi, Gam = E[:n, :n], E[:n, n:]
    x = np.zeros(n)
    y = np.empty((len(u), C.shape[0]))
    for k, uk in enumerate(u):
        y[k] = C @ x + D @ uk
        x = Phi @ x + Gam @ uk
    return y


def run_fmu(inst, u: np.ndarray, h: float, names_u=NAMES_U, names_y=NAMES_Y) -> np.ndarray:
    y = np.empty((len(u), len(names_y)))
    for k, uk in enumerate(u):
        inst.set(**dict(zip(names_u, uk, strict=True)))
        y[k] = inst.get(*names_y)
        inst.step(k * h, h)
    return y


def inputs(n: int) -> np.ndarray:
    t = np.arange(n) * H
    return np.column_stack([np.sin(2 * np.pi * 60.0 * t) + 0.3 * np.sin(1500.0 * t + 0.4),
                            np.sign(np.sin(2 * np.pi * 23.0 * t)) + 0.5 * np.sin(900.0 * t)])


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.mark.parametrize("fmi_version", [2, 3])
@pytest.mark.parametrize("c", [None, 0.15])
def test_beam2x2_matches_exact_zoh_of_its_spec(open_fmu, fmi_version, c):
    u = inputs(3000)
    params = {} if c is None else {"c": c}
    inst = open_fmu(fmus.fmu_path("BeamPlant2x2", fmi_version), parameters=params)
    y = run_fmu(inst, u, H)
    y_ref = zoh_reference(G2x2(0.04 if c is None else c), u, H)
    for i in range(2):   # per output, relative to that output's size
        err = rel(y[:, i], y_ref[:, i])
        assert err < 1e-9, f"FMI{fmi_version} c={c} output {NAMES_Y[i]}: relative error {err:.3g}"
    # the coupling really is in there: u_y moves y_x by c (G_x u_y)
    assert np.max(np.abs(y[:, 0] - zoh_reference(G2x2(0.0), u, H)[:, 0])) > 1e-3 * np.max(np.abs(y[:, 0]))


def test_fmi2_and_fmi3_are_bit_identical(open_fmu):
    u = inputs(1000)
    y2 = run_fmu(open_fmu(fmus.fmu_path("BeamPlant2x2", 2), parameters={"c": 0.1}), u, H)
    y3 = run_fmu(open_fmu(fmus.fmu_path("BeamPlant2x2", 3), parameters={"c": 0.1}), u, H)
    np.testing.assert_array_equal(y2, y3)


@pytest.mark.parametrize("kind", ["cs", "me"])
@pytest.mark.parametrize("fmi_version", [2, 3])
def test_beam2x2_validates_and_declares_its_interface(built_fmus, fmi_version, kind):
    path = built_fmus[("BeamPlant2x2", fmi_version, kind)]
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    v = {x.name: x for x in md.modelVariables}
    assert [n for n in v if v[n].causality == "input"] == NAMES_U
    assert [x.variable.name for x in md.outputs] == NAMES_Y
    assert v["c"].causality == "parameter" and v["c"].variability == "fixed" and float(v["c"].start) == 0.04
    # each axis is biproper (G0 has D = 0.0018) and c mixes the inputs: both outputs feed through both
    for out in md.outputs:
        assert [d.name for d in out.dependencies if d.causality == "input"] == NAMES_U


def test_fixed_coupling_cannot_change_during_the_run(open_fmu):
    inst = open_fmu(fmus.fmu_path("BeamPlant2x2", 2))
    with pytest.raises(Exception, match="(?i)error|fmi"):  # noqa: B017 (fmpy raises its own FMICallException)
        inst.set(c=0.2)
    assert any("fixed" in m for m in inst.errors())


@pytest.mark.process
def test_feedthrough_is_declared_per_output(tmp_path):
    """A 2 x 2 cascade matrix whose (0, 0) entry is biproper: only y_a depends on u_p directly."""
    lag = Section((0.0, 100.0), (1.0, 100.0), "lag")   # strictly proper
    model = [[nominal_sections(), None], [None, [lag]]]   # G0 is biproper (D != 0)
    path = build_lti_fmu(model, tmp_path / "M.fmu", name="M", inputs=["u_p", "u_q"], outputs=["y_a", "y_b"])
    md = read_model_description(str(path))
    deps = {o.variable.name: [d.name for d in o.dependencies] for o in md.outputs}
    assert deps == {"y_a": ["u_p"], "y_b": []}
    assert validate_fmu(str(path)) == []
    # with mixing, the feedthrough reaches the other input too
    mix = [MixingParameter("k", ((0.0, 1.0), (0.0, 0.0)), 0.5)]
    path = build_lti_fmu(model, tmp_path / "Mk.fmu", name="Mk", inputs=["u_p", "u_q"], outputs=["y_a", "y_b"],
                         mixing=mix, fmi_version=3)
    md = read_model_description(str(path))
    deps = {o.variable.name: sorted(d.name for d in o.dependencies) for o in md.outputs}
    assert deps == {"y_a": ["u_p", "u_q"], "y_b": []}
    assert validate_fmu(str(path)) == []


@pytest.mark.process
def test_general_mimo_state_space_with_feedthrough(open_fmu, tmp_path):
    """A 3-output, 2-input StateSpace with D != 0 through the generator, against scipy."""
    rng = np.random.default_rng(3)
    A = -np.diag([50.0, 120.0, 300.0, 800.0]) + 10 * rng.standard_normal((4, 4))
    sys = control.ss(A, rng.standard_normal((4, 2)), rng.standard_normal((3, 4)), rng.standard_normal((3, 2)))
    path = build_lti_fmu(sys, tmp_path / "S.fmu", name="S", inputs=["a", "b"], outputs=["p", "q", "r"],
                         fmi_version=3)
    u = inputs(500)
    y = run_fmu(open_fmu(path), u, H, ["a", "b"], ["p", "q", "r"])
    assert rel(y, zoh_reference(sys, u, H)) < 1e-12


@pytest.mark.process
def test_mimo_models_need_names():
    two = control.ss(-np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="needs names"):
        build_lti_fmu(two, inputs=["a", "b"])
    with pytest.raises(ValueError, match="3 output names given"):
        build_lti_fmu(two, inputs=["a", "b"], outputs=["a", "b", "c"])
    with pytest.raises(ValueError, match="distinct identifiers"):
        build_lti_fmu(two, inputs=["a", "a"], outputs=["p", "q"])
    with pytest.raises(ValueError, match="rows of equal"):
        state_space_mimo([[nominal_sections(), None], [None]])


@pytest.mark.slow
def test_model_exchange_matches_the_exact_cs_step():
    """The ME build integrated by fmpy's CVode tracks the exact ZOH response of the spec."""
    t = np.arange(0.0, 0.05 + H / 2, H)
    u = np.column_stack([np.sin(2 * np.pi * 60.0 * t), 0.5 * np.sin(2 * np.pi * 23.0 * t + 0.3)])
    sig = np.array(list(zip(t, u[:, 0], u[:, 1], strict=True)),
                   dtype=[("time", float), ("u_x", float), ("u_y", float)])
    res = simulate_fmu(str(fmus.fmu_path("BeamPlant2x2", 3, "me")), input=sig, stop_time=0.05,
                       output_interval=H, start_values={"c": 0.15}, output=NAMES_Y,
                       relative_tolerance=1e-6)
    ref = zoh_reference(G2x2(0.15), u, H)
    # the ME solver interpolates the input linearly; compare where the held input barely matters
    k = np.searchsorted(t, res["time"][-50:] - 1e-12)
    for i, name in enumerate(NAMES_Y):
        assert rel(res[name][-50:], ref[k, i]) < 1e-2   # measured 2e-3


def test_bode_matrix_measured_from_the_fmu_matches_the_spec():
    from cosim.fmus.bode import measure_frequency_response_matrix

    w = np.array([50.0, 300.0, 2000.0])
    h = 1e-4
    meas = measure_frequency_response_matrix(fmus.fmu_path("BeamPlant2x2"), w, NAMES_U, NAMES_Y, h=h,
                                             settle=0.3, ramp=0.2)
    # ZOH-equivalent response of the spec: G_d(e^{jwh}) from the exact discretization
    sys = G2x2()
    A, B, C, D = (np.asarray(x, float) for x in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    M = np.zeros((n + 2, n + 2))
    M[:n, :n], M[:n, n:] = A * h, B * h
    E = scipy.linalg.expm(M)
    Phi, Gam = E[:n, :n], E[:n, n:]
    ref = np.array([C @ np.linalg.solve(np.exp(1j * wi * h) * np.eye(n) - Phi, Gam) + D for wi in w])
    assert np.max(np.abs(meas - ref) / np.abs(ref)) < 1e-3
    # the measured coupling: |G_xy / G_xx| = c (same axis dynamics on the row)
    np.testing.assert_allclose(np.abs(meas[:, 0, 1] / meas[:, 0, 0]), 0.04, rtol=1e-3)
    # the sections' product is the spec's continuous response
    np.testing.assert_allclose(freqresp2x2(w[:1])[0], control.evalfr(G2x2(), 1j * w[0]), rtol=1e-9)
    assert np.allclose(coupling_matrix(0.15), [[1.0, 0.15], [0.15, 1.0]])
