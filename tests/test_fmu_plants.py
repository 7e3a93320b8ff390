"""The plant FMUs step exactly for a zero-order-hold input (checked against scipy's expm)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from cosim.fmus.plants import PLANTS, cascade

from cosim import fmus

H = 1e-4


def zoh_reference(name, u, h):
    """y_k for the held inputs u_k, from scipy's matrix exponential of the augmented matrix."""
    sys = cascade(PLANTS[name]())
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = A * h, B[:, 0] * h
    E = scipy.linalg.expm(M)
    Phi, Gam = E[:n, :n], E[:n, n]
    x = np.zeros(n)
    y = np.empty(len(u))
    for k, uk in enumerate(u):
        y[k] = C[0] @ x + D[0, 0] * uk
        x = Phi @ x + Gam * uk
    return y


def run_fmu(inst, u, h):
    """y at each communication point t_k = k h, with u_k held over [t_k, t_k + h)."""
    y = np.empty(len(u))
    for k, uk in enumerate(u):
        inst.set(u=uk)
        y[k] = inst.get("y")[0]
        inst.step(k * h, h)
    return y


INPUTS = {
    "step": lambda k: np.ones(len(k)),
    "sine": lambda k: np.sin(2 * np.pi * 60.0 * k * H) + 0.3 * np.sin(1500.0 * k * H + 0.4),
}


@pytest.mark.parametrize("fmi_version", [2, 3])
@pytest.mark.parametrize("name", list(PLANTS))
@pytest.mark.parametrize("signal", list(INPUTS))
def test_plant_matches_exact_zoh(open_fmu, name, fmi_version, signal):
    u = INPUTS[signal](np.arange(3000))
    y_ref = zoh_reference(name, u, H)
    y = run_fmu(open_fmu(fmus.fmu_path(name, fmi_version)), u, H)
    err = np.max(np.abs(y - y_ref)) / np.max(np.abs(y_ref))
    assert err < 1e-9, f"{name} FMI{fmi_version} {signal}: relative error {err:.3g}"


@pytest.mark.parametrize("name", list(PLANTS))
def test_one_step_equals_two_half_steps(open_fmu, name):
    path = fmus.fmu_path(name, 2)
    a, b = open_fmu(path, name="a"), open_fmu(path, name="b")   # two instances at once
    rng = np.random.default_rng(1)
    ya, yb = [], []
    for k in range(400):
        uk = rng.standard_normal()
        a.set(u=uk)
        b.set(u=uk)
        a.step(k * H, H)
        b.step(k * H, H / 2)
        b.step(k * H + H / 2, H / 2)
        ya.append(a.get("y")[0])
        yb.append(b.get("y")[0])
    ya, yb = np.array(ya), np.array(yb)
    err = np.max(np.abs(ya - yb)) / np.max(np.abs(ya))
    assert err < 1e-12, f"{name}: one step of h vs two of h/2 differ by {err:.3g} (relative)"


@pytest.mark.slow
def test_variable_step_sizes_match_reference(open_fmu):
    """Steps of changing size (as at event times) still give the exact held-input response."""
    inst = open_fmu(fmus.fmu_path("BeamPlant19", 2))
    sys = cascade(PLANTS["BeamPlant19"]())
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    x, t = np.zeros(n), 0.0
    rng = np.random.default_rng(2)
    y, y_ref = [], []
    for _ in range(200):
        h = float(rng.choice([1e-4, 3e-5, 2.5e-4, 1e-5, 7e-4]))
        uk = rng.standard_normal()
        inst.set(u=uk)
        inst.step(t, h)
        t += h
        M = np.zeros((n + 1, n + 1))
        M[:n, :n], M[:n, n] = A * h, B[:, 0] * h
        E = scipy.linalg.expm(M)
        x = E[:n, :n] @ x + E[:n, n] * uk
        y.append(inst.get("y")[0])   # u is still held: y = C x + D u
        y_ref.append(C[0] @ x + D[0, 0] * uk)
    err = np.max(np.abs(np.subtract(y, y_ref))) / np.max(np.abs(y_ref))
    assert err < 1e-9, f"variable steps: relative error {err:.3g}"


@pytest.mark.parametrize("name", list(PLANTS))
def test_fmi2_and_fmi3_give_identical_outputs(open_fmu, name):
    u = INPUTS["sine"](np.arange(1000))
    y2 = run_fmu(open_fmu(fmus.fmu_path(name, 2)), u, H)
    y3 = run_fmu(open_fmu(fmus.fmu_path(name, 3)), u, H)
    np.testing.assert_array_equal(y2, y3)


@pytest.mark.process
def test_order_60_cascade_from_build_lti_fmu_is_exact(open_fmu, tmp_path):
    """The benchmarks' high-order plants: 60 states, also long steps (many squarings in expm)."""
    from cosim.fmus.lti import build_lti_fmu
    from cosim.fmus.plants import beam_sections, nominal_sections

    sections = beam_sections() + beam_sections(0.9) + beam_sections(1.1) + nominal_sections()
    sys = cascade(sections)
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    assert n == 60
    inst = open_fmu(build_lti_fmu(sections, tmp_path / "P60.fmu", name="P60", fmi_version=3))
    rng = np.random.default_rng(7)
    x, t, y, y_ref = np.zeros(n), 0.0, [], []
    for h in [1e-4] * 50 + [5e-2, 1e-3, 2e-4] * 5:
        uk = rng.standard_normal()
        inst.set(u=uk)
        inst.step(t, h)
        t += h
        M = np.zeros((n + 1, n + 1))
        M[:n, :n], M[:n, n] = A * h, B[:, 0] * h
        E = scipy.linalg.expm(M)
        x = E[:n, :n] @ x + E[:n, n] * uk
        y.append(inst.get("y")[0])
        y_ref.append(C[0] @ x + D[0, 0] * uk)
    err = np.max(np.abs(np.subtract(y, y_ref))) / np.max(np.abs(y_ref))
    assert err < 1e-9, f"order 60: relative error {err:.3g}"
