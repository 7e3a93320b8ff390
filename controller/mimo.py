r"""The coupled adaptive law for a two-axis (p = m = 2) plant: the MIMO extension of eqs. (10)-(18).

Plant and model
---------------
y = G(s)[u] + d with y, u, d in R^2 (tip/tilt), and a nominal 2 x 2 model G0(s) with
entries G0_ki (output k, input i), each stable and analytic in Re s >= -delta0/2.
The controller is a 2 x 2 matrix of filters in the Laguerre basis of eq. (5)
(``controller.basis``), one parameter vector theta_ij in R^(N+1) per entry:

    z = y - G0[u]                                   (10), now a vector
    u_i = -tau0_i sum_j theta_ij^T alpha(s)[z_j]    K_ij(s, Theta) = theta_ij^T alpha(s)

tau0_i = 1 / (high-frequency gain of G0_ii) normalizes each actuator as tau0 does in (10).
Theta = [theta_xx; theta_xy; theta_yx; theta_yy] has 4 (N + 1) entries (204 at N = 50).

The regressor (eqs. (11)-(14) for the vector loop)
--------------------------------------------------
With constant Theta, output k of the model is

    (G0[u])_k = sum_i G0_ki[u_i] = -sum_i sum_j theta_ij^T tau0_i G0_ki[alpha[z_j]],

so with the regressor phi_k in R^(4(N+1)) whose block (i, j) is

    phi_k^(ij) = tau0_i G0_ki(s) alpha(s)[z_j]                                     (*)

y_k = z_k - Theta^T phi_k: y is affine in every theta_ij (the swapping term of (12)
appears when Theta varies, as in the SISO case).  With Theta* the parameters of an
ideal filter, z_k = Theta*^T phi_k + eta_k: the parametric model of (15) with one
equation per output, zeta = z = Phi^T Theta* + eta, Phi = [phi_x, phi_y].

Sampled loop.  As in the SISO controller (``controller.adaptive``), every filter is
discretized exactly (zero-order hold) at the communication step h and u is sampled
and held before it enters G0 -- in the plant and in the model.  (G0[u])_k at the
samples is then exactly -Theta^T phi_k only with phi^(ij) = tau0_i
G0_ki,zoh[alpha_zoh[z_j]], the two ZOH models with the hold between them; it is
computed as alpha_zoh driven by the held samples of q_kij = G0_ki,zoh[z_j]
(discrete SISO operators commute).  That is 2 x (nonzero entries of G0) Laguerre
chains of N + 1 states; a zero entry G0_ki contributes nothing to phi_k.

Least squares on the vector error (16)-(17)
-------------------------------------------
m^2 = 1 + n_d,  n_d' = -delta0 n_d + |z|^2   (|z|^2 = z_x^2 + z_y^2)       (17)
eps = (z - Phi^T Theta) / m^2                                             (16b)
P' = -P Phi Phi^T P / m^2,  Theta' = P Phi eps                         (16a), (16c)

Over one step with w = h / m^2 the exact recursive form is
P^-1 <- P^-1 + w (phi_x phi_x^T + phi_y phi_y^T), a rank-two update, done as two
sequential Sherman-Morrison updates with the a-priori error of the second
measurement recomputed after the first (sequential processing of the two scalar
equations is algebraically identical to the batch update).  The covariance floor of
the SISO law (P = Q + p_min I, Q the pure-LS covariance stored packed; lambda_min(P)
>= p_min) and its normalized share of the gain carry over per measurement.

Projection (18) per axis: S = {Theta : |theta_i| <= theta_max, i = x, y} with
theta_i = [theta_ix; theta_iy] the parameters of actuator i.  On the boundary of an
axis's ball with an outward step, the P-metric normal component along
grad g_i = 2 theta_i (zero outside block i) is removed, jointly when both axes are
active (a 2 x 2 Gram solve); a discrete step that still leaves a ball is pulled back
radially.  Saturation after K per axis: |u_i| <= u_max_i.

Checked in tests/test_mimo_controller.py against independent computations: the
regressor reproduces scipy's ZOH simulation of G0[u] (y affine in Theta), and with
G = G0 and no noise the loop drives the error and y to zero.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import scipy.linalg

from . import mimo_kernel as K
from ._kernel import pack_lower, unpack_lower
from .adaptive import DEFAULT_LAM, DEFAULT_P0, DEFAULT_P_MIN, DEFAULT_THETA_MAX, _as_P0
from .basis import LaguerreBasis
from .lti import SS, as_ss, high_frequency_gain, is_lti, poles, zoh


def _krylov(A: np.ndarray, b: np.ndarray, tol: float) -> np.ndarray:
    """Orthonormal basis of span{b, A b, A^2 b, ...} (Arnoldi, twice orthogonalized)."""
    n = A.shape[0]
    scale = max(np.linalg.norm(b), 1e-300)
    V: list[np.ndarray] = []
    v = b.astype(float).copy()
    for _ in range(n):
        for _ in range(2):
            for q in V:
                v = v - (q @ v) * q
        nv = np.linalg.norm(v)
        if nv <= tol * scale:
            break
        V.append(v / nv)
        scale = max(scale, np.linalg.norm(A @ V[-1]))
        v = A @ V[-1]
    return np.array(V).T.reshape(n, len(V))


def minimal_siso(ss: SS, tol: float = 1e-9) -> SS:
    """Controllable then observable part of a balanced SISO realization, by orthogonal Krylov projections.

    A slice G0[k, i] of a block-diagonal 2 x 2 model keeps the other axis's states
    (uncontrollable or unobservable from that entry); they are removed here.
    """
    A, B, C, D = ss
    if A.shape[0] == 0:
        return ss
    V = _krylov(A, B, tol)
    A, B, C = V.T @ A @ V, V.T @ B, C @ V
    W = _krylov(A.T, C, tol)
    return as_ss((W.T @ A @ W, W.T @ B, C @ W, D))


def _is_zero(ss: SS) -> bool:
    try:
        high_frequency_gain(ss)
    except ValueError:
        return True
    return False


def g0_entries(G0: Any) -> list[list[SS | None]]:
    """The 2 x 2 entries of G0 as balanced, minimal SISO realizations (None: a zero entry).

    ``G0`` is a 2 x 2 python-control ``StateSpace``/``TransferFunction`` or a 2 x 2 nested
    list whose entries are anything ``controller.lti.as_ss`` takes (LTI, sections,
    (A, B, C, D)) or None / 0 for a zero entry.
    """
    if is_lti(G0):   # python-control is loaded only when a user gives such an object (issue 22)
        import control  # noqa: PLC0415

        if (G0.noutputs, G0.ninputs) != (2, 2):
            raise ValueError(f"G0 must be 2 x 2 (two axes), got {G0.noutputs} x {G0.ninputs}")
        if G0.isdtime(strict=True):
            raise ValueError("G0 must be continuous time (dt = 0)")
        sys = G0 if isinstance(G0, control.StateSpace) else control.ss(G0)
        A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
        rows: Sequence[Sequence[Any]] = [[(A, B[:, [i]], C[[k], :], D[k, i]) for i in range(2)]
                                         for k in range(2)]
    elif isinstance(G0, (list, tuple)) and len(G0) == 2 and all(isinstance(r, (list, tuple)) and len(r) == 2
                                                                 for r in G0):
        rows = G0
    else:
        raise TypeError("G0 must be a 2 x 2 python-control LTI or a 2 x 2 nested list of SISO models")
    out: list[list[SS | None]] = []
    for k in range(2):
        row: list[SS | None] = []
        for i in range(2):
            e = rows[k][i]
            if e is None or (np.isscalar(e) and e == 0):
                row.append(None)
                continue
            ss = minimal_siso(as_ss(e))
            row.append(None if _is_zero(ss) else ss)
        out.append(row)
    if out[0][0] is None or out[1][1] is None:
        raise ValueError("G0's diagonal entries must be nonzero (each actuator moves its own axis)")
    return out


class CommonFactor(NamedTuple):
    """A 2 x 2 model with one SISO factor: G0_ki = M_ki g (``diag(g, g) [[1, c], [c, 1]]`` has
    M = [[1, c], [c, 1]]).  ``g`` is anything ``controller.lti.as_ss`` takes; it is realized as
    the SISO controller realizes its G0."""

    g: Any
    M: Any


def common_factor(entries: list[list[SS | None]], rtol: float = 1e-11) -> tuple[SS, np.ndarray] | None:
    """(g, M) with entry_ki = M_ki g when the nonzero entries are real multiples of entry (0, 0)
    (same order, frequency responses in a constant real ratio to ``rtol``), else None."""
    ref = entries[0][0]
    assert ref is not None
    n = ref[0].shape[0]
    w = np.geomspace(1.0, 1e5, 7)

    def resp(ss: SS) -> np.ndarray:
        A, B, C, D = ss
        return np.array([C @ np.linalg.solve(1j * wi * np.eye(A.shape[0]) - A, B) + D for wi in w])

    r0 = resp(ref)
    M = np.zeros((2, 2))
    for k in range(2):
        for i in range(2):
            e = entries[k][i]
            if e is None:
                continue
            if e[0].shape[0] != n:
                return None
            ratio = resp(e) / r0
            m = float(np.real(ratio[0]))
            if not np.all(np.abs(ratio - m) <= rtol * abs(m)):
                return None
            M[k, i] = m
    M[0, 0] = 1.0
    return ref, M


class CoupledAdaptiveController:
    """Coupled (2 x 2) robust adaptive filter: the MIMO eq. (18), derivation in the module docstring.

    Per communication step t_k the caller does::

        u = ctrl.output(t_k)          # (u_x, u_y): from z before t_k only (no feedthrough)
        ctrl.update(t_k, (y_x, y_y))  # y measured at t_k with u applied

    Parameters
    ----------
    G0
        2 x 2 nominal model (see ``controller.mimo.g0_entries``); e.g. ``fmus.plants.G0_2x2(c)``.
    h
        Communication step (s); every filter is discretized exactly at h.
    N, lam
        Laguerre basis of eq. (5) for every entry K_ij: N + 1 functions, pole -lam.
    delta0
        Normalization (17); every entry of G0 must be analytic in Re s >= -delta0/2.
    P0
        Initial covariance (scalar times I, or a 4(N+1) square matrix), Laguerre coordinates.
    theta_max
        Radius of each axis's ball ``|theta_i| <= theta_max`` (projection of (18), per axis).
    u_max
        Saturation per axis (scalar or two values).
    p_min
        Floor on lambda_min(P).
    t_on, t_freeze
        Enable control and adaptation at t_on; freeze Theta at t_freeze (None: never).
    monitor_every
        Steps between exact lambda_min(P) evaluations (signal ``lambda_min_P``); default 1 s.
    tau0
        Two values overriding tau0_i = 1 / high-frequency gain of G0_ii.
    theta0
        Initial Theta (4 (N + 1) values, Laguerre coordinates).
    covariance
        ``"auto"``: the common-factor storage (two blocks of order 2 (N + 1), see
        ``controller/c/mimo_law.h``) when every entry is G0_ki = M_ki g and P0 = p I, else the
        full packed triangle; ``"full"``: always the full triangle (same law, other rounding).
    """

    signal_names: tuple[str, ...] = K.SIGNAL_NAMES

    def __init__(self, G0: Any, h: float, N: int = 50, lam: float = DEFAULT_LAM, delta0: float = 0.01,
                 P0: Any = DEFAULT_P0, theta_max: float = DEFAULT_THETA_MAX, u_max: Any = np.inf,
                 p_min: float = DEFAULT_P_MIN, t_on: float = 0.0, t_freeze: float | None = None,
                 monitor_every: int | None = None, tau0: Any = None,
                 theta0: np.ndarray | None = None, covariance: str = "auto") -> None:
        if not (np.isfinite(h) and h > 0):
            raise ValueError(f"communication step h must be > 0, got {h!r}")
        if not (np.isfinite(delta0) and delta0 > 0):
            raise ValueError(f"delta0 must be > 0 (normalization eq. (17)), got {delta0!r}")
        self.basis = LaguerreBasis(N, lam)
        if isinstance(G0, CommonFactor):
            g, M = as_ss(G0.g), np.asarray(G0.M, float).reshape(2, 2)
            if M[0, 0] == 0 or M[1, 1] == 0:
                raise ValueError("G0's diagonal entries must be nonzero (each actuator moves its own axis)")
            self.common: tuple[SS, np.ndarray] | None = (g, M)
            self.entries = [[None if M[k, i] == 0 else (g[0], g[1], M[k, i] * g[2], M[k, i] * g[3])
                             for i in range(2)] for k in range(2)]
        else:
            self.common = None
            self.entries = g0_entries(G0)
        for k in range(2):
            for i in range(2):
                e = self.entries[k][i]
                p = poles(e) if e is not None else np.zeros(0)
                if p.size and np.max(p.real) >= -delta0 / 2:
                    raise ValueError(f"G0[{k}, {i}] has a pole at {p[np.argmax(p.real)]:.6g}: need every "
                                     f"pole in Re s < -delta0/2 = {-delta0 / 2:g} (eqs. (5), (17))")
        self.h, self.N, self.lam, self.delta0 = float(h), int(N), float(lam), float(delta0)
        n = self.basis.n
        npar = 4 * n
        self.P0 = _as_P0(P0, npar)
        lmin0 = float(scipy.linalg.eigvalsh(self.P0, subset_by_index=[0, 0])[0])
        if not (np.isfinite(p_min) and 0.0 <= p_min < lmin0):
            raise ValueError(f"p_min must satisfy 0 <= p_min < lambda_min(P0) = {lmin0:g}, got {p_min!r}")
        if not theta_max > 0:
            raise ValueError(f"theta_max must be > 0 (projection set of eq. (18)), got {theta_max!r}")
        umax = np.broadcast_to(np.asarray(u_max, float), (2,)).copy()
        if not np.all(umax > 0):
            raise ValueError(f"u_max must be > 0 per axis (saturation after K), got {u_max!r}")
        if tau0 is None:
            tau = np.array([1.0 / high_frequency_gain(self.entries[i][i]) for i in range(2)])
        else:
            tau = np.broadcast_to(np.asarray(tau0, float), (2,)).copy()
        self.tau0 = tau
        self.u_max = umax
        self.theta_max, self.p_min = float(theta_max), float(p_min)
        self.t_on, self.t_freeze = float(t_on), t_freeze
        self._theta0 = np.zeros(npar) if theta0 is None else np.asarray(theta0, float).reshape(npar).copy()
        for i in range(2):
            if np.linalg.norm(self._theta0[i * 2 * n:(i + 1) * 2 * n]) > self.theta_max:
                raise ValueError("theta0 must lie in the projection set |theta_i| <= theta_max (eq. (18))")
        self._pairs = [(k, i) for k in range(2) for i in range(2) if self.entries[k][i] is not None]
        self.common = common_factor(self.entries) if self.common is None else self.common
        isotropic = np.array_equal(self.P0, self.P0[0, 0] * np.eye(npar))
        if covariance not in ("auto", "full"):
            raise ValueError(f"covariance must be 'auto' or 'full', got {covariance!r}")
        common_ok = self.common is not None and isotropic and covariance == "auto"
        self.mode = K.MODE_COMMON if common_ok else K.MODE_GENERAL
        if self.mode == K.MODE_COMMON:
            # the model is exactly G0_ki = M_ki g: every entry from the one realization of g
            g, M = self.common
            self.entries = [[None if M[k, i] == 0 else (g[0], g[1], M[k, i] * g[2], M[k, i] * g[3])
                             for i in range(2)] for k in range(2)]
        n0 = max(self.entries[k][i][0].shape[0] for k, i in self._pairs)
        nc = 1 if self.mode == K.MODE_COMMON else len(self._pairs)
        self._lay = K.Layout(n, n0, len(self._pairs), nc, self.mode)
        self._iw = self._lay.iw
        self._ws = np.zeros(self._lay.total)
        self._work = np.zeros(npar * npar + 4 * npar)
        self.signal_values = np.zeros(len(self.signal_names))
        self._ptr = K.bind(self._ws, self._iw, self.signal_values, self._work)
        self._io = self._ptr.contents.io
        L = K.lib()
        self._c_output, self._c_update = L.ctrl2_output_p, L.ctrl2_update_p
        self._c_reset, self._c_flags, self._c_lmin, self._c_flush = (L.ctrl2_reset, L.ctrl2_flags,
                                                                      L.ctrl2_lambda_min, L.ctrl2_flush)
        self.monitor_every = int(monitor_every) if monitor_every else max(1, int(round(1.0 / self.h)))
        self._build_filters()
        self.reset()

    def _build_filters(self) -> None:
        lay, ws, iw, h, n = self._lay, self._ws, self._iw, self.h, self._lay.n
        c, gam = self.basis.zoh(h)
        self._c_set_c(c)
        lay.view(ws, "gam")[:] = gam
        for e, (k, i) in enumerate(self._pairs):
            iw[K.I_EK + e], iw[K.I_EI + e] = k, i
            A, B, C, D = self.entries[k][i]
            m = A.shape[0]
            Phi, Gam = zoh(A, B, h)
            # padded to the largest order with zeros: the extra states stay at zero
            lay.view(ws, "Phi0")[e, :m, :m], lay.view(ws, "Gam0")[e, :m] = Phi, Gam
            lay.view(ws, "C0")[e, :m], lay.view(ws, "D0")[e] = C, D
        if self.mode == K.MODE_COMMON:
            g, M = self.common
            chains = [g]
            coef = self.tau0[None, :] * M                       # a_k,i = tau0_i M_ki
            iw[K.I_CH:K.I_CH + 4] = np.where(M != 0, 0, -1).ravel()
            # A = sum_k a_k a_k^T = V diag(mu) V^T: (V (x) I) Q stays block diagonal (mimo_law.h)
            mu, V = np.linalg.eigh(coef.T @ coef)
            ws[K.V:K.V + 4] = V.ravel()
            ws[K.CV:K.CV + 4] = (coef @ V).ravel()                 # c_km = (V^T a_k)_m
            ws[K.MU:K.MU + 2] = mu
        else:
            chains = [self.entries[k][i] for k, i in self._pairs]
            coef = np.tile(self.tau0, (2, 1))
            ch = -np.ones((2, 2), np.int64)
            for e, (k, i) in enumerate(self._pairs):
                ch[k, i] = e
            iw[K.I_CH:K.I_CH + 4] = ch.ravel()
        ws[K.COEF:K.COEF + 4] = coef.ravel()
        for e, (A, B, C, D) in enumerate(chains):
            m = A.shape[0]
            Phi, Gam = zoh(A, B, h)
            lay.view(ws, "Phic")[e, :m, :m], lay.view(ws, "Gamc")[e, :m] = Phi, Gam
            # "loop" regressor: alpha_zoh driven by the held samples of q = G0_zoh[z]
            lay.view(ws, "F")[e, :, :m] = np.outer(gam, C)
            lay.view(ws, "gc")[e] = gam * D
        ws[K.H] = h
        ws[K.ND_A] = np.exp(-self.delta0 * h)
        ws[K.ND_B] = -np.expm1(-self.delta0 * h) / self.delta0
        ws[K.PMIN] = self.p_min
        ws[K.THMAX] = self.theta_max
        ws[K.TAU0:K.TAU0 + 2] = self.tau0
        ws[K.UMAX:K.UMAX + 2] = self.u_max
        ws[K.T_ON] = self.t_on
        ws[K.T_FREEZE] = np.inf if self.t_freeze is None else float(self.t_freeze)
        ws[K.MONITOR_EVERY] = self.monitor_every
        lay.view(ws, "theta0")[:] = self._theta0
        Q0 = self.P0 - self.p_min * np.eye(lay.npar)
        if self.mode == K.MODE_COMMON:
            q = pack_lower(Q0[0, 0] * np.eye(2 * n))
            lay.view(ws, "Q0")[:] = np.concatenate([q, q])
        else:
            lay.view(ws, "Q0")[:] = pack_lower(Q0)

    def _c_set_c(self, col: np.ndarray) -> None:
        col = np.ascontiguousarray(col, float)
        K.lib().ctrl2_set_c(self._ptr, col.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))

    def reset(self) -> None:
        """Back to t = 0: filter states and n_d zero, Theta = theta0, Q = P0 - p_min I."""
        self._c_reset(self._ptr)

    # --- events -------------------------------------------------------------------
    def _set_flags(self, **flags: bool) -> None:
        """The one place events change the state; the law adapts iff active and not frozen
        (``ctrl2_flags`` in C, which also applies t_on and t_freeze in ``ctrl2_output``)."""
        slots = {"active": K.ACTIVE, "frozen": K.FROZEN, "auto_on": K.AUTO_ON,
                 "freeze_pending": K.FREEZE_PENDING}
        for name, value in flags.items():
            self._ws[slots[name]] = 1.0 if value else 0.0
        self._c_flags(self._ptr)

    def enable(self) -> None:
        """Switch the control on."""
        self._set_flags(active=True, auto_on=False)

    def disable(self) -> None:
        """Switch the control off (u = 0)."""
        self._set_flags(active=False, auto_on=False)

    def freeze(self) -> None:
        """Stop adapting: theta keeps its value."""
        self._set_flags(frozen=True, freeze_pending=False)

    def unfreeze(self) -> None:
        """Adapt again."""
        self._set_flags(frozen=False, freeze_pending=False)

    # --- the step -----------------------------------------------------------------
    def output(self, t: float) -> np.ndarray:
        """(u_x, u_y) at t: from samples of z before t only (no direct feedthrough).

        Parameters
        ----------
        t : float
            Time of the communication point (s).
        """
        self._io[0] = t
        self._c_output(self._ptr)
        return self._ws[K.U:K.U + 2].copy()

    def update(self, t: float, y: Sequence[float]) -> None:
        """Take the measured (y_x, y_y) at t (with the u of ``output(t)`` applied) and advance to t + h
        (and every ``monitor_every`` steps lambda_min(P)).

        Parameters
        ----------
        t : float
            Time of the communication point (s).
        y : sequence of float
            The measured y_x, y_y.
        """
        io = self._io
        io[1] = y[0]
        io[2] = y[1]
        self._c_update(self._ptr)

    def native_handle(self) -> int:
        """Address of this controller's ``ctrl2_t`` (valid while the controller lives)."""
        return ctypes.addressof(self._ptr.contents)

    def native_block(self) -> tuple[int, int, int, int, int]:
        """The vector native block of the co-simulation's native loop: (address of
        ``void ctrl2_block_out(void *handle, double t, double *y)``, of
        ``void ctrl2_block_upd(void *handle, const double *u)``, handle, n_in = 2, n_out = 2);
        ``out`` writes (u_x, u_y) at t, ``upd`` takes (y_x, y_y): what ``output`` and ``update`` do."""
        return (K.c_function_address("ctrl2_block_out"), K.c_function_address("ctrl2_block_upd"),
                self.native_handle(), 2, 2)

    def signals(self) -> dict[str, float]:
        """The internal signals by name."""
        return dict(zip(self.signal_names, self.signal_values.tolist(), strict=True))

    # --- read-outs ----------------------------------------------------------------
    @property
    def theta(self) -> np.ndarray:
        """Theta (4 (N + 1),) in Laguerre coordinates, blocks xx, xy, yx, yy (a copy)."""
        return self._lay.view(self._ws, "theta").copy()

    def theta_blocks(self) -> np.ndarray:
        """Theta as a (2, 2, N + 1) array: [i, j] = theta_ij of K_ij (u_i from z_j)."""
        return self.theta.reshape(2, 2, self.basis.n)

    @property
    def P(self) -> np.ndarray:
        """The covariance P = Q + p_min I (Laguerre coordinates, a copy)."""
        lay = self._lay
        npar, m = lay.npar, 2 * lay.n
        self._c_flush(self._ptr)   # the law leaves its last update of Q pending
        q = lay.view(self._ws, "Q")
        if self.mode == K.MODE_COMMON:
            half = m * (m + 1) // 2
            B = scipy.linalg.block_diag(unpack_lower(q[:half], m), unpack_lower(q[half:], m))
            T = np.kron(self._ws[K.V:K.V + 4].reshape(2, 2), np.eye(m))
            Q = T @ B @ T.T
            Q = 0.5 * (Q + Q.T)
        else:
            Q = unpack_lower(q, npar)
        return Q + self.p_min * np.eye(npar)

    def lambda_min_P(self) -> float:
        """lambda_min(P), by the C law's single-threaded eigen-solver (per block in the common form)."""
        return float(self._c_lmin(self._ptr))

    @property
    def steps(self) -> int:
        """Steps taken since the last reset."""
        return int(self._ws[K.K])

    def regressors(self) -> np.ndarray:
        """(phi_x, phi_y) of the last step, shape (2, 4 (N + 1))."""
        return self._lay.view(self._ws, "phi").copy()

    def K_freqresp(self, w: np.ndarray) -> np.ndarray:
        """tau0-scaled K(j w) = [tau0_i theta_ij^T alpha(j w)], shape (len(w), 2, 2): u = -K[z].

        Parameters
        ----------
        w : array_like
            Frequencies (rad/s).
        """
        a = self.basis.freqresp(w)
        th = self.theta_blocks()
        return np.einsum("wl,ijl->wij", a, th) * self.tau0[None, :, None]

    @property
    def active(self) -> bool:
        """Whether the control is on."""
        return bool(self._ws[K.ACTIVE])

    @property
    def frozen(self) -> bool:
        """Whether adaptation is frozen."""
        return bool(self._ws[K.FROZEN])
