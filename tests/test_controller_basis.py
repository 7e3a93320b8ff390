"""Laguerre basis of eq. (5): the same filters as the paper's literal basis, exact map, exact ZOH."""

import numpy as np
import pytest
import scipy.linalg
from cosim.controller.basis import LaguerreBasis, krawtchouk


def _literal(theta_paper: np.ndarray, lam: float, w: np.ndarray) -> np.ndarray:
    """K(jw) = Theta(jw) / (jw + lam)^(N+1), the paper's literal basis (small N only)."""
    s = 1j * w
    N = theta_paper.size - 1
    return np.polyval(theta_paper[::-1], s) / (s + lam) ** (N + 1)


@pytest.mark.parametrize("N", [0, 1, 3, 5, 8])
@pytest.mark.parametrize("lam", [1.0, 100.0, 300.0])
def test_map_round_trip_and_same_filter(N, lam):
    b = LaguerreBasis(N, lam)
    rng = np.random.default_rng(N)
    theta = rng.standard_normal(N + 1)
    tp = b.to_paper(theta)
    assert np.allclose(b.from_paper(tp), theta, rtol=0, atol=1e-8 * np.abs(theta).max())
    # independent: inverse by numerical solve of the literal matrix
    M = b.paper_matrix()
    assert np.allclose(np.linalg.solve(M, tp), theta, atol=1e-8)
    tp2 = rng.standard_normal(N + 1) * lam ** (N - np.arange(N + 1))
    assert np.allclose(b.to_paper(b.from_paper(tp2)), tp2, rtol=1e-8, atol=0)
    w = np.logspace(-1, 4, 50)
    lag = b.freqresp(w) @ theta
    lit = _literal(tp, lam, w)
    assert np.max(np.abs(lag - lit)) <= 1e-9 * np.max(np.abs(lit))


def test_krawtchouk_squares_to_scaled_identity():
    for N in range(0, 12):
        K = krawtchouk(N)
        assert np.array_equal(K @ K, 2.0**N * np.eye(N + 1))


def test_state_space_matches_freqresp_and_zoh_is_exact():
    b = LaguerreBasis(6, 300.0)
    A, bb = b.A(), b.b()
    w = np.array([10.0, 300.0, 2000.0])
    ss = np.array([np.linalg.solve(1j * wi * np.eye(b.n) - A, bb) for wi in w])
    assert np.allclose(ss, b.freqresp(w), atol=1e-14)
    h = 1e-3
    c, gam = b.zoh(h)
    Phi = scipy.linalg.expm(A * h)
    assert np.allclose(np.tril(scipy.linalg.toeplitz(c)), Phi, atol=1e-14)
    Gam = np.linalg.solve(A, (Phi - np.eye(b.n)) @ bb)
    assert np.allclose(gam, Gam, atol=1e-14)


def test_paper_P0_is_the_transformed_covariance():
    b = LaguerreBasis(4, 50.0)
    Minv = np.linalg.inv(b.paper_matrix())
    assert np.allclose(b.paper_P0(100.0), 100.0 * Minv @ Minv.T, rtol=1e-8)


def test_G0_accepted_as_tf_ss_or_sections_with_the_same_response():
    import control
    from cosim.controller.lti import as_ss, freqresp
    from cosim.fmus import plants

    w = np.logspace(-1, 5, 300)
    ref = plants.freqresp(plants.nominal_sections(), w)
    z, p = np.array(plants.G0_ZEROS), np.roots([1.0, *plants.G0_QUADRATIC])
    tf = control.zpk(z, [plants.G0_REAL_POLE, *p], plants.G0_GAIN)
    for sys in (plants.G0(), tf, plants.nominal_sections(), control.tf(tf)):
        A, B, C, D = as_ss(sys)
        assert np.max(np.abs(freqresp((A, B, C, D), w) / ref - 1)) < 1e-9
        # balanced: no entry of A dwarfs the others by more than the pole spread
        assert np.abs(A).max() / np.abs(A[A != 0]).min() < 1e7


def test_freqresp_matches_a_dense_solve_per_frequency_and_the_sections():
    """The vectorized Hessenberg elimination against two independent computations: LAPACK's dense
    solve at each frequency, and the product of the 19th-order plant's second-order sections."""
    from cosim.controller.lti import as_ss, freqresp
    from cosim.fmus import plants

    def dense(ss, w):
        A, B, C, D = ss
        return np.array([C @ np.linalg.solve(1j * wi * np.eye(len(A)) - A, B) + D for wi in w])

    rng = np.random.default_rng(7)
    w = np.linspace(0.0, 20.0, 97)
    for n in (1, 2, 5, 13):   # random A: row swaps in the elimination on many frequencies
        ss = (rng.normal(size=(n, n)), rng.normal(size=n), rng.normal(size=n), 0.3)
        ref = dense(ss, w)
        assert np.max(np.abs(freqresp(ss, w) - ref) / np.abs(ref)) < 1e-10
    beam = as_ss(plants.cascade(plants.PLANTS["BeamPlant19"]()))
    wl = np.logspace(-2, 5, 3000)
    sections = plants.freqresp(plants.beam_sections(), wl)
    assert np.max(np.abs(freqresp(beam, wl) / sections - 1)) < 1e-9
    assert freqresp(beam, 3.0).shape == (1,) and freqresp(beam, wl.reshape(3, -1)).shape == (3, 1000)
