"""The native run loop: the compiled step plan executed in C, many communication steps per call.

:class:`NativePlan` takes the step plan of :class:`cosim.engine.step.plan.Plan` -- its generated lines,
in their order -- and translates each line into one instruction of ``cosim/engine/step/c/loop.c``:
the FMUs' executor runs (the same ``run_t`` structures the Python plan calls), the connections'
``factor * x + offset``, the Sum/Gain/Delay blocks, the controllers' C law (blocks offering
``native_scalar()``), the recording into the recorder's mapped buffer and the one-step delays.
One foreign call then runs all steps up to the next event, recorder flush or progress tick
(the run loop of ``cosim.engine.run`` decides, exactly as for the Python plan), so results are
bit-identical to the Python plan's: same operations, same order, same C functions.

A system is native when every line translates: Co-Simulation FMUs (Real variables), the built-in
blocks, and blocks with a native form.  Anything else (Model-Exchange FMUs, Python user blocks, a
line the translator does not know, ``set`` events on blocks) keeps the Python plan;
:func:`make_plan` chooses (``[run] engine = "native" | "python"``, default: native where possible).

Errors are the Python plan's: a failing executor run is reported by the same
``Plan._failed`` (same messages); the rows and the step reached are attached to the exception
as the Python loop does.  While native code runs, the index of the component being called is
kept in a shared map of ``signals.where`` in the run folder, so a crash still names its component
(read by ``cosim.engine.output.runfolder.native_component`` when a dead run is recovered).
"""

from __future__ import annotations

import ctypes
import mmap
import os
import re
import threading
from ctypes import POINTER, c_double, c_int32, c_int64, c_void_p
from pathlib import Path
from typing import Any

from cosim import _cbuild
from cosim.engine.errors import SimulationError, UserError
from cosim.engine.fmi.fmu import FMUComponent
from cosim.engine.model.blocks import Delay, Gain, Sum
from cosim.engine.model.system import System
from cosim.engine.output.recorder import Recorder
from cosim.engine.output.runfolder import WHERE_SUFFIX, native_component  # noqa: F401 - the reader of signals.where
from cosim.engine.step import native
from cosim.engine.step.blockcheck import guard
from cosim.engine.step.plan import Plan

SOURCE = Path(__file__).resolve().parent / "c" / "loop.c"
ENGINES = ("native", "python")

I_MOVE, I_REC, I_REC_T, I_RINC, I_EXEC, I_COUT, I_CUPD, I_SUM, I_GAIN, I_NOP, I_IF_N = range(11)
HAS_FACTOR, HAS_OFFSET, IS_CONST = 1, 2, 4


class NotNative(Exception):
    """The system has a part without a native form (the reason is the message)."""


class Ins(ctypes.Structure):
    """``ins_t`` of loop.c."""

    _fields_ = [
        ("kind", c_int32), ("comp", c_int32), ("a", c_int32), ("flags", c_int32),
        ("f", c_double), ("o", c_double),
        ("dst", POINTER(c_double)), ("src", POINTER(c_double)),
        ("p", c_void_p), ("q", c_void_p),
    ]


class Loop(ctypes.Structure):
    """``loop_t`` of loop.c: the one argument of both entry points."""

    _fields_ = [
        ("part", POINTER(Ins) * 4), ("count", c_int32 * 4),
        ("t0", c_double), ("h", c_double), ("k", c_int64),
        ("th", POINTER(c_double)),
        ("n0", c_int64), ("n1", c_int64), ("r", c_int64), ("n", c_int64),
        ("fail_k", c_int32), ("fail_j", c_int32),
        ("where", POINTER(c_int64)),
    ]


_lock = threading.Lock()
_lib: ctypes.CDLL | None = None


def library() -> ctypes.CDLL:
    """loop.c, built with the project's compile helper next to the step executor (loaded once)."""
    global _lib
    with _lock:
        if _lib is None:
            try:
                so = _cbuild.shared_library("loop", [SOURCE], [SOURCE.parent], native.build_dir())
            except _cbuild.BuildError as exc:
                msg = f"cosim's native run loop ({SOURCE.name}) cannot be built: {exc}"
                raise SimulationError(msg) from None
            lib = ctypes.CDLL(str(so))
            lib.cosim_native_steps.restype = ctypes.c_int
            lib.cosim_native_final.restype = ctypes.c_int
            _lib = lib
    return _lib


# --- translating the Python plan's lines -------------------------------------------------------------
_NUM = r"[-+0-9.eEinfa]+"
_EXPR = re.compile(rf"^(?:(?P<f>{_NUM}) \* )?bus\[(?P<k>\d+)\](?: \+ (?P<o>{_NUM}))?$")
_SET_BUF = re.compile(r"^(?P<buf>ui\d+_\w+|bu\d+)\[(?P<j>\d+)\] = (?P<e>.+)$")
_EXEC = re.compile(r"^if \(s := do(?P<c>\d+)\(run(?P<k>\d+)\)\) >= 0: failed_\((?P=k), s, t\)$")
_COUT = re.compile(r"^bus\[(?P<a>\d+)\] = cout(?P<i>\d+)\(t\)$")
_CUPD = re.compile(r"^cupd(?P<i>\d+)\(t, (?P<e>.+)\)$")
_BOUT = re.compile(r"^r_ = bout(?P<i>\d+)\(t, bu(?P=i)\)$")
_RGET = re.compile(r"^bus\[(?P<a>\d+)\] = r_\[(?P<m>\d+)\]$")
_BUPD = re.compile(r"^bupd(?P<i>\d+)\(t, bu(?P=i)\)$")
_REC_T = re.compile(r"^rec\[r\] = t$")
_REC = re.compile(r"^rec\[(?P<off>\d+) \+ r\] = (?P<e>.+)$")
_SIG = re.compile(r"^sig(?P<i>\d+)\[(?P<m>\d+)\]$")
_MOVE_BUS = re.compile(r"^bus\[(?P<a>\d+)\] = bus\[(?P<b>\d+)\]$")


def _addr(arr: Any, index: int = 0) -> Any:
    """A POINTER(c_double) to element ``index`` of a ctypes double array."""
    return ctypes.cast(ctypes.addressof(arr) + 8 * index, POINTER(c_double))


class NativePlan:
    """A :class:`Plan` run by loop.c: ``run_steps(n0, n1, r) -> r`` and ``final_point(n, r) -> r``
    (set by :meth:`bind`, with the Python plan's block checks around them).

    Raises :class:`NotNative` (with the reason) if a line of the plan has no native form.
    """

    engine = "native"

    def __init__(self, system: System, recorder: Recorder) -> None:
        for ev in system.scenario.data.get("events", []):
            if ev["action"] == "set":
                target = ev["target"].split(".")[0]
                c = system.components.get(target)
                # an FMU is set through FMI, a native-form controller in its C workspace; a block's
                # attribute would not reach the C copy of its parameters
                if not (isinstance(c, FMUComponent) or hasattr(c, "native_scalar")):
                    raise NotNative(f"a set event targets the block {target!r}")
        self.py = Plan(system, recorder)
        self.system, self.names = system, self.py.names
        self.source = ""   # no generated Python lines run: crash attribution goes through signals.where
        self.recorder = recorder
        self._blocks: dict[int, Any] = {}
        for i, cname in enumerate(self.names):
            c = system.components[cname]
            if isinstance(c, FMUComponent):
                if c.kind == "me":
                    raise NotNative(f"component {cname!r} is a Model-Exchange FMU")
            elif hasattr(c, "native_scalar"):
                pass
            elif type(c) in (Sum, Gain, Delay):
                self._blocks[i] = c
            else:
                raise NotNative(f"component {cname!r} ({type(c).__name__}) has no native form")
        self._parts = [self.py.body, self.py.rec, self.py.delays, self.py.steps]
        self._plan_lines(check_only=True)

    # --- building ------------------------------------------------------------------------
    def _value(self, ins: Ins, expr: str) -> None:
        """Set ins.src/f/o/flags from a value expression of the plan."""
        m = _EXPR.match(expr)
        if m:
            ins.src = _addr(self.py.bus, int(m["k"]))
            if m["f"] is not None:
                ins.flags |= HAS_FACTOR
                ins.f = float(m["f"])
            if m["o"] is not None:
                ins.flags |= HAS_OFFSET
                ins.o = float(m["o"])
            return
        s = _SIG.match(expr)
        if s:
            sig = self.py.ns[f"sig{s['i']}"]
            ins.src = _addr(sig, int(s["m"]))
            return
        try:
            ins.o = float(expr)
        except ValueError:
            raise NotNative(f"value {expr!r} of the step plan") from None
        ins.flags |= IS_CONST

    def _translate(self, line: str, check_only: bool) -> Ins:
        ns, x = self.py.ns, Ins()
        x.comp = -1
        if m := _EXEC.match(line):
            x.kind, x.a, x.comp = I_EXEC, int(m["k"]), int(m["c"])
            if not check_only:
                x.p = ctypes.cast(ns[f"run{m['k']}"], c_void_p)
                x.q = ctypes.cast(native.run_ops(), c_void_p)
        elif m := _SET_BUF.match(line):
            x.kind = I_MOVE
            if not check_only:
                buf = ns[m["buf"]] if m["buf"].startswith("ui") else self._bu[int(m["buf"][2:])]
                x.dst = _addr(buf, int(m["j"]))
                self._value(x, m["e"])
            elif not _EXPR.match(m["e"]) and m["e"] != "0.0":
                raise NotNative(f"input expression {m['e']!r}")
        elif m := _COUT.match(line):
            x.kind, x.comp = I_COUT, int(m["i"])
            if not check_only:
                out, _, handle = self._native_scalar(int(m["i"]))
                x.dst, x.p, x.q = _addr(self.py.bus, int(m["a"])), out, handle
        elif m := _CUPD.match(line):
            x.kind, x.comp = I_CUPD, int(m["i"])
            if not check_only:
                _, upd, handle = self._native_scalar(int(m["i"]))
                x.p, x.q = upd, handle
                self._value(x, m["e"])
        elif m := _BOUT.match(line):
            i = int(m["i"])
            b = self._blocks[i]
            if not check_only:
                x.dst = _addr(self._r, 0)
                if isinstance(b, Sum):
                    x.kind, x.a = I_SUM, len(b.signs)
                    x.src, x.p = _addr(self._bu[i], 0), ctypes.addressof(self._signs[i])
                elif isinstance(b, Gain):
                    x.kind, x.f, x.src = I_GAIN, b.k, _addr(self._bu[i], 0)
                else:  # Delay: its output is its state
                    x.kind, x.src = I_MOVE, _addr(self._state[i], 0)
        elif m := _RGET.match(line):
            x.kind = I_MOVE
            if not check_only:
                x.dst, x.src = _addr(self.py.bus, int(m["a"])), _addr(self._r, int(m["m"]))
        elif m := _BUPD.match(line):
            i = int(m["i"])
            x.kind = I_NOP
            if isinstance(self._blocks[i], Delay):
                x.kind = I_MOVE
                if not check_only:
                    x.dst, x.src = _addr(self._state[i], 0), _addr(self._bu[i], 0)
        elif _REC_T.match(line):
            x.kind = I_REC_T
            if not check_only:
                x.dst = _addr(self.recorder.buf, 0)
        elif m := _REC.match(line):
            x.kind = I_REC
            if not check_only:
                x.dst = _addr(self.recorder.buf, int(m["off"]))
                self._value(x, m["e"])
            elif not (_EXPR.match(m["e"]) or _SIG.match(m["e"]) or m["e"] == "0.0"):
                raise NotNative(f"recorded expression {m['e']!r}")
        elif line == "if n:":  # the Jacobi exchange (cosim.engine.step.plan): its block skipped at step 0
            x.kind = I_IF_N
        elif line == "r += 1":
            x.kind = I_RINC
        elif m := _MOVE_BUS.match(line):
            x.kind = I_MOVE
            if not check_only:
                x.dst, x.src = _addr(self.py.bus, int(m["a"])), _addr(self.py.bus, int(m["b"]))
        else:
            raise NotNative(f"step-plan line {line.strip()!r}")
        return x

    def _native_scalar(self, i: int) -> tuple[int, int, int]:
        c = self.system.components[self.names[i]]
        out, upd, handle = c.native_scalar()
        return out, upd, handle

    def _plan_lines(self, check_only: bool) -> list[ctypes.Array]:
        arrays = []
        for lines in self._parts:
            ins: list[Ins] = []
            cond: Ins | None = None  # the "if n:" whose block is being read (a: its length)
            for line in lines:
                if cond is not None and line.startswith("    "):
                    if not _MOVE_BUS.match(line[4:]):
                        raise NotNative(f"step-plan line {line.strip()!r}")
                    cond.a += 1
                    ins.append(self._translate(line[4:], check_only))
                    continue
                ins.append(self._translate(line, check_only))
                cond = ins[-1] if ins[-1].kind == I_IF_N else None
            arrays.append((Ins * max(1, len(ins)))(*ins))
        return arrays

    def bind(self) -> None:
        """Bind the Python plan (FMU handles, executor runs), then the native instructions."""
        self.py.bind()
        self._r = (c_double * 8)()
        self._bu = {i: (c_double * max(1, len(b.inputs)))() for i, b in self._blocks.items()}
        self._signs = {i: (c_double * len(b.signs))(*b.signs) for i, b in self._blocks.items()
                       if isinstance(b, Sum)}
        self._state = {i: (c_double * 1)(b.state) for i, b in self._blocks.items() if isinstance(b, Delay)}
        self._arrays = self._plan_lines(check_only=False)
        self._where_map, self._where = self._open_where()
        L = Loop()
        for j, arr in enumerate(self._arrays):
            L.part[j] = ctypes.cast(arr, POINTER(Ins))
            L.count[j] = len(self._parts[j])
        L.t0, L.h, L.k = self.py.t0, self.py.h, self.py.k
        L.th = _addr(self.py.ns["th_"], 0)
        L.where = ctypes.cast(self._where, POINTER(c_int64))
        self._loop = L
        self._ptr = ctypes.pointer(L)
        lib = library()
        self._steps, self._final = lib.cosim_native_steps, lib.cosim_native_final
        # the Python plan's block checks around the loop (first step checked in Python, NaN/inf per
        # chunk, failures blamed on the block that produced a non-finite value): same semantics
        self.run_steps, self.final_point = guard(self.py, self._native_steps, self._native_final)

    def _open_where(self) -> tuple[mmap.mmap, Any]:
        """signals.where: an int64 (the component being called, -1 none) and the component names."""
        path = self.recorder.path.with_suffix(WHERE_SUFFIX)
        names = "\n".join(self.names).encode()
        with open(path, "wb") as f:
            f.write((-1).to_bytes(8, "little", signed=True) + names)
        fd = os.open(path, os.O_RDWR)
        try:
            m = mmap.mmap(fd, 8)   # MAP_SHARED: what native code writes survives the process
        finally:
            os.close(fd)
        self.where_path = path
        return m, ctypes.addressof(c_int64.from_buffer(m))

    def close(self) -> None:
        """The run ended normally: remove signals.where."""
        path = getattr(self, "where_path", None)
        if path is not None:
            path.unlink(missing_ok=True)

    # --- running -------------------------------------------------------------------------
    def _call(self, fn: Any, n0: int, n1: int, r: int) -> int:
        L = self._loop
        L.n0, L.n1, L.r, L.n = n0, n1, r, n0
        for i, b in self._blocks.items():   # a step the guard ran in Python may have moved a Delay
            if isinstance(b, Delay):
                self._state[i][0] = b.state
        try:
            failed = fn(self._ptr)
        except BaseException as exc:   # an interrupt delivered as the call returns
            exc.cosim_rows, exc.cosim_step = L.r, L.n
            raise
        for i, b in self._blocks.items():   # keep the Python blocks' state current (events, reads)
            if isinstance(b, Delay):
                b.state = self._state[i][0]
        if failed:
            t = self.py.t0 + L.n * self.py.h
            try:
                self.py._failed(L.fail_k, L.fail_j, t)
            except BaseException as exc:
                exc.cosim_rows, exc.cosim_step = L.r, L.n
                raise
        return L.r

    def _native_steps(self, n0: int, n1: int, r: int) -> int:
        return self._call(self._steps, n0, n1, r)

    def _native_final(self, n: int, r: int) -> int:
        return self._call(self._final, n, n, r)


def requested_engine(system: System) -> str | None:
    """``[run] engine`` of the scenario (None: not given), checked."""
    value = system.scenario.run.get("engine")
    if value is not None and value not in ENGINES:
        raise UserError(f"{system.scenario.source}: [run] key 'engine': must be one of "
                        f"{', '.join(map(repr, ENGINES))}, got {value!r}.")
    return value


def make_plan(system: System, recorder: Recorder) -> tuple[Plan | NativePlan, str]:
    """The plan to run: native where possible, Python if ``[run] engine = "python"``; and why not native
    (recorded in run.json as ``engine_note``)."""
    engine = requested_engine(system)
    if engine == "python":
        return Plan(system, recorder), "[run] engine = \"python\""
    try:
        return NativePlan(system, recorder), ""
    except NotNative as exc:
        # also when native was asked for: the run is the same, only slower; run.json says why
        asked = "[run] engine = \"native\" asked for, but " if engine == "native" else ""
        return Plan(system, recorder), f"{asked}{exc}"


