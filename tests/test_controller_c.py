"""The C law (controller/c/adaptive_law.c): ISA-independent rounding, the lazily applied update of Q."""

import ctypes
import subprocess

import numpy as np
import pytest
from cosim.controller import _kernel as K
from cosim.controller.adaptive import AdaptiveController
from cosim.fmus import plants

from cosim import _cbuild

H = 1e-4


def _drive(ctrl, steps=3000):
    us = np.empty(steps)
    for k in range(steps):
        t = k * H
        us[k] = ctrl.output(t)
        ctrl.update(t, np.sin(300.0 * t) + 0.5 * np.sin(37.3 * t) + 1e-3 * ctrl.output(t))
    return us


@pytest.mark.process
def test_baseline_build_rounds_like_the_dispatched_one(tmp_path):
    """The AVX2 clone (chosen at load time here) and a baseline-only build give identical bits:
    no FMA, and the vector code fixes every summation order."""
    so = tmp_path / "law_baseline.so"
    subprocess.run([_cbuild.compiler(), *_cbuild.CFLAGS, "-DADAPTIVE_LAW_NO_CLONES", f"-I{K.C_DIR}",
                    "-shared", str(K.SOURCE), "-o", str(so), "-lm"], check=True)
    base = ctypes.CDLL(str(so))
    a = AdaptiveController(plants.G0(), H, N=50, t_on=0.0)
    b = AdaptiveController(plants.G0(), H, N=50, t_on=0.0)
    base.ctrl_output_p.restype = ctypes.c_double
    b._c_output, b._c_update = base.ctrl_output_p, base.ctrl_update_p
    ua, ub = _drive(a), _drive(b)
    assert np.array_equal(ua, ub) and np.abs(ua).max() > 0
    assert np.array_equal(a.theta, b.theta)
    assert np.array_equal(a.P, b.P)


def test_pending_update_is_applied_before_every_read_of_P():
    """P read after any step equals the eager Sherman-Morrison recursion on the same phi."""
    ctrl = AdaptiveController(plants.G0(), H, N=6, P0=1e3, p_min=1e-6, t_on=0.0, theta_max=np.inf)
    for k in range(50):
        t = k * H
        ctrl.output(t)
        P_before = ctrl.P   # flushes
        phi = ctrl.tau0 * ctrl._lay.view(ctrl._ws, "chi")[:7]
        m2 = 1.0 + ctrl._ws[K.ND]
        ctrl.update(t, np.sin(300.0 * t))
        w = H / m2
        Q = P_before - 1e-6 * np.eye(7)
        g = Q @ phi
        Q_ref = Q - np.outer(g, g) * (w / (1.0 + w * phi @ g))
        assert np.allclose(ctrl.P - 1e-6 * np.eye(7), Q_ref, rtol=1e-9, atol=1e-9 * np.abs(Q).max())
        assert np.array_equal(ctrl.P, ctrl.P.T)
