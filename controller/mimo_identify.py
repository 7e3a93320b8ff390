"""Identification of a p x m plant, channel by channel, and the coupling it measures (issue 17).

Each input is excited in turn (the others held at 0), so every measured response G_ij(e^{j w h})
(output i, input j) is a SISO frequency response of ``controller.identify``; each channel is
fitted by :func:`controller.identify.fit_model` (exact-ZOH fit, order chosen per channel).

The coupling is read off the measured responses, model-free: for a plant whose inputs are mixed
before per-axis dynamics, y = diag(G_1, ..., G_p) M u, the ratio G_ij / G_ii = M_ij / M_ii at every
frequency, so c_ij = |G_ij / G_ii| (median over the band, with its spread) is the cross-coupling
coefficient of BeamPlant2x2's [[1, c], [c, 1]].  A large spread says the plant is not of that form
(the coupling has dynamics of its own); the per-channel fit still holds then.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from . import identify as ci


def coupling_table(w: np.ndarray, G: np.ndarray, band: tuple[float, float] | None = None,
                   inputs: list[str] | None = None, outputs: list[str] | None = None) -> pd.DataFrame:
    """|G_ij / G_ii| per off-diagonal channel over ``band``: median, min, max, and the phase spread.

    ``G`` has shape (len(w), p, m) with p = m (square: a diagonal to refer to).
    """
    w = np.asarray(w, float)
    G = np.asarray(G, complex)
    p, m = G.shape[1:]
    if p != m:
        raise ValueError(f"the coupling needs a square plant, got {p} x {m}")
    sel = np.ones(w.size, bool) if band is None else (w >= band[0]) & (w <= band[1])
    inputs = inputs or [f"u{j + 1}" for j in range(m)]
    outputs = outputs or [f"y{i + 1}" for i in range(p)]
    rows = []
    for i in range(p):
        for j in range(m):
            if i == j:
                continue
            r = G[sel, i, j] / G[sel, i, i]
            mag = np.abs(r)
            rows.append({"output": outputs[i], "input": inputs[j],
                         "reference": f"{inputs[i]} -> {outputs[i]}",
                         "coupling": float(np.median(mag)), "min": float(mag.min()), "max": float(mag.max()),
                         "phase_spread_deg": float(np.degrees(np.ptp(np.unwrap(np.angle(r)))))})
    return pd.DataFrame(rows)


def fit_matrix(w: np.ndarray, G: np.ndarray, *, h: float | None, order: int = 3, rel_degree: int | None = 0,
               band: tuple[float, float] | None = None, sigma: np.ndarray | None = None
               ) -> list[list[ci.FitResult | None]]:
    """One :func:`controller.identify.fit_model` per channel; None where the channel was not measured
    (all-NaN column, e.g. no measurable coupling)."""
    G = np.asarray(G, complex)
    p, m = G.shape[1:]
    out: list[list[ci.FitResult | None]] = []
    for i in range(p):
        row: list[ci.FitResult | None] = []
        for j in range(m):
            g = G[:, i, j]
            if not np.all(np.isfinite(g)):
                row.append(None)
                continue
            s = None if sigma is None else sigma[:, i, j]
            row.append(ci.fit_model(w, g, order=order, rel_degree=rel_degree, band=band, h=h, sigma=s))
        out.append(row)
    return out
