"""The non-adaptive design of Sec. III-A: Lemma 1, theta* of Lemma 2 / eq. (7), a robust variant.

Conventions.  The controller applies u = -K[z] with K(s) = tau0 theta^T alpha(s)
(eq. (10)), alpha realized in the Laguerre basis (``controller.basis``), theta in
Laguerre coordinates.  Then 1 - G0 K is the numerator of S(s) in (4)/(6)
(A Lambda - B Theta over A Lambda), and the cost (7) is

    J(theta) = || G0(s) K(s) ||_inf = || B Theta / (A Lambda) ||_inf

(the paper's Theta absorbs tau0).  The interpolation constraints of (7),
A Lambda - B Theta = D_s L, are G0(j w_i) K(j w_i) = 1 at every disturbance
frequency w_i: two real linear equations in theta per frequency, so
n_d = deg D_s = 2 (number of frequencies).

The minimization is a second-order cone program on a frequency grid
(min t s.t. |G0 K(j w_g)| <= t), solved with cvxpy + CLARABEL, then

* polished onto the constraints by the minimum-norm correction
  theta <- theta - E^+ (E theta - f), so |S(j w_i)| is at rounding level;
* checked on a dense grid (the "true" H-infinity norm, reported as ``J``).

Why the equality constraints are eliminated.  Once N is large enough
(N = 25 at lam = 150, N = 50 at lam = 300) the grid optimum is J = 1, the
bound forced by |G0 K(j w_i)| = 1: the grid cones at and next to each w_i
are active and the cone at w_i carries exactly the rows of the equality
constraints, so equality and cone multipliers are not unique.  With the
equalities kept, CLARABEL's dual residual stalls near 3e-3 and it stops with
a numerical error at N = 100 and 200 (lam = 150, 300, 600).  The program is therefore solved
in the null space of the constraints: theta = theta_p + Z xi with theta_p
the minimum-norm solution of E theta = f and Z an orthonormal basis of
ker E (both from one complete QR of E^T).  Z is orthonormal, so the grid rows
keep the conditioning of the Laguerre rows (condition number ~10 at N = 100),
every xi meets the constraints to rounding, and the program has only cones.

The grid.  Laguerre function k has phase k phi(w), phi = 2 atan(w / lam),
so at large N a log grid under-samples the filter near w = lam; the default
grid adds 8 (N + 1) points uniform in phi (``default_grid``).

The robust design adds |G0 K Delta_m(j w_g)| <= rho < 1 on the grid, so that
condition (8) holds with margin, for a full-order G (LTI, sections or a
frequency-response callable) or a bound |Delta_m(j w)| (callable or array).
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.linalg

from .adaptive import DEFAULT_LAM, FilterController
from .basis import LaguerreBasis
from .lti import as_freq_callable, as_ss, freqresp, high_frequency_gain, poles, zoh


@dataclass
class Design:
    """A fixed filter theta (Laguerre coordinates) and the figures of its design.

    Attributes
    ----------
    theta : numpy.ndarray
        The N + 1 filter parameters, Laguerre coordinates.
    N, lam : int, float
        Filter order and Laguerre pole of eq. (5).
    tau0 : float
        The reciprocal high-frequency gain of G0 used (eq. (10)).
    omegas : numpy.ndarray
        The disturbance frequencies w_i (rad/s).
    kind : str
        ``"lemma1"``, ``"theta_star"`` or ``"robust"``.
    J, J_grid : float
        ``||G0 K||_inf`` of eq. (7) on a dense grid, and on the optimization grid.
    S_at_omegas : numpy.ndarray
        ``|1 - G0 K(j w_i)|`` at each disturbance frequency (0: rejected exactly).
    robust_peak : float
        Dense-grid ``max |G0 K Delta_m|`` when Delta_m was given (condition (8)), else NaN.
    rho : float
        The robust design's bound, else NaN.
    solver : str
        The convex solver that found theta (empty for Lemma 1).
    info : dict
        Solver details.
    """

    theta: np.ndarray
    N: int
    lam: float
    tau0: float
    omegas: np.ndarray
    kind: str                      # "lemma1", "theta_star" or "robust"
    J: float                       # dense-grid ||G0 K||_inf, eq. (7)
    J_grid: float                  # value on the optimization grid
    S_at_omegas: np.ndarray        # |1 - G0 K(j w_i)|
    robust_peak: float = np.nan    # dense-grid max |G0 K Delta_m| when Delta_m was given
    rho: float = np.nan
    solver: str = ""
    info: dict = field(default_factory=dict)

    @property
    def basis(self) -> LaguerreBasis:
        """The design's Laguerre basis (N, lam)."""
        return LaguerreBasis(self.N, self.lam)

    def theta_paper(self, normalized: bool = False) -> np.ndarray:
        """theta* in the paper's monomial coordinates of eq. (5).

        Parameters
        ----------
        normalized : bool
            As :meth:`cosim.controller.basis.LaguerreBasis.to_paper`.
        """
        return self.basis.to_paper(self.theta, normalized)


def _nominal(G0: Any, tau0: float | None) -> tuple:
    ss = as_ss(G0)
    p = poles(ss)
    if p.size and np.max(p.real) >= 0:
        raise ValueError(f"A(s) not Hurwitz: G0 has a pole at {p[np.argmax(p.real)]:.6g} (eq. (5))")
    return ss, (float(tau0) if tau0 is not None else 1.0 / high_frequency_gain(ss))


def _check_frequencies(ss: tuple, omegas: np.ndarray, N: int) -> np.ndarray:
    w = np.atleast_1d(np.asarray(omegas, float))
    if w.size == 0 or np.any(w <= 0) or len(np.unique(w)) != w.size:
        raise ValueError("disturbance frequencies must be distinct and > 0 rad/s (roots of D_s(s))")
    n_d = 2 * w.size
    if N + 1 < n_d:
        raise ValueError(f"N + 1 = {N + 1} < n_d = deg D_s = {n_d}: Lemma 1 needs N + 1 >= n_d")
    g = np.abs(freqresp(ss, w))
    scale = np.max(np.abs(freqresp(ss, np.logspace(-1, 5, 200))))
    bad = w[g < 1e-9 * scale]
    if bad.size:
        raise ValueError(f"B(s) and D_s(s) not coprime: G0 has a zero at j{bad[0]:g} (Lemma 1)")
    return w


def _rows(ss: tuple, basis: LaguerreBasis, tau0: float, w: np.ndarray) -> np.ndarray:
    """Complex rows a(w) with G0 K(j w) = a(w) theta."""
    return (tau0 * freqresp(ss, w))[:, None] * basis.freqresp(w)


def _interp(ss: tuple, basis: LaguerreBasis, tau0: float, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = _rows(ss, basis, tau0, w)
    E = np.vstack([a.real, a.imag])
    f = np.concatenate([np.ones(w.size), np.zeros(w.size)])
    return E, f


def default_grid(omegas: np.ndarray, n: int = 3000, w_max: float = 1e5, N: int | None = None,
                 lam: float | None = None) -> np.ndarray:
    """Log grid 0.1 .. w_max rad/s, refined around each disturbance frequency.

    With ``N`` and ``lam``: plus 8 (N + 1) points uniform in phi = 2 atan(w / lam),
    the phase variable of the Laguerre all-pass factor, so that theta^T L(j w)
    (a trigonometric polynomial of degree N in phi) is sampled at least 8 times
    per period of its fastest term for any N.
    """
    w_min = 0.1
    parts = [np.logspace(np.log10(w_min), np.log10(w_max), n)]
    parts += [wi * (1 + np.linspace(-0.2, 0.2, 41)) for wi in np.atleast_1d(omegas)]
    if N is not None and lam is not None:
        m = 8 * (int(N) + 1)
        wp = float(lam) * np.tan(0.5 * np.pi * np.arange(1, m) / m)
        parts.append(wp[(wp > w_min) & (wp < w_max)])
    return np.unique(np.concatenate(parts))


def _null_space(E: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(theta_p, Z): every theta_p + Z xi solves E theta = f; Z orthonormal basis of ker E.

    One complete QR of E^T = Q R: E theta = R1^T Q1^T theta, so theta_p = Q1 R1^-T f
    is the minimum-norm solution and Z = Q2 spans the null space.
    """
    m = E.shape[0]
    Q, R = np.linalg.qr(E.T, mode="complete")
    r = np.abs(np.diag(R[:m]))
    if r.min() <= 1e-12 * r.max():
        # distinct frequencies and coprime B, D_s make E full rank (Lemma 1); guard the rest
        raise ValueError("the interpolation constraints of eq. (7) are rank deficient "
                         "(disturbance frequencies too close)")
    theta_p = Q[:, :m] @ scipy.linalg.solve_triangular(R[:m].T, f, lower=True)
    return theta_p, Q[:, m:]


def _dense_peak(fun: Callable[[np.ndarray], np.ndarray], w_max: float = 1e5) -> float:
    """max |fun(j w)| on 20000 log points, refined by a fine local grid at the maximum."""
    w = np.logspace(-2, np.log10(w_max), 20000)
    m = np.abs(fun(w))
    k = int(np.argmax(m))
    lo, hi = w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
    wf = np.linspace(lo, hi, 2001)
    return float(max(m.max(), np.abs(fun(wf)).max()))


def _delta_m_callable(G0ss: tuple, G: Any = None, delta_m: Any = None) -> Callable | None:
    if G is not None and delta_m is not None:
        raise ValueError("give either the full-order G or a bound delta_m, not both")
    if G is not None:
        g = as_freq_callable(G)
        return lambda w: g(w) / freqresp(G0ss, w) - 1.0
    if delta_m is not None:
        if callable(delta_m):
            return lambda w: np.asarray(delta_m(np.asarray(w, float)), complex)
        raise ValueError("delta_m must be a callable w -> Delta_m(j w) (or a bound |Delta_m(j w)|)")
    return None


def lemma1(G0: Any, omegas: Any, lam: float = DEFAULT_LAM, tau0: float | None = None) -> Design:
    """The unique theta of Lemma 1 with N + 1 = n_d: solve the 2 n_w interpolation equations.

    Parameters
    ----------
    G0 : LTI
        Nominal plant (python-control TF or SS).
    omegas : array_like
        Disturbance frequencies w_i (rad/s); N = 2 len(omegas) - 1.
    lam : float
        Laguerre pole of eq. (5).
    tau0 : float, optional
        Reciprocal high-frequency gain of G0 (eq. (10)); default computed from G0.

    Returns
    -------
    Design
    """
    ss, tau0 = _nominal(G0, tau0)
    w = np.atleast_1d(np.asarray(omegas, float))
    N = 2 * w.size - 1
    w = _check_frequencies(ss, w, N)
    basis = LaguerreBasis(N, lam)
    E, f = _interp(ss, basis, tau0, w)
    theta = np.linalg.solve(E, f)
    return _finish(ss, basis, tau0, w, theta, "lemma1", J_grid=np.nan, solver="direct")


def theta_star(
    G0: Any,
    omegas: Any,
    N: int = 50,
    lam: float = DEFAULT_LAM,
    tau0: float | None = None,
    grid: np.ndarray | None = None,
    G: Any = None,
    delta_m: Any = None,
    rho: float | None = None,
) -> Design:
    """theta* of Lemma 2 / eq. (7); with ``rho`` (and G or delta_m) the robust design.

    Parameters
    ----------
    G0, omegas
        Nominal plant (LTI) and the disturbance frequencies w_i (rad/s).
    N, lam
        Filter order and Laguerre pole (eq. (5)).
    tau0
        Reciprocal high-frequency gain of G0 (eq. (10)); default computed from G0.
    grid
        Optimization grid (rad/s); default ``default_grid(omegas, N=N, lam=lam)``.
    G, delta_m, rho
        Robust design: ``|G0 K Delta_m(j w)| <= rho < 1`` on the grid, Delta_m = G/G0 - 1
        from a full-order G (LTI, sections, callable) or given directly as a callable.
    """
    ss, tau0 = _nominal(G0, tau0)
    w = _check_frequencies(ss, omegas, int(N))
    if G is not None or delta_m is not None or rho is not None:
        return _theta_star(ss, tau0, w, int(N), lam, grid, G, delta_m, rho)
    # the nominal design is a function of these arrays and numbers alone: a program solved before in
    # this process (a scenario's FixedController, a report, the tests) is not solved again
    key = (tuple((m.shape, m.tobytes()) for m in map(np.asarray, ss)), tau0, w.tobytes(), int(N),
           float(lam), None if grid is None else np.asarray(grid, float).tobytes())
    if key not in _DESIGNS:
        if len(_DESIGNS) >= _DESIGNS_KEPT:
            _DESIGNS.pop(next(iter(_DESIGNS)))
        _DESIGNS[key] = _theta_star(ss, tau0, w, int(N), lam, grid, None, None, None)
    return copy.deepcopy(_DESIGNS[key])


#: nominal designs of this process, by their inputs (oldest dropped first beyond _DESIGNS_KEPT)
_DESIGNS: dict[tuple, Design] = {}
_DESIGNS_KEPT = 32


def _theta_star(ss: tuple, tau0: float, w: np.ndarray, N: int, lam: float, grid: np.ndarray | None,
                G: Any, delta_m: Any, rho: float | None) -> Design:
    """:func:`theta_star` once G0 is realized (``ss``, ``tau0``) and the frequencies checked."""
    basis = LaguerreBasis(N, lam)
    dm = _delta_m_callable(ss, G, delta_m)
    if rho is not None:
        if dm is None:
            raise ValueError("the robust design needs the full-order G or delta_m (condition (8))")
        if not 0 < rho < 1:
            raise ValueError(f"rho must lie in (0, 1) for condition (8), got {rho!r}")
    if basis.n == 2 * w.size and rho is None:
        # N + 1 = n_d: the constraints alone fix theta (Lemma 1); nothing to minimize
        E, f = _interp(ss, basis, tau0, w)
        return _finish(ss, basis, tau0, w, np.linalg.solve(E, f), "theta_star", J_grid=np.nan,
                       solver="direct", dm=dm)
    wg = default_grid(w, N=basis.N, lam=basis.lam) if grid is None else np.asarray(grid, float)
    E, f = _interp(ss, basis, tau0, w)
    theta_p, Z = _null_space(E, f)
    a = _rows(ss, basis, tau0, wg)
    # in the null space: G0 K(j w_g) = a theta_p + (a Z) xi (and the same for G0 K Delta_m)
    ad = None if rho is None else a * dm(wg)[:, None]
    if Z.shape[1] == 0:
        # robust design with N + 1 = n_d: theta is fixed, only feasibility is left
        theta, status, caught = theta_p, "optimal", []
        if np.max(np.abs(ad @ theta_p)) > rho:
            raise ValueError(f"the convex program of eq. (7) is infeasible (no theta meets "
                             f"|G0 K Delta_m| <= {rho} with the constraints)")
        t_value = float(np.max(np.abs(a @ theta_p)))
    else:
        xi = cp.Variable(Z.shape[1])
        t = cp.Variable()

        def cone(rows: np.ndarray, bound: Any) -> cp.Constraint:
            c, A = rows @ theta_p, rows @ Z
            return cp.SOC(bound * np.ones(wg.size), cp.vstack([c.real + A.real @ xi, c.imag + A.imag @ xi]),
                          axis=0)

        cons = [cone(a, t)] + ([] if ad is None else [cone(ad, float(rho))])
        prob = cp.Problem(cp.Minimize(t), cons)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            # CLARABEL may stop at ~1e-8 accuracy ("optimal_inaccurate"); the polish
            # below restores the constraints and the dense-grid J is reported
            try:
                prob.solve(solver=cp.CLARABEL)
            except cp.SolverError as e:
                raise RuntimeError(f"CLARABEL failed on the convex program of eq. (7) (N = {basis.N}, "
                                   f"lam = {basis.lam:g}, {wg.size} grid points): {e}") from None
        status = prob.status
        if xi.value is None or status not in ("optimal", "optimal_inaccurate"):
            why = f" (no theta meets |G0 K Delta_m| <= {rho} with the constraints)" if rho else ""
            raise ValueError(f"the convex program of eq. (7) is {status}{why}")
        theta, t_value = theta_p + Z @ np.asarray(xi.value, float), float(t.value)
    kind = "robust" if rho is not None else "theta_star"
    d = _finish(ss, basis, tau0, w, theta, kind, J_grid=t_value, solver="CLARABEL", dm=dm)
    d.rho = np.nan if rho is None else float(rho)
    d.info["status"] = status
    d.info["grid_points"] = int(wg.size)
    d.info["warnings"] = [str(c.message) for c in caught]
    return d


def _polish(E: np.ndarray, f: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Minimum-norm move of theta onto E theta = f; the second pass removes the rounding of the first."""
    for _ in range(2):
        theta = theta - np.linalg.lstsq(E, E @ theta - f, rcond=None)[0]
    return theta


def _finish(ss, basis, tau0, w, theta, kind, J_grid, solver, dm=None) -> Design:
    E, f = _interp(ss, basis, tau0, w)
    theta = _polish(E, f, theta)
    S_w = np.abs(1.0 - _rows(ss, basis, tau0, w) @ theta)
    J = _dense_peak(lambda x: _rows(ss, basis, tau0, x) @ theta)
    d = Design(theta=theta, N=basis.N, lam=basis.lam, tau0=tau0, omegas=w, kind=kind, J=J,
               J_grid=J_grid, S_at_omegas=S_w, solver=solver)
    if dm is not None:
        d.robust_peak = _dense_peak(lambda x: (_rows(ss, basis, tau0, x) @ theta) * dm(x))
    return d


def sampled_rows(G0: Any, basis: LaguerreBasis, tau0: float, w: np.ndarray, h: float) -> np.ndarray:
    """Complex rows a_d(w) with G0_d K_d(e^{j w h}) = a_d(w) theta for the loop that runs.

    The controller advances its filters by their exact ZOH: u_k = -tau0 theta^T x_k,
    x_{k+1} = Phi x_k + gamma z_k, so K_d(q) = tau0 theta^T (q I - Phi)^-1 gamma, and
    z = y - G0_d[u] with G0_d(q) = C0 (q I - Phi0)^-1 Gam0 + D0 the ZOH of G0.
    """
    A0, B0, C0, D0 = as_ss(G0)
    Phi0, Gam0 = zoh(A0, B0, h)
    c, gam = basis.zoh(h)
    Phi = np.zeros((basis.n, basis.n))
    for k in range(basis.n):
        Phi[k:, k] = c[: basis.n - k]
    rows = []
    for wi in np.atleast_1d(np.asarray(w, float)):
        q = np.exp(1j * wi * h)
        g0d = C0 @ np.linalg.solve(q * np.eye(A0.shape[0]) - Phi0, Gam0) + D0
        rows.append(g0d * tau0 * np.linalg.solve(q * np.eye(basis.n) - Phi, gam))
    return np.array(rows)


def sampled_theta(design: Design, G0: Any, h: float) -> np.ndarray:
    """theta* moved (minimum-norm change) onto the interpolation constraints of the SAMPLED loop.

    ``theta_star`` puts the zeros of 1 - G0 K at j w_i in continuous time (Lemma 2); the
    discrete loop's notches then miss e^{j w_i h} by O(w_i h) (25-40 dB of rejection at
    h = 1e-4 s).  Imposing 1 - G0_d K_d(e^{j w_i h}) = 0 (``sampled_rows``) instead keeps
    theta* where the convex program put it up to O(w h) and rejects exactly.
    """
    a = sampled_rows(G0, design.basis, design.tau0, design.omegas, h)
    E = np.vstack([a.real, a.imag])
    f = np.concatenate([np.ones(a.shape[0]), np.zeros(a.shape[0])])
    return _polish(E, f, np.asarray(design.theta, float))


class FixedController(FilterController):
    """The LTI filter u = -tau0 theta^T alpha(s)[z] with theta fixed (Sec. III-A).

    Same realization, interface and signal names as ``AdaptiveController``;
    ``lambda_min_P`` is NaN (there is no P) and nothing adapts.

    Give either ``theta`` (Laguerre coordinates, e.g. ``Design.theta``) or the
    disturbance frequencies ``omegas``: then theta* of eq. (7) is designed here
    (the robust variant when ``rho`` and the full-order ``G`` are given) and, with
    ``sampled=True`` (default), moved onto the sampled loop's interpolation
    constraints (``sampled_theta``) so that the running loop rejects exactly.

    Parameters
    ----------
    G0 : LTI
        Nominal plant (python-control TF or SS).
    h : float
        Communication step (s); the filter is discretized exactly at h.
    theta : array_like, optional
        Fixed filter parameters in Laguerre coordinates (or give ``omegas``).
    N : int, optional
        Filter order; default from ``theta``, else 50.
    lam : float
        Laguerre pole of eq. (5).
    delta0 : float
        Normalization of eq. (17) (signal ``m2``; nothing adapts).
    u_max : float
        Saturation +-u_max.
    t_on : float
        Control on from t_on (s).
    tau0 : float, optional
        Reciprocal high-frequency gain of G0 (eq. (10)).
    regressor : str
        As :class:`AdaptiveController` (the signals ``z``, ``eps``).
    omegas : array_like, optional
        Disturbance frequencies (rad/s): design theta* of eq. (7) here.
    G : LTI or sections, optional
        Full-order plant for the robust design (with ``rho``).
    rho : float, optional
        Bound of the robust design, ``|G0 K Delta_m| <= rho`` on the grid.
    sampled : bool
        Move theta* onto the sampled loop's interpolation constraints (default True).
    """

    def __init__(self, G0: Any, h: float, theta: Any = None, N: int | None = None, lam: float = DEFAULT_LAM,
                 delta0: float = 0.01, u_max: float = np.inf, t_on: float = 0.0, tau0: float | None = None,
                 regressor: str = "loop", omegas: Any = None, G: Any = None,
                 rho: float | None = None, sampled: bool = True) -> None:
        if (theta is None) == (omegas is None):
            raise ValueError("FixedController needs exactly one of theta or omegas (the frequencies of D_s)")
        if theta is None:
            self.design = theta_star(G0, omegas, N=50 if N is None else int(N), lam=lam, tau0=tau0,
                                     G=G, rho=rho)
            theta, N, tau0 = self.design.theta, self.design.N, self.design.tau0
            if sampled:
                theta = sampled_theta(self.design, G0, h)
        else:
            self.design = None
        theta = np.asarray(theta, float).reshape(-1)
        N = theta.size - 1 if N is None else int(N)
        if theta.size != N + 1:
            raise ValueError(f"theta has {theta.size} entries, N + 1 = {N + 1} expected")
        super().__init__(G0, h, N=N, lam=lam, delta0=delta0, theta0=theta, u_max=u_max, t_on=t_on,
                         tau0=tau0, regressor=regressor)
        self.signal_values[list(self.signal_names).index("lambda_min_P")] = np.nan

    @classmethod
    def from_design(cls, design: Design, G0: Any, h: float, **kw: Any) -> FixedController:
        """A fixed controller from a :class:`~cosim.controller.design.Design` (its theta, N, lam, tau0).

        Parameters
        ----------
        design : Design
            From :func:`~cosim.controller.design.theta_star` or :func:`~cosim.controller.design.lemma1`.
        G0 : model
            The nominal plant.
        h : float
            Sample time (s).
        **kw
            Further constructor arguments.
        """
        return cls(G0, h, theta=design.theta, N=design.N, lam=design.lam, tau0=design.tau0, **kw)

    def reset(self) -> None:
        super().reset()
        self.signal_values[list(self.signal_names).index("lambda_min_P")] = np.nan

    def freeze(self) -> None:
        """Nothing adapts: kept for the common event interface."""

    def unfreeze(self) -> None:
        """Nothing adapts: kept for the common event interface."""
