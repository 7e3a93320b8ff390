"""A vendor's two-axis tip/tilt plant as an FMI 3.0 Co-Simulation FMU (pythonfmu3), for the tests.

Not made by our generator, with the vendor's names: inputs ``cmd_tip``, ``cmd_tilt``; outputs
``los_tip``, ``los_tilt`` (line of sight); status outputs ``status_code`` (Int32: 0 ok, 1 a
command beyond ``cmd_limit``) and ``overrange`` (Boolean: |los| above ``los_limit`` on an axis).
Each axis is G0(s) of eq. (20) times one mirror mode (300 Hz tip, 320 Hz tilt), the commands
cross-coupled by ``coupling`` (fixed parameter, default 0.15): y = diag(P_tip, P_tilt) [[1, c], [c, 1]] u.
Stepped exactly for zero-order-hold input (matrix exponential per step size).  Self-contained: an
FMU cannot import our packages.
"""

from __future__ import annotations

import numpy as np
from pythonfmu3 import Boolean, Float64, Fmi3Causality, Fmi3Slave, Fmi3Variability, Int32
from scipy.linalg import expm

_GAIN, _Z1, _Z2, _Z3 = 0.0018, 0.1442, -710.2, 960.0      # eq. (20)
_P1, _A1, _A0 = 162.4, 1781.0, 8.357e5


def _sections(mode_hz: float):
    wp = 2 * np.pi * mode_hz
    wz = 1.05 * wp
    g = wp**2 / wz**2
    return [((_GAIN, -_GAIN * _Z1), (1.0, _P1)),
            ((1.0, -(_Z2 + _Z3), _Z2 * _Z3), (1.0, _A1, _A0)),
            ((g, g * 2 * 0.04 * wz, g * wz**2), (1.0, 2 * 0.03 * wp, wp**2))]


def _axis(mode_hz: float):
    """(A, B, C, D) of one axis, series connection of scaled order-1/2 sections."""
    A, B, C, D = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), 1.0
    for num, den in _sections(mode_hz):
        num, den = np.asarray(num, float), np.asarray(den, float)
        d = num[0]
        r = num - d * den
        if len(den) == 2:
            a, b, c = np.array([[-den[1]]]), np.array([[1.0]]), np.array([[r[1]]])
        else:
            w = np.sqrt(den[2])
            a, b = np.array([[0.0, w], [-w, -den[1]]]), np.array([[0.0], [1.0]])
            c = np.array([[r[2] / w, r[1]]])
        n, m = A.shape[0], a.shape[0]
        An = np.zeros((n + m, n + m))
        An[:n, :n], An[n:, :n], An[n:, n:] = A, b @ C, a
        A, B, C, D = An, np.vstack([B, b * D]), np.hstack([d * C, c]), d * D
    return A, B, C, D


class TipTiltVendor(Fmi3Slave):
    """Two-axis LOS plant (module docstring)."""

    author = "Third-party vendor (test plant)"
    description = "Tip/tilt LOS plant, cross-coupled commands, exact ZOH; status outputs"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.cmd_tip = 0.0
        self.cmd_tilt = 0.0
        self.coupling = 0.15
        self.cmd_limit = 1e5
        self.los_limit = 10.0
        self.status_code = 0
        self.overrange = False
        self._x = None
        self._h = None
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        for name, what in (("cmd_tip", "tip"), ("cmd_tilt", "tilt")):
            self.register_variable(Float64(name, causality=Fmi3Causality.input, start=0.0,
                                           variability=Fmi3Variability.continuous,
                                           description=f"actuator command, {what} axis"))
        for name, k in (("los_tip", 0), ("los_tilt", 1)):
            self.register_variable(Float64(name, causality=Fmi3Causality.output,
                                           variability=Fmi3Variability.continuous,
                                           getter=lambda k=k: self._los(k),
                                           description="line-of-sight error"))
        self.register_variable(Int32("status_code", causality=Fmi3Causality.output,
                                     variability=Fmi3Variability.discrete,
                                     description="0: ok, 1: a command beyond cmd_limit"))
        self.register_variable(Boolean("overrange", causality=Fmi3Causality.output,
                                       variability=Fmi3Variability.discrete,
                                       description="|los| above los_limit on an axis"))
        for name, start in (("coupling", 0.15), ("cmd_limit", 1e5), ("los_limit", 10.0)):
            self.register_variable(Float64(name, causality=Fmi3Causality.parameter,
                                           variability=Fmi3Variability.fixed, start=start))

    def _model(self):
        ax = [_axis(300.0), _axis(320.0)]
        n = [a[0].shape[0] for a in ax]
        N = sum(n)
        A = np.zeros((N, N))
        B = np.zeros((N, 2))
        C = np.zeros((2, N))
        D = np.zeros((2, 2))
        o = 0
        for k, (a, b, c, d) in enumerate(ax):
            A[o:o + n[k], o:o + n[k]] = a
            B[o:o + n[k], k] = b[:, 0]
            C[k, o:o + n[k]] = c[0]
            D[k, k] = d
            o += n[k]
        M = np.array([[1.0, self.coupling], [self.coupling, 1.0]])
        self._A, self._B, self._C, self._D = A, B @ M, C, D @ M
        self._x = np.zeros(N)

    def _u(self):
        return np.array([self.cmd_tip, self.cmd_tilt])

    def _los(self, k: int) -> float:
        if self._x is None:
            self._model()
        return float(self._C[k] @ self._x + self._D[k] @ self._u())

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._x is None:
            self._model()
        if step_size != self._h:
            n = self._A.shape[0]
            M = np.zeros((n + 2, n + 2))
            M[:n, :n], M[:n, n:] = self._A * step_size, self._B * step_size
            E = expm(M)
            self._Ad, self._Bd, self._h = E[:n, :n], E[:n, n:], step_size
        u = self._u()
        self._x = self._Ad @ self._x + self._Bd @ u
        self.status_code = int(np.any(np.abs(u) > self.cmd_limit))
        self.overrange = bool(abs(self._los(0)) > self.los_limit or abs(self._los(1)) > self.los_limit)
        return True
