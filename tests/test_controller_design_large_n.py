"""theta* of eq. (7) at large N: the null-space program solves where the equality-constrained one failed.

At N = 100 and 200 the optimum is J = 1 (the bound |G0 K(j w_i)| = 1) and the
equality-constrained SOCP made CLARABEL stop with a numerical error.  Every
figure here is re-computed from the plant sections (``fmus.plants.freqresp``),
not from ``controller.lti``, and the optimum is compared with an independent
equality-constrained cvxpy program where that one is well posed.
"""

import cvxpy as cp
import numpy as np
import pytest
from cosim.controller import design
from cosim.fmus import plants

#: tier: seconds of designs, long simulations or fits each (not in `make test-fast`)
pytestmark = pytest.mark.slow

W = np.array([37.3, 75.6, 111.9, 303.5])
DENSE = np.logspace(-2, 5, 60000)


def _L(d, w):
    """G0 K(j w) from the sections and the Laguerre functions."""
    return d.tau0 * plants.freqresp(plants.nominal_sections(), w) * (d.basis.freqresp(w) @ d.theta)


@pytest.fixture(scope="module")
def large():
    return {N: design.theta_star(plants.G0(), W, N=N, lam=300.0) for N in (50, 100, 200)}


@pytest.mark.parametrize("N", [100, 200])
def test_large_N_meets_the_constraints_and_the_bound(large, N):
    d = large[N]
    S = np.abs(1.0 - _L(d, W))
    J_dense = np.max(np.abs(_L(d, DENSE)))
    print(f"\nN={N}: J={d.J:.7f} (dense check {J_dense:.7f}), J_grid={d.J_grid:.7f}, "
          f"max|S(jw_i)|={S.max():.1e}, {d.info['grid_points']} grid points, {d.info['status']}")
    assert S.max() < 1e-8
    assert J_dense <= d.J * (1 + 1e-9)          # the reported J is the dense peak
    assert 1.0 - 1e-9 <= d.J < 1.001            # |G0 K(j w_i)| = 1 forces J >= 1; the optimum reaches it
    assert d.J_grid >= 1.0 - 1e-6


def test_J_does_not_grow_with_N(large):
    # the feasible sets are nested (N+1 Laguerre functions contain the first N), so J* decreases;
    # the dense J of a grid solution may exceed J_grid = 1 by O(1e-5)
    assert large[100].J <= large[50].J + 1e-4
    assert large[200].J <= large[100].J + 1e-4


@pytest.mark.parametrize("lam", [150.0, 600.0])
def test_N_100_other_lambdas(lam):
    d = design.theta_star(plants.G0(), W, N=100, lam=lam)
    assert np.max(np.abs(1.0 - _L(d, W))) < 1e-8
    assert np.max(np.abs(_L(d, DENSE))) <= d.J * (1 + 1e-9)
    assert d.J < 1.001


def test_robust_design_at_N_100():
    d = design.theta_star(plants.G0(), W, N=100, G=plants.beam_sections(), rho=0.8)
    L = _L(d, DENSE)
    peak = np.max(np.abs(L * plants.delta_m(DENSE)))
    print(f"\nrobust N=100: J={d.J:.6f}, ||G0 K Delta_m||_inf={peak:.4f} (rho 0.8)")
    assert np.max(np.abs(1.0 - _L(d, W))) < 1e-8
    assert peak <= 0.8 * (1 + 1e-6)
    assert d.robust_peak == pytest.approx(peak, rel=1e-3)


def test_null_space_optimum_equals_the_equality_constrained_one():
    # N = 25, lam = 600: J* = 4.18 > 1, a well-posed program; solved here with the
    # equality constraints kept, rows built from the sections
    N, lam = 25, 600.0
    d = design.theta_star(plants.G0(), W, N=N, lam=lam)
    wg = design.default_grid(W, N=N, lam=lam)
    g = d.tau0 * plants.freqresp(plants.nominal_sections(), wg)[:, None] * d.basis.freqresp(wg)
    e = d.tau0 * plants.freqresp(plants.nominal_sections(), W)[:, None] * d.basis.freqresp(W)
    th, t = cp.Variable(N + 1), cp.Variable()
    cone = cp.SOC(t * np.ones(wg.size), cp.vstack([g.real @ th, g.imag @ th]), axis=0)
    prob = cp.Problem(cp.Minimize(t), [e.real @ th == 1.0, e.imag @ th == 0.0, cone])
    prob.solve(solver=cp.CLARABEL)
    print(f"\nN=25 lam=600: null space {d.J_grid:.8f}, equality-constrained {prob.value:.8f}")
    assert d.J_grid == pytest.approx(prob.value, rel=1e-6)
    assert np.linalg.norm(d.theta - th.value) / np.linalg.norm(th.value) < 1e-3


def test_null_space_basis_is_orthonormal_and_spans_the_kernel():
    rng = np.random.default_rng(0)
    E = rng.standard_normal((8, 101))
    f = rng.standard_normal(8)
    theta_p, Z = design._null_space(E, f)
    assert Z.shape == (101, 93)
    assert np.allclose(Z.T @ Z, np.eye(93), atol=1e-12)
    assert np.max(np.abs(E @ Z)) < 1e-12
    assert np.allclose(E @ (theta_p + Z @ rng.standard_normal(93)), f, atol=1e-12)
    # theta_p is the minimum-norm solution
    assert np.allclose(theta_p, np.linalg.pinv(E) @ f, atol=1e-12)
