"""The step executor: ``cosim/engine/step/c/exec.c`` compiled on demand and loaded through ctypes.

One foreign call runs a contiguous group of FMU operations (set inputs, get
outputs, doStep) of the compiled step plan (``cosim.engine.step.plan``) through the FMU
libraries' own function pointers, so a communication step costs one Python ->
C transition per group instead of one per FMI call.

The shared library is built with the project's one compile helper
(``cosim._cbuild``: the FMUs' compiler and flags, objects cached by content)
into ``fmus/_build/exec/exec-<hash>.so``; the hash covers the source, compiler
and flags, and every product is written to a temporary name and moved into place
with ``os.replace``, so concurrent runs never load a half-written file.
"""

from __future__ import annotations

import ctypes
import threading
from ctypes import POINTER, c_bool, c_double, c_int, c_size_t, c_void_p
from pathlib import Path

from cosim.engine.errors import SimulationError

SOURCE = Path(__file__).resolve().parent / "c" / "exec.c"
#: op kinds, as in exec.c (SETB3 / GETB3: fmi3SetBinary / fmi3GetBinary, with value sizes)
SET2, GET2, DO2, SET3, GET3, DO3, SETB3, GETB3 = range(8)
#: failure reasons in info[1], as in exec.c
FAIL_STATUS, FAIL_NONFINITE, FAIL_TERMINATE = range(3)
#: check_finite of a get of Float32 values (1: Float64), as in exec.c
FINITE_FLOAT32 = 2


class Op(ctypes.Structure):
    """One FMU operation (``op_t`` of exec.c)."""

    _fields_ = [
        ("kind", c_int),
        ("check_finite", c_int),
        ("fn", c_void_p),
        ("inst", c_void_p),
        ("vr", c_void_p),
        ("n", c_size_t),
        ("vals", POINTER(c_double)),
        ("out3", POINTER(c_bool)),
        ("last3", POINTER(c_double)),
        ("hop", c_double),
        ("nsub", c_int),
        ("nvr", c_size_t),
        ("sizes", POINTER(c_size_t)),
    ]


class Run(ctypes.Structure):
    """One contiguous group of ops (``run_t`` of exec.c), the executor's only argument."""

    _fields_ = [
        ("ops", POINTER(Op)),
        ("n", c_int),
        ("th", POINTER(c_double)),
        ("info", POINTER(c_int)),
    ]


_lock = threading.Lock()
_run_ops = None


def build_dir() -> Path:
    """Where the step executor and the native loop are compiled (``_cbuild.BUILD_DIR / "exec"``)."""
    from cosim import _cbuild

    return _cbuild.BUILD_DIR / "exec"


def library_path() -> Path:
    """Build the executor unless a current build exists; its path (``exec-<content hash>.so``)."""
    from cosim import _cbuild

    return _cbuild.shared_library("exec", [SOURCE], [SOURCE.parent], build_dir())


def load_built(name: str, source: Path, what: str) -> ctypes.CDLL:
    """``source`` built into ``<name>-<hash>.so`` next to the executor (unless current) and loaded.

    The native loop and the pacer load theirs so.

    Parameters
    ----------
    name : str
        The library's name (``loop``, ``pace``).
    source : Path
        The C file; its folder is on the include path.
    what : str
        The part in the error: a compiler failure is a SimulationError
        ("cosim's <what> (<file>) cannot be built: ...").

    Returns
    -------
    ctypes.CDLL
        The loaded library.
    """
    from cosim import _cbuild

    try:
        so = _cbuild.shared_library(name, [source], [source.parent], build_dir())
    except _cbuild.BuildError as exc:
        raise SimulationError(f"cosim's {what} ({source.name}) cannot be built: {exc}") from None
    return ctypes.CDLL(str(so))


def run_ops() -> ctypes._CFuncPtr:
    """``cosim_run_ops(const run_t* run) -> int`` (loaded once).

    Declared without ``argtypes``: called with a ``ctypes.pointer(Run)``, which ctypes passes
    unconverted (argument conversion would cost more than the call).
    """
    global _run_ops
    with _lock:
        if _run_ops is None:
            from cosim._cbuild import BuildError

            try:
                lib = ctypes.CDLL(str(library_path()))
            except BuildError as exc:
                msg = f"cosim's step executor ({SOURCE.name}) cannot be built: {exc}"
                raise SimulationError(msg) from None
            f = lib.cosim_run_ops
            f.restype = c_int
            _run_ops = f
    return _run_ops
