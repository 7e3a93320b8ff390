"""The run-time path's own expm and balancing equal scipy's (issue 22: no scipy.linalg in a run).

``controller.expm.expm`` (Padé 13, scaling and squaring) and ``controller.lti.balance_scaling``
(LAPACK gebal's scaling) replace ``scipy.linalg.expm`` / ``matrix_balance`` in the ZOH of the
Laguerre bank and of the cascade alpha(s) G0(s); each is checked here against scipy and against
an independent closed form.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from cosim.controller.basis import LaguerreBasis
from cosim.controller.expm import expm
from cosim.controller.lti import as_ss, balance_scaling, zoh
from cosim.controller.sections import cascade_abcd, freqresp
from cosim.fmus.plants import beam_sections, nominal_sections


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b, 1) / np.linalg.norm(b, 1))


def test_expm_equals_scipy_on_random_matrices_of_moderate_norm():
    rng = np.random.default_rng(7)
    for _ in range(300):
        n = int(rng.integers(1, 30))
        M = rng.standard_normal((n, n)) / np.sqrt(n) * 10.0 ** rng.uniform(-6, 0)
        assert _rel(expm(M), scipy.linalg.expm(M)) < 1e-14


def test_expm_of_a_symmetric_matrix_equals_its_eigen_decomposition():
    """Large norms (many squarings) against exp(S) = Q diag(exp(lambda)) Q^T, not against scipy."""
    rng = np.random.default_rng(8)
    for scale in (0.1, 3.0, 40.0, 300.0):
        X = rng.standard_normal((12, 12))
        S = (X + X.T) / 2 * scale / np.abs(np.linalg.eigvalsh((X + X.T) / 2)).max()
        S -= (scale + 1.0) * np.eye(12)  # Hurwitz, as a discretized plant: decaying entries
        w, Q = np.linalg.eigh(S)
        assert _rel(expm(S), (Q * np.exp(w)) @ Q.T) < 1e-12


def test_expm_gives_the_zoh_integral_of_an_invertible_system():
    """[[A h, b h], [0, 0]] -> Gamma = A^-1 (Phi - I) b, the closed form of int_0^h exp(A t) dt b."""
    rng = np.random.default_rng(9)
    A = rng.standard_normal((6, 6)) - 4.0 * np.eye(6)
    b = rng.standard_normal(6)
    Phi, Gam = zoh(A, b, 0.05)
    assert _rel(Phi, scipy.linalg.expm(A * 0.05)) < 1e-14
    assert np.allclose(Gam, np.linalg.solve(A, (Phi - np.eye(6)) @ b), rtol=1e-12, atol=0)


@pytest.mark.parametrize(("N", "lams", "hs"), [
    (0, (100.0, 600.0, 3000.0), (1e-5, 1e-4, 1e-3)),
    (10, (100.0, 600.0, 3000.0), (1e-5, 1e-4, 1e-3)),
    (50, (100.0, 600.0, 3000.0), (1e-5, 1e-4, 1e-3)),
    (200, (600.0,), (1e-4, 1e-3)),
])
def test_laguerre_bank_zoh_equals_scipy(N, lams, hs):
    for lam in lams:
        for h in hs:
            basis = LaguerreBasis(N, lam)
            n = basis.n
            aug = np.zeros((n + 1, n + 1))
            aug[:n, :n], aug[:n, n] = basis.A() * h, basis.b() * h
            E = scipy.linalg.expm(aug)
            c, gam = basis.zoh(h)
            # the two algorithms square differently: agreement to a few ulps of the largest entry
            assert np.abs(c - E[:n, 0]).max() <= 2e-13 * np.abs(E[:n, 0]).max()
            assert np.abs(gam - E[:n, n]).max() <= 2e-13 * np.abs(E[:n, n]).max()


def test_expm_refuses_nan_and_non_square():
    with pytest.raises(ValueError, match="NaN or inf"):
        expm(np.array([[np.nan]]))
    with pytest.raises(ValueError, match="square"):
        expm(np.zeros((2, 3)))
    assert expm(np.zeros((0, 0))).shape == (0, 0)
    assert expm(np.array([[2.0]]))[0, 0] == pytest.approx(np.exp(2.0), rel=1e-15)


def test_balance_scaling_is_lapack_gebal_scaling():
    """Bit-equal to scipy.linalg.matrix_balance's scale: the balanced realization is unchanged."""
    rng = np.random.default_rng(10)
    cases = [cascade_abcd(nominal_sections())[0], cascade_abcd(beam_sections())[0]]
    for _ in range(150):
        n = int(rng.integers(1, 20))
        A = rng.standard_normal((n, n)) * np.exp(rng.uniform(-8, 8, (n, n)))
        A[rng.random((n, n)) < 0.3] = 0.0
        cases.append(A)
    for A in cases:
        _, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
        assert np.array_equal(balance_scaling(A), scale)
    # and the realization as_ss builds from it has the sections' transfer function
    A, B, C, D = as_ss(nominal_sections())
    w = np.array([3.0, 40.0, 700.0])
    ours = np.array([C @ np.linalg.solve(1j * x * np.eye(len(A)) - A, B) + D for x in w])
    assert np.allclose(ours, freqresp(nominal_sections(), w), rtol=1e-10)
