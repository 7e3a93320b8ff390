"""The small-gain figure of eq. (8) for a two-axis loop, with the largest singular value.

The loop of the coupled (or decentralized) controller is, with u = -K[z] and K(s) the 2 x 2
matrix [tau0_i theta_ij^T alpha(s)] (diagonal for one SISO controller per axis):

    y = G u + d,   z = y - G0 u = d + (G - G0) u
    =>  z = (I + (G - G0) K)^-1 d,   y = (I - G0 K)(I + (G - G0) K)^-1 d.

With the output multiplicative uncertainty of eq. (1) for matrices, G = (I + Delta_m) G0,
(G - G0) K = Delta_m G0 K, so the MIMO counterpart of (8) is

    ||Delta_m G0 K||_inf = sup_w sigma_max(Delta_m(j w) G0(j w) K(j w)) < 1,

a sufficient condition for the frozen-Theta loop to be stable (small-gain theorem; for SISO
it is |G0 K Delta_m| of (8)); S = (I - G0 K)(I + Delta_m G0 K)^-1 is the MIMO form of (4).
It is evaluated as sigma_max((G - G0) K), so G0 is never inverted (it has right-half-plane
zeros).  The decentralized controller sees the plant's cross-coupling as part of Delta_m
(its G0 is diagonal); the coupled one models it in G0.

All figures are continuous time, as in ``controller.robustness``: an adapted Theta places the
notches of I - G0 K where the *sampled* loop has the disturbance, so the continuous S keeps a
residue of the order of the hold's phase w h / 2 at the disturbance frequencies (about 5 % at
303.5 rad/s, h = 1e-4, for the adapted two-axis loops), while the simulated y is at the noise.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd

from .lti import as_freq_callable

COLUMNS = ["equation", "quantity", "value", "threshold", "holds", "worst_w_rad_s", "fails_at_rad_s"]

Freq2x2 = Callable[[np.ndarray], np.ndarray]


def freq2x2(G: Any) -> Freq2x2:
    """w -> G(j w) of shape (len(w), 2, 2) from a callable, a 2 x 2 python-control LTI or a nested list."""
    import control

    if callable(G) and not isinstance(G, control.LTI):
        return lambda w: np.asarray(G(np.atleast_1d(np.asarray(w, float))), complex).reshape(-1, 2, 2)
    if isinstance(G, control.LTI):
        def f(w: np.ndarray) -> np.ndarray:
            w = np.atleast_1d(np.asarray(w, float))
            return np.moveaxis(np.asarray(G(1j * w), complex).reshape(2, 2, w.size), -1, 0)
        return f
    entries = [[None if e is None else as_freq_callable(e) for e in row] for row in G]

    def g(w: np.ndarray) -> np.ndarray:
        w = np.atleast_1d(np.asarray(w, float))
        out = np.zeros((w.size, 2, 2), complex)
        for k in range(2):
            for i in range(2):
                if entries[k][i] is not None:
                    out[:, k, i] = entries[k][i](w)
        return out
    return g


def controller_freqresp(K: Any) -> Freq2x2:
    """w -> K(j w) (u = -K[z]) of a CoupledAdaptiveController, a pair of SISO controllers
    (``basis``, ``tau0``, ``theta``: one per axis, decentralized) or a callable."""
    if hasattr(K, "K_freqresp"):
        return K.K_freqresp
    if isinstance(K, (list, tuple)) and len(K) == 2:
        def f(w: np.ndarray) -> np.ndarray:
            w = np.atleast_1d(np.asarray(w, float))
            out = np.zeros((w.size, 2, 2), complex)
            for i, c in enumerate(K):
                out[:, i, i] = float(c.tau0) * (c.basis.freqresp(w) @ np.asarray(c.theta, float))
            return out
        return f
    if callable(K):
        return lambda w: np.asarray(K(w), complex).reshape(-1, 2, 2)
    raise TypeError("K must be a CoupledAdaptiveController, a pair of SISO controllers or a callable")


def _bands(w: np.ndarray, bad: np.ndarray) -> str:
    """'a-b, c-d' rad/s of the runs of True in ``bad`` (empty when none)."""
    if not bad.any():
        return ""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(int), [0]])))
    return ", ".join(f"{w[a]:.4g}-{w[b - 1]:.4g}" for a, b in zip(edges[::2], edges[1::2], strict=True))


def small_gain_curve(G0: Any, G: Any, K: Any, w: np.ndarray | None = None) -> pd.DataFrame:
    """sigma_max(Delta_m G0 K)(j w), sigma_max(Delta_m), sigma_max(S) per frequency (columns w, ...)."""
    w = np.logspace(-1, 5, 6000) if w is None else np.asarray(w, float)
    g0, g, k = freq2x2(G0)(w), freq2x2(G)(w), controller_freqresp(K)(w)
    dG = g - g0
    loop = dG @ k                                           # Delta_m G0 K
    S = sensitivity(G0, G, K, w)
    dm = dG @ np.linalg.inv(g0)                             # for information only (G0 inverted)
    sv = lambda m: np.linalg.svd(m, compute_uv=False)[:, 0]  # noqa: E731
    return pd.DataFrame({"w": w, "sigma_max_DmG0K": sv(loop), "sigma_max_Dm": sv(dm), "sigma_max_S": sv(S)})


def small_gain_table(G0: Any, G: Any, K: Any, omegas: Any = None,
                     w: np.ndarray | None = None) -> pd.DataFrame:
    """The MIMO figures of eqs. (1), (8), (4) as a pandas table, with where (8) fails.

    Parameters
    ----------
    G0, G
        Nominal and full-order 2 x 2 plants (callable w -> (len(w), 2, 2), 2 x 2 LTI or nested list).
    K
        The controller (see ``controller.mimo_robustness.controller_freqresp``).
    omegas
        Disturbance frequencies (optional): a list (on both axes) or ``{"x": [...], "y": [...]}``.
        The row is ``max |S(j w_i) e_a|``, the residue of a unit sinusoid at w_i entering axis a
        (the column of S for that axis: the loop need not reject w_i in the other direction).
    w
        Frequency grid (rad/s); default 6000 points, 1e-1 to 1e5.
    """
    c = small_gain_curve(G0, G, K, w)
    wv, sg = c["w"].to_numpy(), c["sigma_max_DmG0K"].to_numpy()
    i = int(np.argmax(sg))
    rows = [
        ("(1)", "max sigma_max(Delta_m(jw))", float(c["sigma_max_Dm"].max()), np.nan, None,
         float(wv[int(np.argmax(c["sigma_max_Dm"]))]), ""),
        ("(3)/(8)", "||Delta_m G0 K||_inf (sigma_max)", float(sg[i]), 1.0, bool(sg[i] < 1.0), float(wv[i]),
         _bands(wv, sg >= 1.0)),
        ("(4)", "max sigma_max(S(jw))", float(c["sigma_max_S"].max()), np.nan, None,
         float(wv[int(np.argmax(c["sigma_max_S"]))]), ""),
    ]
    if omegas is not None:
        per_axis = omegas if isinstance(omegas, dict) else {"x": omegas, "y": omegas}
        worst, at = -1.0, np.nan
        for a, ws in per_axis.items():
            wi = np.atleast_1d(np.asarray(ws, float))
            col = np.abs(sensitivity(G0, G, K, wi)[:, :, "xy".index(a)])
            r = np.sqrt((col**2).sum(axis=1))
            if r.max() > worst:
                worst, at = float(r.max()), float(wi[int(np.argmax(r))])
        rows.append(("(4)", "max |S(jw_i) e_axis| (disturbance directions)", worst, np.nan, None, at, ""))
    return pd.DataFrame(rows, columns=COLUMNS)


def sensitivity(G0: Any, G: Any, K: Any, w: np.ndarray) -> np.ndarray:
    """S(j w) = (I - G0 K)(I + (G - G0) K)^-1, d -> y, shape (len(w), 2, 2)."""
    w = np.atleast_1d(np.asarray(w, float))
    g0, g, k = freq2x2(G0)(w), freq2x2(G)(w), controller_freqresp(K)(w)
    eye = np.eye(2)[None]
    return (eye - g0 @ k) @ np.linalg.inv(eye + (g - g0) @ k)
