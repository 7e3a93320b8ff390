"""theta* of Lemma 2 / eq. (7), Lemma 1, the robust design, and the robustness table."""

import control
import numpy as np
import pytest
from cosim.controller import design
from cosim.controller.lti import impulse_l1
from cosim.controller.robustness import laguerre_l1, robustness_table
from cosim.fmus import plants

#: tier: seconds of designs, long simulations or fits each (not in `make test-fast`)
pytestmark = pytest.mark.slow

W = [37.3, 75.6, 111.9, 303.5]


def _S_at(d, w):
    """|1 - G0 K(j w)| evaluated independently from the sections (not controller.lti)."""
    g0 = plants.freqresp(plants.nominal_sections(), np.asarray(w))
    return np.abs(1 - d.tau0 * g0 * (d.basis.freqresp(w) @ d.theta))


@pytest.fixture(scope="module")
def designs():
    return {
        "lemma1": design.lemma1(plants.G0(), W),
        7: design.theta_star(plants.G0(), W, N=7),
        50: design.theta_star(plants.G0(), W, N=50),
        "robust": design.theta_star(plants.G0(), W, N=50, G=plants.beam_sections(), rho=0.8),
        "bound": design.theta_star(plants.G0(), W, N=50, rho=0.3,
                                   delta_m=lambda w: np.abs(plants.delta_m(w))),
    }


def test_interpolation_constraints_hold(designs):
    for key, d in designs.items():
        assert np.max(_S_at(d, np.array(W))) < 1e-8, key


def test_J_decreases_with_N_and_matches_lemma1(designs):
    J7, J50 = designs[7].J, designs[50].J
    print(f"\nJ(theta*): Lemma 1 {designs['lemma1'].J:.4f}, N=7 {J7:.4f}, N=50 {J50:.6f}, "
          f"robust(rho=0.8) {designs['robust'].J:.6f}")
    assert J50 <= J7
    assert J50 >= 1.0 - 1e-9  # |G0 K(j w_i)| = 1 forces J >= 1
    assert designs[7].J == pytest.approx(designs["lemma1"].J, rel=1e-9)  # N + 1 = n_d: unique
    # independent dense check of the reported J
    w = np.logspace(-2, 5, 50000)
    g0 = plants.freqresp(plants.nominal_sections(), w)
    d = designs[50]
    assert np.max(np.abs(d.tau0 * g0 * (d.basis.freqresp(w) @ d.theta))) <= d.J * (1 + 1e-9)


def test_robust_design_satisfies_condition_8(designs):
    d = designs["robust"]
    w = np.logspace(-2, 5, 50000)
    g0 = plants.freqresp(plants.nominal_sections(), w)
    L = d.tau0 * g0 * (d.basis.freqresp(w) @ d.theta)
    peak = np.max(np.abs(L * plants.delta_m(w)))
    print(f"\nrobust: ||G0 K Dm||_inf = {peak:.4f} (rho 0.8), J = {d.J:.6f}")
    assert peak <= 0.8 * (1 + 1e-6)


def test_robust_design_from_a_magnitude_bound(designs):
    d = designs["bound"]
    w = np.logspace(-2, 5, 50000)
    L = d.tau0 * plants.freqresp(plants.nominal_sections(), w) * (d.basis.freqresp(w) @ d.theta)
    assert np.max(np.abs(L * plants.delta_m(w))) <= 0.3 * (1 + 1e-6)
    assert np.max(_S_at(d, np.array(W))) < 1e-8
    print(f"\nrobust from |Delta_m| bound, rho=0.3: J = {d.J:.6f}")


@pytest.fixture(scope="module")
def tables(designs):
    return {key: robustness_table(plants.G0(), plants.G(), designs[key], omegas=W, v0=0.05)
            for key in (50, "robust")}


def test_both_designs_side_by_side(designs, tables):
    for key, t in tables.items():
        print(f"\n{key}: J = {designs[key].J:.6f}\n" + t.to_string())
        assert bool(t.loc[t.equation == "(3)/(8)", "holds"].iloc[0])


def test_robustness_table_rows(designs, tables):
    t = tables["robust"]
    assert list(t.columns) == ["equation", "quantity", "value", "threshold", "holds"]
    eqs = set(t.equation)
    assert {"(1)", "(3)/(8)", "(4)", "(9)", "(19)", "LTI loop"} <= eqs
    assert bool(t.loc[t.equation == "(3)/(8)", "holds"].iloc[0])
    assert bool(t.loc[t.equation == "LTI loop", "holds"].iloc[0])
    # the same figures from a frequency-response callable (no L1 rows then)
    def g_callable(w):
        return plants.freqresp(plants.beam_sections(), w)

    t2 = robustness_table(plants.G0(), g_callable, designs["robust"], omegas=W)
    a = t.set_index("quantity")["value"]
    b = t2.set_index("quantity")["value"]
    assert b["||G0 K Delta_m||_inf"] == pytest.approx(a["||G0 K Delta_m||_inf"], rel=1e-9)
    assert np.isnan(b["||S||_1 v0 (bound on limsup |y|)"])


def test_l1_norms_against_closed_forms():
    a = 7.0
    assert impulse_l1(control.ss(control.tf([1.0], [1.0, a]))) == pytest.approx(1 / a, rel=2e-4)
    # (s - a)/(s + a) = 1 - 2a/(s + a): L1 = 1 + 2
    assert impulse_l1(control.ss(control.tf([1.0, -a], [1.0, a]))) == pytest.approx(3.0, rel=2e-4)
    # lightly damped oscillator vs a brute-force sum of its sampled impulse response
    wn, z = 300.0, 0.05
    sys = control.ss(control.tf([wn**2], [1.0, 2 * z * wn, wn**2]))
    t = np.arange(0, 2.0, 1e-6)
    wd = wn * np.sqrt(1 - z**2)
    hres = wn**2 / wd * np.exp(-z * wn * t) * np.sin(wd * t)
    assert impulse_l1(sys) == pytest.approx(np.abs(hres).sum() * 1e-6, rel=1e-3)
    from cosim.controller.basis import LaguerreBasis
    assert laguerre_l1(LaguerreBasis(3, 300.0))[0] == pytest.approx(np.sqrt(2 / 300.0), rel=1e-4)


def test_a_nominal_design_solved_again_is_the_same_design_not_a_shared_object():
    """theta_star keeps the nominal designs of the process by their inputs: a second call gives a copy,
    bit for bit the program solved afresh (controller.design._theta_star), which a caller may change."""
    from dataclasses import fields

    ss, tau0 = design._nominal(plants.G0(), None)
    w = np.array(W)
    fresh = design._theta_star(ss, tau0, w, 12, 300.0, None, None, None, None)
    first, again = design.theta_star(plants.G0(), W, N=12), design.theta_star(plants.G0(), W, N=12)
    for d in (first, again):
        for f in fields(d):
            a, b = getattr(d, f.name), getattr(fresh, f.name)
            if isinstance(a, np.ndarray):
                assert a.tobytes() == b.tobytes(), f.name
            elif f.name == "basis":
                assert (a.N, a.lam) == (b.N, b.lam)
            else:
                assert a == b or (a != a and b != b), f.name  # NaN where NaN
    first.theta[:] = 0.0
    assert design.theta_star(plants.G0(), W, N=12).theta.tobytes() == fresh.theta.tobytes()
    other = design.theta_star(plants.G0(), W, N=12, lam=150.0)  # other inputs: another program
    assert other.lam == 150.0 and other.theta.tobytes() != fresh.theta.tobytes()
