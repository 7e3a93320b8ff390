"""The controllers' per-step law in C (``controller/c/adaptive_law.c``), loaded through ctypes.

One implementation of eqs. (15)-(18) in discrete time, used by both
``AdaptiveController`` (adapts) and ``FixedController`` (does not), by the
AdaptiveController FMU and by the co-simulation's native run loop.  All state
lives in one float64 workspace ``ws`` (offsets from ``ctrl_layout`` in C, so the
layout is defined once); the signals are written into ``sig`` in place.

The library is compiled on first use with the project's one compile helper
(``cosim._cbuild``: same compiler and flags as the FMUs, -O2
-ffp-contract=off, named by a content hash), and each controller calls it with
one pre-bound pointer argument (:class:`CtrlStruct`), t and y passed in its
``io`` field: ctypes converts nothing per call.
"""

from __future__ import annotations

import ctypes
import threading
from ctypes import POINTER, c_double, c_int64, c_void_p
from pathlib import Path

import numpy as np

from cosim import _cbuild

C_DIR = Path(__file__).resolve().parent / "c"
SOURCE = C_DIR / "adaptive_law.c"

# scalar slots of ws (as enum CL_* in adaptive_law.h)
U, U_NEXT, U_RAW, ND, H, TAU0, D0, ND_A, ND_B, PMIN, SIGMA, THMAX, UMAX, ADAPT = range(14)
(ADAPTS, ACTIVE, FROZEN, AUTO_ON, FREEZE_PENDING, T_ON, T_FREEZE, K, MONITOR_EVERY, RESET_BELOW, RESETS,
 PENDING, PEND_BETA) = range(14, 27)
N_SCALARS = 32

# signal slots (order = controller signal_names; enum CS_* in adaptive_law.h)
SIGNAL_NAMES = (
    "u", "z", "eps", "m2", "theta_norm", "lambda_min_P", "saturated",
    "y", "yhat0", "phi_norm", "adapting",
)
S_U, S_Z, S_EPS, S_M2, S_TH, S_LMIN, S_SAT, S_Y, S_YH, S_PHI, S_AD = range(len(SIGNAL_NAMES))

#: the arrays of ws, in the order of enum CI_* after (n, n0)
ARRAYS = ("theta", "x", "chi", "xi0", "xi", "c", "gam", "F", "gc", "Phi0", "Gam0", "C0", "Q", "g", "t", "t0",
          "theta0", "Q0", "gp")


class CtrlStruct(ctypes.Structure):
    """``ctrl_t`` of adaptive_law.h: the one argument of every entry point."""

    _fields_ = [
        ("ws", POINTER(c_double)),
        ("iw", POINTER(c_int64)),
        ("sig", POINTER(c_double)),
        ("work", POINTER(c_double)),
        ("io", c_double * 2),
    ]


_lock = threading.Lock()
_lib: ctypes.CDLL | None = None


def library_path() -> Path:
    """The compiled law (built unless a current build exists)."""
    return _cbuild.shared_library("adaptive_law", [SOURCE], [C_DIR], _cbuild.BUILD_DIR / "lib")


def lib() -> ctypes.CDLL:
    """The loaded library, with argument and result types declared (loaded once per process)."""
    global _lib
    with _lock:
        if _lib is None:
            L = ctypes.CDLL(str(library_path()))
            L.ctrl_layout.argtypes = [c_int64, c_int64, POINTER(c_int64)]
            L.ctrl_layout.restype = c_int64
            for name in ("ctrl_reset", "ctrl_flags", "ctrl_update_p", "ctrl_flush", "ctrl_set_c"):
                getattr(L, name).restype = None
            for name in ("ctrl_output_p", "ctrl_lambda_min"):
                getattr(L, name).restype = c_double
            # argtypes stay undeclared on the per-step entry points: a ctypes.pointer passes unconverted
            _lib = L
    return _lib


def c_function_address(name: str) -> int:
    """Address of an entry point (for native callers such as the co-simulation's run loop)."""
    return ctypes.cast(getattr(lib(), name), c_void_p).value or 0


class Layout:
    """Offsets of the arrays packed in ws, for n = N + 1 parameters and n0 = order of G0 (from C)."""

    def __init__(self, n: int, n0: int) -> None:
        self.n, self.n0 = n, n0
        self.iw = np.zeros(2 + len(ARRAYS), dtype=np.int64)
        self.total = int(lib().ctrl_layout(n, n0, self.iw.ctypes.data_as(POINTER(c_int64))))
        ends = list(self.iw[2:]) + [self.total]
        self.offset = {name: int(self.iw[2 + k]) for k, name in enumerate(ARRAYS)}
        self.size = {name: int(ends[k + 1] - ends[k]) for k, name in enumerate(ARRAYS)}

    def view(self, ws: np.ndarray, name: str) -> np.ndarray:
        o, k = self.offset[name], self.size[name]
        v = ws[o:o + k]
        if name == "F":
            return v.reshape(self.n, self.n0)
        if name == "Phi0":
            return v.reshape(self.n0, self.n0)
        return v


def bind(ws: np.ndarray, iw: np.ndarray, sig: np.ndarray, work: np.ndarray) -> ctypes._Pointer:
    """The pre-bound argument of the C entry points (the arrays must outlive it)."""
    s = CtrlStruct(ws.ctypes.data_as(POINTER(c_double)), iw.ctypes.data_as(POINTER(c_int64)),
                   sig.ctypes.data_as(POINTER(c_double)), work.ctypes.data_as(POINTER(c_double)))
    return ctypes.pointer(s)


def pack_lower(S: np.ndarray) -> np.ndarray:
    """Lower triangle of a symmetric matrix, row by row (the storage of Q)."""
    return S[np.tril_indices(S.shape[0])]


def unpack_lower(q: np.ndarray, n: int) -> np.ndarray:
    S = np.zeros((n, n))
    S[np.tril_indices(n)] = q
    return S + np.tril(S, -1).T
