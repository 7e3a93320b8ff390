"""The theta* controller of nonadaptive_known.toml: exact rejection in the sampled loop.

Checked in a plain loop independent of the master: G0 discretized by scipy's ZOH
(``scipy.signal.cont2discrete``), the FixedController stepped per sample, the
residue at each frequency measured by the lock-in fit.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from cosim.controller.design import FixedController
from cosim.fmus import plants
from scipy.signal import cont2discrete

from cosim.study.report import fit_sinusoids

#: tier: seconds of designs, long simulations or fits each (not in `make test-fast`)
pytestmark = pytest.mark.slow

H = 1e-4
W = [37.3, 75.6, 111.9, 303.5]


@pytest.fixture(scope="module")
def block():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return FixedController(plants.G0(), H, omegas=W, N=50)


def residue_db(theta, block, seconds=4.0):
    """20 log10 of the residue of unit sinusoids at W in y, loop y = G0 u + d on G0 itself."""
    g0 = plants.G0()
    A, B, C, D, _ = cont2discrete((g0.A, g0.B, g0.C, g0.D), H, method="zoh")
    c = FixedController(g0, H, theta=theta, N=block.design.N, lam=block.design.lam, tau0=block.design.tau0)
    n = int(round(seconds / H))
    t = np.arange(n) * H
    d = np.sum(np.sin(np.outer(W, t)), axis=0)
    x = np.zeros(A.shape[0])
    y = np.empty(n)
    b, cr, dd = B[:, 0], C[0], float(D[0, 0])
    for k in range(n):
        u = c.output(t[k])
        y[k] = cr @ x + dd * u + d[k]
        c.update(t[k], y[k])
        x = A @ x + b * u
    sel = t >= 1.0           # the nominal loop's slowest pole is near -90 1/s: settled long before
    amp, _, _ = fit_sinusoids(t[sel], y[sel], W)
    return 20 * np.log10(amp)


def test_continuous_design_is_untouched_and_the_shift_is_small(block):
    assert np.max(block.design.S_at_omegas) < 1e-8          # Lemma 2's constraints, continuous time
    shift = np.linalg.norm(block.theta - block.design.theta) / np.linalg.norm(block.design.theta)
    assert 0 < shift < 0.05                                  # O(omega h) with omega h <= 0.03


def test_sampled_theta_rejects_exactly_where_the_continuous_one_does_not(block):
    sampled = residue_db(block.theta, block)
    continuous = residue_db(block.design.theta, block)
    assert np.all(sampled < -120.0)        # down to rounding: the notches sit at e^{j w_i h}
    assert continuous[-1] > -45.0          # the continuous theta* misses 303.5 rad/s by O(w h)
