"""The coupled (MIMO) law in C (``controller/c/mimo_law.c``), loaded through ctypes.

One implementation of the coupled law of ``controller.mimo`` (derivation there), used by
``CoupledAdaptiveController``, by the AdaptiveController2x2 FMU and by the co-simulation's
native run loop.  Built from the building blocks the SISO law uses (``controller/c/law_blocks.h``)
by the project's one compile helper, with its flags (no FMA, no re-association: the results
depend on the source only).  All state lives in one float64 workspace ``ws`` whose offsets come
from ``ctrl2_layout`` in C; the signals are written into ``sig`` in place.  Each controller calls
the law with one pre-bound pointer argument (:class:`Ctrl2Struct`), t and y in its ``io`` field.
"""

from __future__ import annotations

import ctypes
import threading
from ctypes import POINTER, c_double, c_int64, c_void_p

import numpy as np

from cosim import _cbuild

from ._kernel import C_DIR

SOURCE = C_DIR / "mimo_law.c"

# scalar slots of ws (enum C2_* in mimo_law.h)
ND, H, ND_A, ND_B, PMIN, THMAX, ADAPT, ACTIVE = range(8)
U, U_NEXT, U_RAW, TAU0, UMAX = 8, 10, 12, 14, 16
FROZEN, AUTO_ON, FREEZE_PENDING, T_ON, T_FREEZE, K, MONITOR_EVERY, PENDING = range(18, 26)
PEND_BETA, COEF, V, CV, MU = 26, 28, 32, 36, 40
N_SCALARS = 48

SIGNAL_NAMES = (
    "u_x", "u_y", "z_x", "z_y", "eps_x", "eps_y", "m2", "theta_norm", "theta_norm_x", "theta_norm_y",
    "lambda_min_P", "saturated_x", "saturated_y", "y_x", "y_y", "yhat0_x", "yhat0_y", "phi_norm", "adapting",
)
(S_U, S_U1, S_Z, S_Z1, S_EPS, S_EPS1, S_M2, S_TH, S_THX, S_THY, S_LMIN, S_SAT, S_SAT1, S_Y, S_Y1, S_YH, S_YH1,
 S_PHI, S_AD) = range(len(SIGNAL_NAMES))

# integer slots of iw (enum I2_* in mimo_law.h)
I_N, I_N0, I_NE, I_NC, I_MODE = range(5)
I_EK, I_EI, I_CH, I_OFF = 5, 9, 13, 17
#: the arrays of ws, in the order of enum A2_*
ARRAYS = ("theta", "theta0", "x", "xs", "chi", "c", "gam", "F", "gc", "xic", "Phic", "Gamc", "xi0", "Phi0",
          "Gam0", "C0", "D0", "Q", "Q0", "phi", "g", "dth", "v", "t0", "s", "gp")
#: covariance storage: one packed triangle of order 4 (N + 1), or two of order 2 (N + 1) (common factor)
MODE_GENERAL, MODE_COMMON = 0, 1


class Ctrl2Struct(ctypes.Structure):
    """``ctrl2_t`` of mimo_law.h: the one argument of every entry point."""

    _fields_ = [
        ("ws", POINTER(c_double)),
        ("iw", POINTER(c_int64)),
        ("sig", POINTER(c_double)),
        ("work", POINTER(c_double)),
        ("io", c_double * 4),
    ]


_lock = threading.Lock()
_lib: ctypes.CDLL | None = None


def library_path():
    """The compiled coupled law (built unless a current build exists)."""
    return _cbuild.shared_library("mimo_law", [SOURCE], [C_DIR], _cbuild.BUILD_DIR / "lib")


def lib() -> ctypes.CDLL:
    """The loaded library, with argument and result types declared (loaded once per process)."""
    global _lib
    with _lock:
        if _lib is None:
            L = ctypes.CDLL(str(library_path()))
            L.ctrl2_layout.argtypes = [c_int64] * 5 + [POINTER(c_int64)]
            L.ctrl2_layout.restype = c_int64
            for name in ("ctrl2_reset", "ctrl2_flags", "ctrl2_output_p", "ctrl2_update_p", "ctrl2_flush",
                         "ctrl2_set_c"):
                getattr(L, name).restype = None
            L.ctrl2_lambda_min.restype = c_double
            _lib = L
    return _lib


def c_function_address(name: str) -> int:
    """Address of an entry point (for native callers such as the co-simulation's run loop)."""
    return ctypes.cast(getattr(lib(), name), c_void_p).value or 0


class Layout:
    """Offsets of the arrays in ws (from C) for n = N + 1, padded G0 order n0, ne nonzero entries,
    nc regressor chains and the covariance mode."""

    def __init__(self, n: int, n0: int, ne: int, nc: int, mode: int) -> None:
        self.n, self.n0, self.ne, self.nc, self.mode, self.npar = n, n0, ne, nc, mode, 4 * n
        self.iw = np.zeros(I_OFF + len(ARRAYS), dtype=np.int64)
        self.total = int(lib().ctrl2_layout(n, n0, ne, nc, mode, self.iw.ctypes.data_as(POINTER(c_int64))))
        ends = [int(o) for o in self.iw[I_OFF:]] + [self.total]
        self.offset = {name: ends[k] for k, name in enumerate(ARRAYS)}
        self.size = {name: ends[k + 1] - ends[k] for k, name in enumerate(ARRAYS)}

    def view(self, ws: np.ndarray, name: str) -> np.ndarray:
        """A named part of the workspace as a shaped view (no copy).

        Parameters
        ----------
        ws : numpy.ndarray
            The float64 workspace.
        name : str
            The part (``x``, ``chi``, ``phi``, ...).
        """
        o, k = self.offset[name], self.size[name]
        n, n0, ne, nc, p4 = self.n, self.n0, self.ne, self.nc, self.n + 4
        shape = {"x": (2, p4), "chi": (nc, 2, p4), "xs": (nc, 2, p4), "F": (nc, n, n0), "gc": (nc, n),
                 "xic": (nc, 2, n0), "Phic": (nc, n0, n0), "Gamc": (nc, n0), "xi0": (ne, n0),
                 "Phi0": (ne, n0, n0), "Gam0": (ne, n0), "C0": (ne, n0), "phi": (2, self.npar)}
        v = ws[o:o + k]
        return v.reshape(shape[name]) if name in shape else v


def bind(ws: np.ndarray, iw: np.ndarray, sig: np.ndarray, work: np.ndarray) -> ctypes._Pointer:
    """The pre-bound argument of the C entry points (the arrays must outlive it)."""
    s = Ctrl2Struct(ws.ctypes.data_as(POINTER(c_double)), iw.ctypes.data_as(POINTER(c_int64)),
                    sig.ctypes.data_as(POINTER(c_double)), work.ctypes.data_as(POINTER(c_double)))
    return ctypes.pointer(s)
