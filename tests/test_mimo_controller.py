"""The coupled adaptive law (controller.mimo) against independent computations (issue 17, item 3)."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.linalg
from cosim.controller import mimo_kernel as K
from cosim.controller.mimo import CommonFactor, CoupledAdaptiveController, g0_entries
from cosim.controller.mimo_kernel import S_EPS, S_THX, S_YH
from cosim.fmus.plants import G0, G0_2x2

H = 1e-4


def exact_zoh(sys: control.StateSpace, h: float):
    """Phi, Gamma, C, D of the exact ZOH of a MIMO StateSpace (scipy expm)."""
    A, B, C, D = (np.asarray(x, float) for x in (sys.A, sys.B, sys.C, sys.D))
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A * h, B * h
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n:], C, D


def disturbance(t: float) -> np.ndarray:
    return np.array([np.sin(37.3 * t) + 0.8 * np.sin(75.6 * t + 0.5) + 0.4 * np.sin(303.5 * t + 2.0),
                     0.7 * np.sin(53.0 * t + 0.3) + 0.5 * np.sin(203.0 * t + 1.2) + 0.6 * np.sin(111.9 * t)])


def test_entries_of_a_sliced_block_diagonal_model_are_minimal():
    e = g0_entries(G0_2x2(0.15))
    w = np.array([10.0, 300.0, 3000.0])
    g0 = G0()
    for k in range(2):
        for i in range(2):
            assert e[k][i][0].shape == (3, 3)   # the other axis's 3 states are gone
            ref = (1.0 if k == i else 0.15) * np.array([complex(control.evalfr(g0, 1j * wi)) for wi in w])
            A, B, C, D = e[k][i]
            got = np.array([C @ np.linalg.solve(1j * wi * np.eye(3) - A, B) + D for wi in w])
            np.testing.assert_allclose(got, ref, rtol=1e-10)
    d = g0_entries(G0_2x2(0.0))
    assert d[0][1] is None and d[1][0] is None


@pytest.mark.slow
def test_regressor_makes_the_sampled_output_affine_in_theta():
    """For constant Theta, G0[u] at the samples (scipy's exact ZOH of the full 2 x 2 G0, a
    different realization) equals -Theta^T phi_k, and the controller's own G0[u] agrees."""
    G = G0_2x2(0.15)
    ctrl = CoupledAdaptiveController(G, H, N=8, lam=300.0, t_on=0.0, t_freeze=0.0,
                                     theta0=np.random.default_rng(4).standard_normal(36))
    Phi, Gam, C, D = exact_zoh(G, H)
    x = np.zeros(Phi.shape[0])
    rng = np.random.default_rng(5)
    err_pred, err_yh, scale = 0.0, 0.0, 0.0
    for k in range(3000):
        u = ctrl.output(k * H)
        y = rng.standard_normal(2)
        g0u = C @ x + D @ u                     # G0[u] at t_k, independent of the controller
        ctrl.update(k * H, y)
        pred = ctrl.regressors() @ ctrl.theta   # Theta^T phi_k
        err_pred = max(err_pred, np.max(np.abs(pred + g0u)))
        err_yh = max(err_yh, np.max(np.abs(ctrl.signal_values[S_YH:S_YH + 2] - g0u)))
        scale = max(scale, np.max(np.abs(g0u)))
        x = Phi @ x + Gam @ u
    assert ctrl.frozen and scale > 1e-2
    assert err_pred < 1e-10 * scale and err_yh < 1e-10 * scale


#: P0 = 1e3 I: the common-factor form (two covariance blocks); an anisotropic P0: the general form
FORMS = {"common": (1e3, K.MODE_COMMON),
         "general": (np.diag(1e3 * (1.0 + 0.01 * np.arange(24))), K.MODE_GENERAL)}


@pytest.mark.parametrize("form", FORMS)
def test_one_step_equals_the_batch_least_squares_update(form):
    """The two sequential rank-one updates equal P+^-1 = P^-1 + w Phi Phi^T, Theta+ = Theta + w P+ Phi e,
    in both storage forms of the covariance."""
    P0, mode = FORMS[form]
    ctrl = CoupledAdaptiveController(G0_2x2(0.1), H, N=5, P0=P0, p_min=0.0, t_on=0.0)
    assert ctrl.mode == mode
    rng = np.random.default_rng(1)
    for k in range(50):             # excite the filters so that phi is rich
        ctrl.output(k * H)
        ctrl.update(k * H, rng.standard_normal(2))
    th, P = ctrl.theta, ctrl.P
    m2_before = 1.0 + ctrl._ws[0]
    ctrl.output(50 * H)
    y = rng.standard_normal(2)
    ctrl.update(50 * H, y)
    Phi = ctrl.regressors().T                           # (4 n, 2)
    z = ctrl.signal_values[[2, 3]]
    e = z - Phi.T @ th
    w = H / m2_before
    P_new = np.linalg.inv(np.linalg.inv(P) + w * Phi @ Phi.T)
    th_new = th + w * P_new @ Phi @ e
    np.testing.assert_allclose(ctrl.P, P_new, rtol=1e-7, atol=1e-9 * np.abs(P).max())
    np.testing.assert_allclose(ctrl.theta, th_new, rtol=1e-7, atol=1e-9 * np.abs(th_new).max())
    np.testing.assert_allclose(ctrl.P, ctrl.P.T, rtol=0, atol=0)


def run_loop(ctrl: CoupledAdaptiveController, G: control.StateSpace, T: float, noise: float = 0.0,
             seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    Phi, Gam, C, D = exact_zoh(G, H)
    x = np.zeros(Phi.shape[0])
    rng = np.random.default_rng(seed)
    K = int(round(T / H))
    ys, us, eps = np.zeros((K, 2)), np.zeros((K, 2)), np.zeros((K, 2))
    for k in range(K):
        t = k * H
        u = ctrl.output(t)
        y = C @ x + D @ u + disturbance(t) + noise * rng.uniform(-1, 1, 2)
        ctrl.update(t, y)
        ys[k], us[k], eps[k] = y, u, ctrl.signal_values[S_EPS:S_EPS + 2]
        x = Phi @ x + Gam @ u
    return ys, us, eps


def rms(a: np.ndarray, t0: float, t1: float) -> np.ndarray:
    return np.sqrt(np.mean(a[int(t0 / H):int(t1 / H)] ** 2, axis=0))


@pytest.mark.slow
def test_with_G_equal_G0_and_no_noise_the_error_goes_to_zero():
    G = G0_2x2(0.15)
    ctrl = CoupledAdaptiveController(G, H, N=50)
    ys, _, eps = run_loop(ctrl, G, 3.0)
    d = rms(np.array([disturbance(k * H) for k in range(int(1.0 / H))]), 0.0, 1.0)
    late, mid = rms(ys, 2.5, 3.0), rms(ys, 1.5, 2.0)
    assert np.all(late < 1e-2 * d), (late, d)            # measured: about 4e-3 of the disturbance
    assert np.all(late < 0.75 * mid)                      # and still falling
    assert np.all(np.abs(eps[-2000:]).max(axis=0) < 2e-2 * np.abs(eps[:2000]).max(axis=0))


@pytest.mark.parametrize("covariance", ["auto", "full"])
def test_projection_and_saturation_hold_per_axis(covariance):
    G = G0_2x2(0.15)
    ctrl = CoupledAdaptiveController(G, H, N=20, theta_max=0.5, u_max=(200.0, 50.0), covariance=covariance)
    assert ctrl.mode == (K.MODE_COMMON if covariance == "auto" else K.MODE_GENERAL)
    ys, us, _ = run_loop(ctrl, G, 0.5)
    th = ctrl.theta_blocks()
    assert np.linalg.norm(th[0]) <= 0.5 * (1 + 1e-12) and np.linalg.norm(th[1]) <= 0.5 * (1 + 1e-12)
    assert np.linalg.norm(th[0]) > 0.49 and ctrl.signal_values[S_THX] > 0.49   # the ball is reached
    assert np.all(np.abs(us[:, 0]) <= 200.0) and np.all(np.abs(us[:, 1]) <= 50.0)
    assert np.abs(us[:, 1]).max() == 50.0 and np.abs(us[:, 0]).max() < 200.0   # only y saturates
    assert np.all(np.linalg.eigvalsh(ctrl.P) > 0)


def test_bad_arguments_are_clear_errors():
    with pytest.raises(ValueError, match="2 x 2"):
        CoupledAdaptiveController(control.ss(-np.eye(3), np.ones((3, 3)), np.eye(3), np.zeros((3, 3))), H)
    unstable = [[control.tf([1.0], [1.0, -1.0]), None], [None, G0()]]
    with pytest.raises(ValueError, match=r"G0\[0, 0\] has a pole"):
        CoupledAdaptiveController(unstable, H)
    with pytest.raises(ValueError, match="diagonal"):
        CoupledAdaptiveController([[None, G0()], [G0(), G0()]], H)
    with pytest.raises(ValueError, match="p_min"):
        CoupledAdaptiveController(G0_2x2(), H, N=3, P0=1e-8)


def test_common_factor_is_found_only_where_it_is_exact():
    assert CoupledAdaptiveController(G0_2x2(0.15), H, N=3).mode == K.MODE_COMMON
    assert CoupledAdaptiveController(G0_2x2(0.0), H, N=3).mode == K.MODE_COMMON      # M = I
    other = control.tf([1.0], [1.0, 50.0])
    mixed = [[G0(), 0.15 * other], [0.15 * G0(), G0()]]                        # one entry another shape
    assert CoupledAdaptiveController(mixed, H, N=3).mode == K.MODE_GENERAL
    explicit = CoupledAdaptiveController(CommonFactor(G0(), [[1.0, 0.2], [0.2, 1.0]]), H, N=3)
    assert explicit.mode == K.MODE_COMMON and explicit.common[1][0, 1] == 0.2


def test_common_and_general_forms_agree():
    """Same law, two storages of Q (two blocks in (V (x) I) coordinates, or the full triangle): u,
    Theta and P agree to rounding, P stays symmetric positive definite.  (Not through the projection
    ball: its on/off decision makes that loop so sensitive that a 1e-10 change of P0 moves u by O(1)
    within 0.25 s, in the numba law of before as in this one; see the per-axis invariants below.)"""
    G = G0_2x2(0.15)
    common = CoupledAdaptiveController(G, H, N=20)
    general = CoupledAdaptiveController(G, H, N=20, covariance="full")
    assert (common.mode, general.mode) == (K.MODE_COMMON, K.MODE_GENERAL)
    _, uc, _ = run_loop(common, G, 0.5)
    _, ug, _ = run_loop(general, G, 0.5)
    assert np.abs(uc - ug).max() <= 1e-9 * np.abs(uc).max()
    np.testing.assert_allclose(common.theta, general.theta, rtol=0, atol=1e-9 * np.abs(common.theta).max())
    Pc, Pg = common.P, general.P
    np.testing.assert_allclose(Pc, Pg, rtol=0, atol=1e-9 * np.abs(Pg).max())
    for P in (Pc, Pg):
        np.testing.assert_array_equal(P, P.T)
        assert np.linalg.eigvalsh(P).min() > 0
    assert common.lambda_min_P() == pytest.approx(np.linalg.eigvalsh(Pc).min(), rel=1e-9)
    assert general.lambda_min_P() == pytest.approx(np.linalg.eigvalsh(Pg).min(), rel=1e-9)


def test_native_block_entry_points_are_output_and_update_bit_for_bit():
    """ctrl2_block_out / ctrl2_block_upd called through their addresses (as the native loop calls
    them) on one controller, output / update on its twin: the same u and signals, bit for bit."""
    import ctypes

    G = G0_2x2(0.15)
    a, b = (CoupledAdaptiveController(G, H, N=8, t_on=0.001) for _ in range(2))
    out_addr, upd_addr, handle, n_in, n_out = a.native_block()
    assert (n_in, n_out) == (2, 2) and handle == a.native_handle()
    out = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_double, ctypes.POINTER(ctypes.c_double))(out_addr)
    upd = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.POINTER(ctypes.c_double))(upd_addr)
    yv, uv = (ctypes.c_double * 2)(), (ctypes.c_double * 2)()
    rng = np.random.default_rng(2)
    for k in range(300):
        t = k * H
        out(handle, t, yv)
        ub = b.output(t)
        assert list(yv) == list(ub)
        y = rng.standard_normal(2)
        uv[0], uv[1] = y
        upd(handle, uv)
        b.update(t, y)
        assert np.array_equal(a.signal_values, b.signal_values)
    assert np.abs(ub).max() > 0 and np.array_equal(a.theta, b.theta)


def test_two_runs_are_bit_identical():
    G = G0_2x2(0.15)
    runs = [run_loop(CoupledAdaptiveController(G, H, N=20), G, 0.3, noise=0.05) for _ in range(2)]
    for x, y in zip(runs[0], runs[1], strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.slow
@pytest.mark.parametrize("covariance", ["auto", "full"])
def test_baseline_build_rounds_like_the_dispatched_one(covariance, tmp_path):
    """The AVX2 clone of ctrl2_update (chosen at load time here) and a baseline-only build give
    identical bits: no FMA, no re-association (unlike the numba kernel's fastmath before)."""
    import ctypes
    import subprocess

    from cosim import _cbuild

    so = tmp_path / "mimo_baseline.so"
    subprocess.run([_cbuild.compiler(), *_cbuild.CFLAGS, "-DADAPTIVE_LAW_NO_CLONES", f"-I{K.C_DIR}",
                    "-shared", str(K.SOURCE), "-o", str(so), "-lm"], check=True)
    base = ctypes.CDLL(str(so))
    G = G0_2x2(0.15)
    a, b = (CoupledAdaptiveController(G, H, N=50, covariance=covariance) for _ in range(2))
    b._c_output, b._c_update = base.ctrl2_output_p, base.ctrl2_update_p
    ra, rb = run_loop(a, G, 0.3, noise=0.05), run_loop(b, G, 0.3, noise=0.05)
    for x, y in zip(ra, rb, strict=True):
        np.testing.assert_array_equal(x, y)
    assert np.abs(ra[1]).max() > 0
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(a.P, b.P)
