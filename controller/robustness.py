"""Robustness and performance figures of Sec. II-III for G0, a full-order G and a controller.

``robustness_table`` returns one row per figure, each naming the equation it
evaluates, its value, the threshold and whether the condition holds:

* eq. (1):  max |Delta_m(j w)|, Delta_m = G/G0 - 1 (information, no threshold);
* eqs. (3)/(8): ||G0 K Delta_m||_inf < 1 (small-gain stability);
* eq. (4):  peak of |S(j w)|, S = (1 - G0 K)/(1 + G0 K Delta_m), and max |S(j w_i)|
  at the disturbance frequencies (threshold 1e-8: complete rejection);
* LTI loop stable: all closed-loop poles in Re s < 0 (needs an LTI G);
* eq. (9):  ||S||_1 v0, the bound on limsup |y| (needs an LTI G; valid when (8) holds);
* eq. (19): theta_bar_max ||tau0 alpha||_1 ||G0 Delta_m||_1 < 1 (needs an LTI G).

K(s) = tau0 theta^T alpha(s) in the Laguerre basis; ||tau0 alpha||_1 is the
largest L1 norm of its entries and theta_bar_max defaults to ||theta||_1
(both in Laguerre coordinates).  L1 norms come from exact impulse responses.
A full-order G given only as a frequency-response callable yields the
frequency-domain rows; the L1 rows are then NaN.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from .basis import LaguerreBasis
from .lti import as_freq_callable, as_ss, freqresp, impulse_l1, is_lti

COLUMNS = ["equation", "quantity", "value", "threshold", "holds"]


def _is_lti(G: Any) -> bool:
    if is_lti(G) or (isinstance(G, tuple) and len(G) == 4):
        return True
    return isinstance(G, list | tuple) and bool(G) and all(hasattr(s, "ss") for s in G)


def _parts(ctrl: Any) -> tuple[LaguerreBasis, float, np.ndarray]:
    return ctrl.basis, float(ctrl.tau0), np.asarray(ctrl.theta, float)


def closed_loop(G0: Any, G: Any, basis: LaguerreBasis, tau0: float, theta: np.ndarray) -> tuple:
    """(A, B, C, D) of d -> y for y = G u + d, z = y - G0 u, u = -tau0 theta^T alpha[z] (eq. (4))."""
    AG, BG, CG, DG = as_ss(G)
    A0, B0, C0, D0 = as_ss(G0)
    AL, bL = basis.A(), basis.b()
    Ku = -tau0 * theta
    nG, n0, n = AG.shape[0], A0.shape[0], basis.n
    A = np.zeros((nG + n0 + n, nG + n0 + n))
    A[:nG, :nG] = AG
    A[:nG, nG + n0:] = np.outer(BG, Ku)
    A[nG:nG + n0, nG:nG + n0] = A0
    A[nG:nG + n0, nG + n0:] = np.outer(B0, Ku)
    A[nG + n0:, :nG] = np.outer(bL, CG)
    A[nG + n0:, nG:nG + n0] = -np.outer(bL, C0)
    A[nG + n0:, nG + n0:] = AL + (DG - D0) * np.outer(bL, Ku)
    B = np.concatenate([np.zeros(nG + n0), bL])
    C = np.concatenate([CG, np.zeros(n0), DG * Ku])
    return A, B, C, 1.0


def robustness_table(G0: Any, G: Any, ctrl: Any, omegas: Any = None, v0: float = 0.05,
                     theta_bar_max: float | None = None, w: np.ndarray | None = None) -> pd.DataFrame:
    """The figures of eqs. (1), (3)/(8), (4), (9), (19) as a pandas table (see module docstring).

    Parameters
    ----------
    G0
        Nominal plant (LTI).
    G
        Full-order plant: LTI, a list of sections (objects with ``ss()`` and
        ``freqresp(w)``) or a callable w -> G(j w).
    ctrl
        Anything with ``basis``, ``tau0`` and ``theta`` (AdaptiveController,
        FixedController, design.Design).
    omegas
        Disturbance frequencies for the ``|S(j w_i)|`` row (optional).
    v0
        Noise bound ``sup |v|`` of eq. (9).
    theta_bar_max
        Bound on ``||theta||_1`` for eq. (19); default ``||theta||_1`` of ``ctrl``.
    w
        Frequency grid (rad/s) of the H-infinity norms; default 20000 points, 1e-2 to 1e5.
    """
    basis, tau0, theta = _parts(ctrl)
    g0ss = as_ss(G0)
    gf = as_freq_callable(G)
    wg = np.logspace(-2, 5, 20000) if w is None else np.asarray(w, float)
    g0 = freqresp(g0ss, wg)
    L = tau0 * g0 * (basis.freqresp(wg) @ theta)        # G0 K
    dm = gf(wg) / g0 - 1.0
    S = (1.0 - L) / (1.0 + L * dm)
    rows = [
        ("(1)", "max |Delta_m(jw)|", float(np.abs(dm).max()), np.nan, None),
        ("(3)/(8)", "||G0 K Delta_m||_inf", float(np.abs(L * dm).max()), 1.0, bool(np.abs(L * dm).max() < 1)),
        ("(4)", "max |S(jw)|", float(np.abs(S).max()), np.nan, None),
    ]
    if omegas is not None:
        wi = np.atleast_1d(np.asarray(omegas, float))
        Li = tau0 * freqresp(g0ss, wi) * (basis.freqresp(wi) @ theta)
        Si = np.abs((1.0 - Li) / (1.0 + Li * (gf(wi) / freqresp(g0ss, wi) - 1.0)))
        rows.append(("(4)", "max |S(jw_i)|", float(Si.max()), 1e-8, bool(Si.max() < 1e-8)))
    tb = float(np.abs(theta).sum()) if theta_bar_max is None else float(theta_bar_max)
    if _is_lti(G):
        cl = closed_loop(G0, G, basis, tau0, theta)
        stable = bool(np.max(np.linalg.eigvals(cl[0]).real) < 0)
        rows.append(("LTI loop", "max Re(closed-loop pole)", float(np.max(np.linalg.eigvals(cl[0]).real)),
                     0.0, stable))
        s_l1 = impulse_l1(cl) if stable else np.inf
        rows.append(("(9)", "||S||_1 v0 (bound on limsup |y|)", s_l1 * v0, np.nan, None))
        gss = as_ss(G)
        # G0 Delta_m = G - G0 as one (parallel) realization
        A = np.block([[gss[0], np.zeros((gss[0].shape[0], g0ss[0].shape[0]))],
                      [np.zeros((g0ss[0].shape[0], gss[0].shape[0])), g0ss[0]]])
        diff = (A, np.concatenate([gss[1], g0ss[1]]), np.concatenate([gss[2], -g0ss[2]]), gss[3] - g0ss[3])
        a_l1 = tau0 * float(laguerre_l1(basis).max())
        lhs = tb * a_l1 * impulse_l1(diff)
        rows.append(("(19)", "theta_bar_max ||tau0 alpha||_1 ||G0 Delta_m||_1", lhs, 1.0, bool(lhs < 1)))
    else:
        rows.append(("(9)", "||S||_1 v0 (bound on limsup |y|)", np.nan, np.nan, None))
        rows.append(("(19)", "theta_bar_max ||tau0 alpha||_1 ||G0 Delta_m||_1", np.nan, 1.0, None))
    return pd.DataFrame(rows, columns=COLUMNS)


def laguerre_l1(basis: LaguerreBasis, steps_per_tau: int = 200) -> np.ndarray:
    """||L_k||_1 for k = 0..N from the exact impulse response x(t) = exp(A t) b.

    The Laguerre state matrix has one (N+1)-fold eigenvalue -lam, whose computed
    eigenvalues are ill-conditioned, so the generic pole-based integrator is not
    used: the response is sampled with the exact Toeplitz transition matrix at
    dt = 1/(lam steps_per_tau) until t = (4 N + 60)/lam, past the support of the
    highest-order function, and |x_k| integrated by the trapezoid rule.
    """
    lam, n = basis.lam, basis.n
    dt = 1.0 / (lam * steps_per_tau)
    c, _ = basis.zoh(dt)
    Phi = np.zeros((n, n))
    for k in range(n):
        Phi[k:, k] = c[: n - k]
    steps = int(np.ceil((4 * basis.N + 60) / lam / dt))
    x = basis.b().copy()
    total = 0.5 * np.abs(x)
    for _ in range(steps):
        x = Phi @ x
        total += np.abs(x)
    total -= 0.5 * np.abs(x)
    return total * dt
