"""Closed-loop proofs of Sec. III-IV in a plain Python loop (no FMU).

The plants G (19th order) and G0 are simulated exactly by zero-order hold
(scipy expm), stepped by numpy; the disturbance is the paper's.
Convention per step t_k: u_k = ctrl.output(t_k); y_k = C x_k + D u_k + d_k;
ctrl.update(t_k, y_k); x_{k+1} = Ad x_k + Bd u_k.
"""

import numpy as np
import pytest
import scipy.linalg
from cosim.controller import design
from cosim.controller.adaptive import AdaptiveController
from cosim.controller.design import FixedController
from cosim.controller.robustness import robustness_table
from cosim.fmus import plants

#: tier: seconds of designs, long simulations or fits each (not in `make test-fast`)
pytestmark = pytest.mark.slow

H = 1e-4
W1, A1 = np.array([37.3, 75.6, 111.9, 303.5]), np.array([1.0, 0.8, 0.6, 0.4])
P1 = np.array([0.0, 0.5, 1.0, 2.0])
W2, A2, P2 = np.array([53.0, 203.0, 507.0]), np.array([0.7, 0.5, 0.3]), np.array([0.3, 1.2, 2.2])


def disturbance(t, noise=True, change=20.0, seed=1):
    ds = (A1[:, None] * np.sin(W1[:, None] * t + P1[:, None])).sum(0)
    if change is not None:
        ds += np.where(t >= change, (A2[:, None] * np.sin(W2[:, None] * t + P2[:, None])).sum(0), 0.0)
    v = np.random.default_rng(seed).uniform(-0.05, 0.05, t.size) if noise else np.zeros(t.size)
    return ds, v


class ZOHPlant:
    """Exact ZOH of an LTI plant (python-control StateSpace), stepped by numpy."""

    def __init__(self, sys, h):
        A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
        n = A.shape[0]
        E = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, n + 1))]]) * h)
        self.Ad, self.Bd = E[:n, :n].copy(), E[:n, n].copy()
        self.C, self.D = C.reshape(n).copy(), float(D.reshape(-1)[0])
        self.x = np.zeros(n)


def run(ctrl, plant_sys, T, h=H, noise=True, change=20.0, record=(), check_P_every=None, events=()):
    p = ZOHPlant(plant_sys, h)
    n = int(round(T / h))
    t = np.arange(n) * h
    ds, v = disturbance(t, noise, change)
    d = ds + v
    y = np.empty(n)
    idx = [ctrl.signal_names.index(k) for k in record]
    rec = np.empty((len(idx), n))
    sv = ctrl.signal_values
    Ps = []
    at = {int(round(te / h)): name for te, name in events}
    for k in range(n):
        if k in at:
            getattr(ctrl, at[k])()
        u = ctrl.output(t[k])
        yk = float(p.C @ p.x + p.D * u) + d[k]
        ctrl.update(t[k], yk)
        y[k] = yk
        for r, i in enumerate(idx):
            rec[r, k] = sv[i]
        p.x = p.Ad @ p.x + p.Bd * u
        if check_P_every and (k + 1) % check_P_every == 0:
            Ps.append(ctrl.P)
    return dict(t=t, y=y, v=v, ds=ds, Ps=Ps, **{name: rec[r] for r, name in enumerate(record)})


def rms(r, key, a, b):
    m = (r["t"] >= a) & (r["t"] < b)
    return float(np.sqrt(np.mean(r[key][m] ** 2)))


@pytest.fixture(scope="module")
def adaptive_run():
    ctrl = AdaptiveController(plants.G0(), H, N=50, delta0=0.01, t_on=5.0)
    r = run(ctrl, plants.G(), 40.0, record=("theta_norm", "lambda_min_P", "u"), check_P_every=50000)
    r["ctrl"] = ctrl
    return r


@pytest.fixture(scope="module")
def frozen_run():
    ctrl = AdaptiveController(plants.G0(), H, N=50, delta0=0.01, t_on=5.0, t_freeze=15.0)
    return run(ctrl, plants.G(), 40.0)


def test_adaptive_rejects_the_paper_disturbance(adaptive_run):
    r = adaptive_run
    noise = rms(r, "v", 0.0, 40.0)
    before = rms(r, "y", 0.0, 5.0)
    steady = rms(r, "y", 6.5, 15.0)
    after = rms(r, "y", 22.0, 40.0)
    print(f"\nRMS(y)/RMS(v): before {before / noise:.3f}, [6.5,15] {steady / noise:.4f}, "
          f"[22,40] {after / noise:.4f}")
    assert before > 20 * noise  # the disturbance is really there
    assert steady <= 1.15 * noise
    assert after <= 1.2 * noise


def test_frozen_controller_fails_on_new_frequencies(adaptive_run, frozen_run):
    ratio = rms(frozen_run, "y", 22.0, 40.0) / rms(adaptive_run, "y", 22.0, 40.0)
    print(f"\nfrozen/adaptive RMS over [22,40]: {ratio:.2f}")
    # identical up to the freeze
    m = adaptive_run["t"] < 15.0
    assert np.array_equal(frozen_run["y"][m], adaptive_run["y"][m])
    assert ratio >= 10.0


def test_covariance_floor_projection_and_P_spd(adaptive_run):
    r = adaptive_run
    ctrl = r["ctrl"]
    assert np.all(r["theta_norm"] <= ctrl.theta_max * (1 + 1e-12))
    lmin = r["lambda_min_P"]
    assert np.all(lmin >= ctrl.p_min)
    assert len(r["Ps"]) == 8
    for P in r["Ps"]:
        assert np.array_equal(P, P.T)
        assert np.linalg.eigvalsh(P)[0] >= ctrl.p_min * (1 - 1e-9)
        np.linalg.cholesky(P)
    print(f"\nlambda_min(P) at 40 s: {lmin[-1]:.4g} (floor {ctrl.p_min:g}); "
          f"|theta| = {r['theta_norm'][-1]:.3f}")


def test_projection_keeps_theta_in_the_ball():
    ctrl = AdaptiveController(plants.G0(), H, N=20, t_on=0.5, theta_max=3.0)
    r = run(ctrl, plants.G0(), 3.0, change=None, record=("theta_norm",))
    assert r["theta_norm"].max() <= 3.0 * (1 + 1e-12)
    assert r["theta_norm"].max() >= 3.0 * (1 - 1e-6)  # it really is active


def test_theorem2_output_to_zero_without_noise_or_modelling_error():
    ctrl = AdaptiveController(plants.G0(), H, N=50, t_on=1.0)
    r = run(ctrl, plants.G0(), 16.0, noise=False, change=None)
    env = [np.abs(r["y"][(r["t"] >= a) & (r["t"] < a + 1.0)]).max() for a in range(2, 16)]
    print("\nenvelope max|y| per second from t=2:", " ".join(f"{e:.1e}" for e in env))
    # decaying: each 3-second envelope below the previous one, and far below the disturbance
    blocks = [max(env[i:i + 3]) for i in range(0, 12, 3)]
    assert all(b2 < b1 for b1, b2 in zip(blocks, blocks[1:], strict=False))
    assert env[-1] < 0.3 * env[0]
    assert env[-1] < 1e-3 * np.abs(r["y"][r["t"] < 1.0]).max()


def test_stable_at_h_1e_3():
    ctrl = AdaptiveController(plants.G0(), 1e-3, N=50, t_on=1.0)
    r = run(ctrl, plants.G(), 20.0, h=1e-3, change=None)
    noise = rms(r, "v", 0.0, 20.0)
    assert np.all(np.isfinite(r["y"]))
    assert rms(r, "y", 10.0, 20.0) < 2.0 * noise


@pytest.fixture(scope="module")
def theta_star_50():
    """theta* of eq. (7) for the four frequencies of Sec. IV, N = 50 (a convex program: designed once)."""
    return design.theta_star(plants.G0(), W1, N=50)


@pytest.fixture(scope="module")
def fixed_continuous():
    """FixedController designing theta* itself, not moved onto the sampled constraints (never stepped
    here: each test that runs it resets it first)."""
    return FixedController(plants.G0(), H, omegas=W1, N=50, sampled=False)


def test_fixed_theta_star_settles_within_bound_9(theta_star_50, fixed_continuous):
    W = W1
    d = theta_star_50
    table = robustness_table(plants.G0(), plants.G(), d, omegas=W, v0=0.05)
    bound = float(table.loc[table.equation == "(9)", "value"].iloc[0])
    assert bool(table.loc[table.equation == "(3)/(8)", "holds"].iloc[0])
    ctrl = FixedController.from_design(d, plants.G0(), H, t_on=0.0)
    assert ctrl.signal_names == AdaptiveController.signal_names
    assert np.array_equal(fixed_continuous.theta, d.theta)
    r = run(ctrl, plants.G(), 8.0, change=None)
    tail = np.abs(r["y"][r["t"] >= 6.0]).max()
    print(f"\nfixed theta*: max|y| over [6,8] = {tail:.4f}, bound (9) = {bound:.4f}, "
          f"RMS/noise = {rms(r, 'y', 6.0, 8.0) / rms(r, 'v', 6.0, 8.0):.4f}")
    assert tail <= bound


def test_kernel_matches_a_plain_numpy_reference():
    """The C step against a slow, independent numpy transcription of the same
    discrete-time law (P explicit, P^-1 inverted each step, filters by expm)."""
    N, h, lam, tau0 = 6, 1e-4, 300.0, None
    ctrl = AdaptiveController(plants.G0(), h, N=N, lam=lam, P0=1e3, p_min=0.0, t_on=0.0, theta_max=np.inf)
    G0 = plants.G0()
    A0, B0, C0, D0 = (np.asarray(m, float) for m in (G0.A, G0.B, G0.C, G0.D))
    B0, C0, D0 = B0[:, 0], C0[0], float(D0[0, 0])
    tau0 = 1.0 / D0
    n0, n = A0.shape[0], N + 1
    AL = -lam * np.eye(n) - 2 * lam * np.tril(np.ones((n, n)), -1)
    bL = np.full(n, np.sqrt(2 * lam))

    def zoh(A, B):
        m = A.shape[0]
        E = scipy.linalg.expm(np.block([[A, B[:, None]], [np.zeros((1, m + 1))]]) * h)
        return E[:m, :m], E[:m, m]

    P0d, G0d = zoh(A0, B0)
    PLd, GLd = zoh(AL, bL)
    xi0, x, xi, chi = np.zeros(n0), np.zeros(n), np.zeros(n0), np.zeros(n)
    theta, P, nd = np.zeros(n), 1e3 * np.eye(n), 0.0
    rng = np.random.default_rng(3)
    ys = np.sin(300 * np.arange(400) * h) + 0.1 * rng.standard_normal(400)
    for k in range(400):
        u = ctrl.output(k * h)
        u_ref = -tau0 * theta @ x
        assert u == pytest.approx(u_ref, rel=1e-9, abs=1e-12)
        ctrl.update(k * h, ys[k])
        z = ys[k] - (C0 @ xi0 + D0 * u_ref)
        phi = tau0 * chi
        m2 = 1 + nd
        P = np.linalg.inv(np.linalg.inv(P) + h / m2 * np.outer(phi, phi))
        theta = theta + h / m2 * P @ phi * (z - theta @ phi)
        q = C0 @ xi + D0 * z  # G0_zoh[z], then alpha_zoh on its held samples
        xi0 = P0d @ xi0 + G0d * u_ref
        x = PLd @ x + GLd * z
        chi = PLd @ chi + GLd * q
        xi = P0d @ xi + G0d * z
        nd = np.exp(-0.01 * h) * nd + (1 - np.exp(-0.01 * h)) / 0.01 * z * z
    assert np.allclose(ctrl.theta, theta, rtol=1e-6, atol=1e-9 * np.abs(theta).max())
    assert np.allclose(ctrl.P, P, rtol=1e-6, atol=1e-9 * np.abs(P).max())


def test_events_freeze_unfreeze_disable():
    ctrl = AdaptiveController(plants.G0(), H, N=20, t_on=0.5)
    r = run(ctrl, plants.G0(), 4.0, change=None, record=("theta_norm", "u", "adapting"),
            events=[(1.5, "freeze"), (2.5, "unfreeze"), (3.5, "disable")])
    t, th = r["t"], r["theta_norm"]
    assert np.all(r["u"][t < 0.5] == 0.0) and np.all(th[t < 0.5] == 0.0)
    frozen = (t >= 1.5) & (t < 2.5)
    assert np.all(th[frozen] == th[frozen][0]) and np.all(r["adapting"][frozen] == 0.0)
    assert np.ptp(th[(t >= 2.5) & (t < 3.5)]) > 0.0
    assert np.all(r["u"][t >= 3.5] == 0.0)



def test_event_flags_shared_by_both_controllers():
    """enable/disable/freeze/unfreeze/t_on/t_freeze/reset drive one flag: adapting = active and not frozen."""
    def steps(ctrl, t0, n):
        out = []
        for k in range(n):
            t = t0 + k * H
            ctrl.output(t)
            ctrl.update(t, np.sin(300.0 * t) + np.sin(40.0 * t))
            out.append((ctrl.signals()["adapting"], ctrl.theta.copy()))
        return out

    ctrl = AdaptiveController(plants.G0(), H, N=5, t_on=0.01, t_freeze=0.03)
    assert steps(ctrl, 0.0, 50)[-1][0] == 0.0 and not ctrl.active       # before t_on
    assert steps(ctrl, 0.01, 50)[-1][0] == 1.0 and ctrl.active          # t_on reached
    ctrl.unfreeze()                                                      # cancels the pending t_freeze
    run_ = steps(ctrl, 0.02, 200)
    assert not ctrl.frozen and run_[-1][0] == 1.0
    ctrl.freeze()
    run_ = steps(ctrl, 0.04, 20)
    assert ctrl.frozen and all(a == 0.0 for a, _ in run_) and np.array_equal(run_[0][1], run_[-1][1])
    ctrl.unfreeze()
    ctrl.disable()
    assert steps(ctrl, 0.05, 5)[-1][0] == 0.0 and ctrl.output(0.06) == 0.0
    ctrl.enable()
    assert steps(ctrl, 0.06, 5)[-1][0] == 1.0
    ctrl.reset()
    assert not ctrl.active and not ctrl.frozen and steps(ctrl, 0.0, 5)[-1][0] == 0.0

    fixed = FixedController(plants.G0(), H, theta=np.ones(6), N=5, t_on=0.01)
    fixed.freeze()
    run_ = steps(fixed, 0.0, 200)
    assert fixed.active and not fixed.frozen and all(a == 0.0 for a, _ in run_)
    assert np.array_equal(run_[-1][1], np.ones(6))
    fixed.disable()
    assert fixed.output(0.03) == 0.0

def test_saturation_after_K():
    ctrl = AdaptiveController(plants.G0(), H, N=20, t_on=0.2, u_max=50.0)
    r = run(ctrl, plants.G(), 2.0, change=None, record=("u", "saturated"))
    assert np.abs(r["u"]).max() <= 50.0
    assert r["saturated"].sum() > 0
    assert np.all(np.abs(r["u"][r["saturated"] == 1.0]) == 50.0)


def test_sigma_modification_leaks_theta():
    runs = {}
    for sigma in (0.0, 50.0):
        ctrl = AdaptiveController(plants.G0(), H, N=20, t_on=0.2, P0=100.0, sigma=sigma)
        runs[sigma] = run(ctrl, plants.G0(), 2.0, change=None, record=("theta_norm",))["theta_norm"][-1]
    assert 0.0 < runs[50.0] < runs[0.0]


def test_covariance_resetting():
    ctrl = AdaptiveController(plants.G0(), H, N=20, t_on=0.1, P0=1e6, reset_below=5e5, monitor_every=500)
    r = run(ctrl, plants.G0(), 2.0, change=None, record=("lambda_min_P",))
    assert ctrl.resets >= 1
    assert np.all(r["lambda_min_P"] >= ctrl.p_min)


@pytest.mark.parametrize(("regressor", "lo", "hi"), [("loop", 0.0, 1.05), ("cascade", 1.08, np.inf)])
def test_regressor_consistent_with_the_sampled_loop(regressor, lo, hi):
    """phi from the ZOH of the continuous cascade G0 alpha (regressor="cascade") misses the hold
    of u between alpha and G0: the notches land off the sampled loop's disturbance modes."""
    ctrl = AdaptiveController(plants.G0(), H, N=50, t_on=1.0, regressor=regressor)
    r = run(ctrl, plants.G0(), 6.0, change=None)
    ratio = rms(r, "y", 4.0, 6.0) / rms(r, "v", 4.0, 6.0)
    print(f"\nregressor={regressor}: RMS(y)/RMS(v) over [4,6] = {ratio:.4f}")
    assert lo <= ratio <= hi


def test_sampled_theta_rejects_exactly_in_the_sampled_loop(theta_star_50, fixed_continuous):
    """theta* (continuous interpolation) leaves O(w h) of each sinusoid in the sampled loop;
    moved onto the sampled constraints it rejects to rounding level (G = G0, no noise)."""
    d = theta_star_50
    res = {}
    for sampled in (False, True):
        if sampled:
            ctrl = FixedController(plants.G0(), H, omegas=W1, N=50, sampled=True)
        else:
            ctrl = fixed_continuous
            ctrl.reset()
        r = run(ctrl, plants.G0(), 4.0, noise=False, change=None)
        res[sampled] = np.abs(r["y"][r["t"] >= 3.0]).max()
        # the theta moved by O(w h) only
        assert np.linalg.norm(ctrl.theta - d.theta) <= 0.05 * np.linalg.norm(d.theta)
    print(f"\nmax|y| over [3,4] s: continuous theta* {res[False]:.2e}, sampled {res[True]:.2e}")
    assert res[True] < 1e-6
    assert res[False] > 100 * res[True]
