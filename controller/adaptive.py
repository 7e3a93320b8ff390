"""The adaptive closed loop of eq. (18), one communication step per call.

Per communication step t_k the caller does::

    u = ctrl.output(t_k)      # depends only on z(t_0..t_{k-1}): no direct feedthrough
    ctrl.update(t_k, y_k)     # y_k measured at t_k with u_k applied (y includes d)

Discrete time
-------------
All filters are discretized exactly (zero-order hold) at the communication
step h: G0 driven by the held u (for z = y - G0[u], eq. (10)), the Laguerre
realization of alpha(s) driven by the held z (w = tau0 alpha[z]) and the
regressor phi = tau0 G0 alpha [z].  n_d of eq. (17) is integrated exactly for
z held over the step.

The regressor must describe the loop that is actually run: u = -theta^T w is
*sampled and held* before it enters G0 (in the plant and in the model G0[u]),
so for constant theta G0[theta^T w] = theta^T phi holds exactly at the samples
only with phi = tau0 G0_zoh[ alpha_zoh[z] ] -- the cascade of the two ZOH
models, with the hold between them (``regressor="loop"``, default; computed
as alpha_zoh driven by the held samples of q = G0_zoh[z], since discrete LTI
operators commute).  The ZOH of the continuous cascade alpha(s) G0(s)
(``regressor="cascade"``) omits that hold: least squares then places the
notches of 1 - G0 K where the *model* has the disturbance, not where the sampled
loop has it, and leaves ~1 % of each sinusoid (RMS(y) 1.16-1.17 x noise instead
of 1.00 in the paper's example; see tests/test_controller_closed_loop.py).

The least-squares law (16) becomes the exact recursive form of
P^-1 <- P^-1 + w phi phi^T, w = h / m^2, i.e. the Sherman-Morrison update,
which is unconditionally stable in h.  Covariance monitoring ("its minimum
eigenvalue is always greater than a small positive constant", Sec. III-B) is
built in: P = Q + p_min I with Q the pure-LS covariance, so
lambda_min(P) >= p_min by construction; the floor's share of the gain is
normalized (w p_min phi / (1 + w p_min |phi|^2)), so the a-posteriori error
factor stays in (-1, 1] for any h.  Optional covariance resetting sets
Q back to P0 - p_min I when lambda_min(P) (checked every ``monitor_every``
steps) falls below ``reset_below``.

Signals
-------
``signal_names`` / ``signal_values`` (updated in place by ``update``):
u (applied at this step), z, eps (normalized error (15)), m2, theta_norm
(|theta|, Laguerre coordinates), lambda_min_P (exact, refreshed every
``monitor_every`` steps; NaN for FixedController), saturated (1.0 when u was
clipped), y (the measurement received), yhat0 (G0[u]), phi_norm, adapting.

Coordinates
-----------
theta is kept in Laguerre coordinates (``controller.basis``); ``theta_paper()``
gives the paper's theta_0..theta_N.  The paper's P(0) = 100 I lives in its
monomial coordinates, where the regressors s^j / (s + lam)^(N+1) have sizes
from lam^-(N+1) to lam^-1; the same estimator in our coordinates has
P0 = 100 M^-1 M^-T (``LaguerreBasis.paper_P0``), whose eigenvalues at N = 50,
lam = 300 run from rounding level (it is not even positive definite in floating
point) up to 1.3e-2: practically no adaptation.  What the
paper's figure shows ("since P(0) is large enough, the control law quickly
identifies and rejects") is reproduced in our orthonormal coordinates by
P0 = 1e6 I (default).  Measured on the paper's example (G of order 19, N = 50,
lam = 300, control on at 5 s), RMS(y) / RMS(noise) over [6.5, 15] s is
29.3, 2.23, 1.02, 1.00, 1.00 for P0 = 1e2, 1e4, 1e5, 1e6, 1e8 (times I).
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np

from . import _kernel as K
from .basis import LaguerreBasis
from .lti import as_ss, high_frequency_gain, poles, zoh

DEFAULT_LAM = 300.0
DEFAULT_P0 = 1e6
DEFAULT_P_MIN = 1e-6
DEFAULT_THETA_MAX = 1e3


def _as_P0(P0: Any, n: int) -> np.ndarray:
    P = np.asarray(P0, float)
    if P.ndim == 0:
        P = float(P) * np.eye(n)
    if P.shape != (n, n):
        raise ValueError(f"P0 must be a scalar or an {n}x{n} matrix (N + 1 = {n}), got shape {P.shape}")
    if not np.allclose(P, P.T, rtol=1e-12, atol=0.0):
        raise ValueError("P0 must be symmetric (P(0) = P0^T > 0, eq. (16))")
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        raise ValueError("P0 is not positive definite (P(0) = P0^T > 0, eq. (16))") from None
    return 0.5 * (P + P.T)


class FilterController:
    """Common part of the adaptive and the fixed controller: the filter realization,
    the workspace, the signals and the event interface.  See module docstring."""

    signal_names: tuple[str, ...] = K.SIGNAL_NAMES
    adapts: bool = False   # whether theta and P follow the law (16) while active and not frozen
    #: parameters ``set(name, value)`` may change while running (scenario ``set`` events)
    settable: tuple[str, ...] = ("delta0", "u_max", "tau0")

    def __init__(
        self,
        G0: Any,
        h: float,
        N: int = 50,
        lam: float = DEFAULT_LAM,
        delta0: float = 0.01,
        theta0: np.ndarray | None = None,
        u_max: float = np.inf,
        t_on: float = 0.0,
        tau0: float | None = None,
        regressor: str = "loop",
    ) -> None:
        if regressor not in ("loop", "cascade"):
            raise ValueError(f"regressor must be 'loop' or 'cascade', got {regressor!r}")
        self.regressor = regressor
        if not (np.isfinite(h) and h > 0):
            raise ValueError(f"communication step h must be > 0, got {h!r}")
        if not (np.isfinite(delta0) and delta0 > 0):
            raise ValueError(f"delta0 must be > 0 (normalization eq. (17)), got {delta0!r}")
        if not u_max > 0:
            raise ValueError(f"u_max must be > 0 (saturation after K), got {u_max!r}")
        self.basis = LaguerreBasis(N, lam)  # validates N and lam
        self.G0 = as_ss(G0)
        p = poles(self.G0)
        if p.size and np.max(p.real) >= 0:
            raise ValueError(
                f"A(s) not Hurwitz: G0 has a pole at {p[np.argmax(p.real)]:.6g} (eq. (5), A monic Hurwitz)"
            )
        if p.size and np.max(p.real) >= -delta0 / 2:
            raise ValueError(
                f"G0 not analytic in Re s >= -delta0/2 = {-delta0 / 2:g}: pole at {p[np.argmax(p.real)]:.6g} "
                "(eq. (17)); decrease delta0"
            )
        self.h, self.N, self.lam, self.delta0 = float(h), int(N), float(lam), float(delta0)
        self.tau0 = float(tau0) if tau0 is not None else 1.0 / high_frequency_gain(self.G0)
        self.u_max = float(u_max)
        self.t_on = float(t_on)
        n, n0 = N + 1, self.G0[0].shape[0]
        self._lay = K.Layout(n, n0)
        self._iw = self._lay.iw
        self._ws = np.zeros(self._lay.total)
        self.signal_values = np.zeros(len(self.signal_names))
        self._work = np.zeros(n * n + 4 * n)   # lambda_min(P) scratch
        # the one argument of the C law; t and y go through its io field (no conversion per call)
        self._ptr = K.bind(self._ws, self._iw, self.signal_values, self._work)
        self._io = self._ptr.contents.io
        lib = K.lib()
        self._c_output, self._c_update = lib.ctrl_output_p, lib.ctrl_update_p
        self._c_reset, self._c_flags, self._c_lmin = lib.ctrl_reset, lib.ctrl_flags, lib.ctrl_lambda_min
        self._c_set_c, self._c_flush = lib.ctrl_set_c, lib.ctrl_flush
        self._build_filters()
        self._theta0 = np.zeros(n) if theta0 is None else np.asarray(theta0, float).reshape(n).copy()
        self._lay.view(self._ws, "theta0")[:] = self._theta0
        self._ws[K.ADAPTS] = 1.0 if self.adapts else 0.0
        self._ws[K.T_ON] = self.t_on
        self._ws[K.T_FREEZE] = np.inf
        self._ws[K.RESET_BELOW] = -np.inf
        self.reset()

    # --- construction -------------------------------------------------------------
    def _build_filters(self) -> None:
        ws, lay, h = self._ws, self._lay, self.h
        A0, B0, C0, D0 = self.G0
        n, n0 = lay.n, lay.n0
        c, gam = self.basis.zoh(h)
        # the cascade alpha(s) G0(s) as one system [xi; chi], discretized at once
        Ac = np.zeros((n0 + n, n0 + n))
        Ac[:n0, :n0] = A0
        Ac[n0:, :n0] = np.outer(self.basis.b(), C0)
        Ac[n0:, n0:] = self.basis.A()
        Bc = np.concatenate([B0, self.basis.b() * D0])
        Phic, Gamc = zoh(Ac, Bc, h)
        Phi0, Gam0 = Phic[:n0, :n0], Gamc[:n0]
        self._c_set_c(self._ptr, np.ascontiguousarray(c).ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
        lay.view(ws, "gam")[:] = gam
        if self.regressor == "cascade":
            lay.view(ws, "F")[:] = Phic[n0:, :n0]
            lay.view(ws, "gc")[:] = Gamc[n0:]
        else:
            # "loop": alpha_zoh driven by the held samples of q = G0_zoh[z]
            lay.view(ws, "F")[:] = np.outer(gam, C0)
            lay.view(ws, "gc")[:] = gam * D0
        lay.view(ws, "Phi0")[:] = Phi0
        lay.view(ws, "Gam0")[:] = Gam0
        lay.view(ws, "C0")[:] = C0
        ws[K.H] = h
        ws[K.TAU0] = self.tau0
        ws[K.D0] = D0
        ws[K.ND_A] = np.exp(-self.delta0 * h)
        ws[K.ND_B] = -np.expm1(-self.delta0 * h) / self.delta0
        ws[K.UMAX] = self.u_max
        ws[K.THMAX] = np.inf
        ws[K.SIGMA] = 0.0
        ws[K.PMIN] = 0.0

    def reset(self) -> None:
        """Back to t = 0: all filter states and n_d zero, theta = theta0 (and Q = P0 - p_min I)."""
        self._c_reset(self._ptr)

    def set(self, name: str, value: float) -> None:
        """Change a parameter of :attr:`settable` from the next step on; the states are kept.

        ``delta0`` re-derives the normalization filter of eq. (17) (the state n_d is kept).
        """
        if name not in self.settable:
            can = ", ".join(self.settable)
            raise ValueError(f"{type(self).__name__} cannot set {name!r}; settable: {can}")
        v = float(value)
        ok = {"delta0": np.isfinite(v) and v > 0, "u_max": v > 0, "tau0": np.isfinite(v) and v != 0,
              "theta_max": v > 0, "sigma": np.isfinite(v) and v >= 0}.get(name, True)
        if not ok:
            raise ValueError(f"{name} = {value!r} is out of range (see {type(self).__name__}'s docstring)")
        setattr(self, name, v)
        ws = self._ws
        ws[K.ND_A] = np.exp(-self.delta0 * self.h)
        ws[K.ND_B] = -np.expm1(-self.delta0 * self.h) / self.delta0
        ws[K.UMAX], ws[K.TAU0] = self.u_max, self.tau0
        if self.adapts:
            ws[K.THMAX], ws[K.SIGMA] = self.theta_max, self.sigma

    # --- events -------------------------------------------------------------------
    def _set_flags(self, active: bool | None = None, frozen: bool | None = None,
                   auto_on: bool | None = None) -> None:
        """The one place events change the state; the law adapts iff adapting, active and not frozen
        (``ctrl_flags`` in C, which also applies t_on and t_freeze in ``ctrl_output``)."""
        ws = self._ws
        for slot, value in ((K.ACTIVE, active), (K.FROZEN, frozen), (K.AUTO_ON, auto_on)):
            if value is not None:
                ws[slot] = 1.0 if value else 0.0
        self._c_flags(self._ptr)

    def enable(self) -> None:
        """Apply the control u (eq. (18)) from now on."""
        self._set_flags(active=True, auto_on=False)

    def disable(self) -> None:
        """u = 0 from now on (filters keep running)."""
        self._set_flags(active=False, auto_on=False)

    # --- the step -----------------------------------------------------------------
    def output(self, t: float) -> float:
        """u(t): from samples of z before t only (no direct feedthrough); switches on at t_on
        (and the adaptive controller freezes at t_freeze) first."""
        self._io[0] = t
        return self._c_output(self._ptr)

    def update(self, t: float, y: float) -> None:
        """Take the measured y(t) (with the u of ``output(t)`` applied) and advance to t + h
        (the law of eqs. (15)-(18), and every ``monitor_every`` steps lambda_min(P))."""
        self._io[1] = y
        self._c_update(self._ptr)

    def signals(self) -> dict[str, float]:
        """The internal signals by name (u, z, eps, m2, theta_norm, ...)."""
        return dict(zip(self.signal_names, self.signal_values.tolist(), strict=True))

    # --- read-outs ----------------------------------------------------------------
    @property
    def theta(self) -> np.ndarray:
        """theta in Laguerre coordinates (a copy)."""
        return self._lay.view(self._ws, "theta").copy()

    def theta_paper(self, normalized: bool = False) -> np.ndarray:
        """theta in the paper's coordinates theta_0..theta_N of eq. (5)."""
        return self.basis.to_paper(self.theta, normalized)

    @property
    def active(self) -> bool:
        """Whether the control is on."""
        return bool(self._ws[K.ACTIVE])

    @property
    def frozen(self) -> bool:
        """Whether adaptation is frozen."""
        return bool(self._ws[K.FROZEN])

    @property
    def steps(self) -> int:
        """Steps taken since the last reset."""
        return int(self._ws[K.K])

    def native_handle(self) -> int:
        """Address of this controller's ``ctrl_t`` (for native callers of the C law; valid while
        the controller lives)."""
        return ctypes.addressof(self._ptr.contents)

    def native_functions(self) -> tuple[int, int, int]:
        """(address of ``double ctrl_output(ctrl_t*, double t)``, of ``void ctrl_update(ctrl_t*, double y)``,
        this controller's ``ctrl_t*``): what ``output`` and ``update`` call, for a native caller."""
        return K.c_function_address("ctrl_output"), K.c_function_address("ctrl_update"), self.native_handle()


class AdaptiveController(FilterController):
    """Robust adaptive filter of eq. (18): pure least squares (16), normalization (17),
    projection onto ``|theta| <= theta_max``, covariance floor, optional sigma-modification,
    saturation, enable at t_on and freeze at t_freeze.

    Parameters
    ----------
    G0
        Nominal plant, any python-control LTI (TF or SS); realized balanced.
    h
        Communication step (s); every filter is discretized exactly at h.
    N
        Filter order (N + 1 parameters), 50 as in Sec. IV.
    lam
        Laguerre pole / Lambda(s) = (s + lam)^(N+1); the paper does not give it.
        300 rad/s (default) lies inside the disturbance band 37..507 rad/s.  Measured on
        the paper's example (40 s, N = 50, P0 = 1e6 I), RMS(y)/RMS(noise) over
        [6.5, 15] s and [22, 40] s: lam = 30: 1.004 / 4.43; 100: 1.000 / 1.018;
        300: 1.000 / 1.018; 1000: 1.019 / 4.55 -- too small or too large a lam leaves
        the frequencies added at 20 s (up to 507 rad/s) poorly represented.
    delta0
        Normalization (17); G0 must be analytic in Re s >= -delta0/2.
    P0
        Initial covariance in Laguerre coordinates, scalar (times I) or matrix.
    theta_max
        Radius of the projection set S of (18) (Laguerre coordinates, Euclidean).  The
        default 1e3 is "sufficiently large": ``|theta*|`` = 23 for the paper's four
        frequencies (N = 50) and the adaptive estimate stays below 30 in the 40 s run.
    u_max
        Saturation +-u_max after K.
    sigma
        Fixed sigma-modification: theta' = P eps phi - sigma P theta (0: off).
    p_min
        Floor on lambda_min(P).
    t_on, t_freeze
        Enable control and adaptation at t_on; freeze theta at t_freeze (None: never).
    reset_below
        Covariance resetting: Q <- P0 - p_min I when lambda_min(P) < reset_below (None: off).
    monitor_every
        Steps between exact lambda_min(P) evaluations (signal ``lambda_min_P``, and the
        covariance-resetting check); default one per simulated second.
    tau0
        Override the reciprocal high-frequency gain of G0 (eq. (10)).
    theta0
        Initial theta (Laguerre coordinates).
    regressor
        ``"loop"`` (default): phi of the sampled loop, the hold between alpha and G0, which
        rejects to the noise floor; ``"cascade"``: the exact ZOH of the continuous cascade
        alpha G0 (leaves ~1 % of each sinusoid; see the module docstring).
    """

    adapts = True
    settable = FilterController.settable + ("theta_max", "sigma")

    def __init__(
        self,
        G0: Any,
        h: float,
        N: int = 50,
        lam: float = DEFAULT_LAM,
        delta0: float = 0.01,
        P0: Any = DEFAULT_P0,
        theta_max: float = DEFAULT_THETA_MAX,
        u_max: float = np.inf,
        sigma: float = 0.0,
        p_min: float = DEFAULT_P_MIN,
        t_on: float = 0.0,
        t_freeze: float | None = None,
        reset_below: float | None = None,
        monitor_every: int | None = None,
        tau0: float | None = None,
        theta0: np.ndarray | None = None,
        regressor: str = "loop",
    ) -> None:
        n = int(N) + 1 if int(N) == N and N >= 0 else 1
        self.P0 = _as_P0(P0, n)
        lmin0, lmax0 = np.linalg.eigvalsh(self.P0)[[0, -1]]
        if not (np.isfinite(p_min) and 0.0 <= p_min < lmin0):
            raise ValueError(f"p_min must satisfy 0 <= p_min < lambda_min(P0) = {lmin0:g}, got {p_min!r}")
        if not theta_max > 0:
            raise ValueError(f"theta_max must be > 0 (projection set S of eq. (18)), got {theta_max!r}")
        if not (np.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"sigma must be >= 0 (fixed sigma-modification), got {sigma!r}")
        if sigma * h * lmax0 >= 1.0:
            raise ValueError(
                f"sigma h lambda_max(P0) = {sigma * h * lmax0:g} must be < 1 "
                "for a stable discrete sigma-modification"
            )
        if reset_below is not None and not (p_min < reset_below < lmin0):
            raise ValueError(f"reset_below must lie in (p_min, lambda_min(P0)) = ({p_min:g}, {lmin0:g})")
        if theta0 is not None and np.linalg.norm(theta0) > theta_max:
            raise ValueError("theta0 must lie in the projection set |theta| <= theta_max (eq. (18))")
        self.theta_max, self.sigma, self.p_min = float(theta_max), float(sigma), float(p_min)
        self.reset_below = reset_below
        self.t_freeze = t_freeze
        self.monitor_every = int(monitor_every) if monitor_every else max(1, int(round(1.0 / float(h))))
        super().__init__(G0, h, N=N, lam=lam, delta0=delta0, theta0=theta0, u_max=u_max, t_on=t_on, tau0=tau0,
            regressor=regressor,
        )

    def reset(self) -> None:
        ws = self._ws
        ws[K.THMAX] = self.theta_max
        ws[K.SIGMA] = self.sigma
        ws[K.PMIN] = self.p_min
        ws[K.T_FREEZE] = np.inf if self.t_freeze is None else float(self.t_freeze)
        ws[K.MONITOR_EVERY] = self.monitor_every
        ws[K.RESET_BELOW] = -np.inf if self.reset_below is None else float(self.reset_below)
        self._lay.view(ws, "Q0")[:] = K.pack_lower(self.P0 - self.p_min * np.eye(self._lay.n))
        super().reset()

    def _end_pending_freeze(self) -> None:
        self._ws[K.FREEZE_PENDING] = 0.0

    def freeze(self) -> None:
        """Hold theta and P from now on (the loop becomes LTI)."""
        self._end_pending_freeze()
        self._set_flags(frozen=True)

    def unfreeze(self) -> None:
        """Adapt again (while active); cancels a pending t_freeze."""
        self._end_pending_freeze()
        self._set_flags(frozen=False)

    @property
    def resets(self) -> int:
        """Covariance resets since the last reset()."""
        return int(self._ws[K.RESETS])

    @property
    def P(self) -> np.ndarray:
        """The covariance P = Q + p_min I of eq. (16), Laguerre coordinates (a copy)."""
        n = self._lay.n
        self._c_flush(self._ptr)   # the law leaves its last rank-1 update pending
        return K.unpack_lower(self._lay.view(self._ws, "Q"), n) + self.p_min * np.eye(n)

    def lambda_min_P(self) -> float:
        """lambda_min(P), by the C law's single-threaded eigen-solver (Householder + bisection)."""
        return float(self._c_lmin(self._ptr))
