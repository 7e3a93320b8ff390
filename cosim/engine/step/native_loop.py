"""The native run loop: the step plan executed in C, many communication steps per call.

:class:`NativePlan` takes the typed instructions of :class:`cosim.engine.step.plan.Plan`
(``Plan.program``, ``cosim.engine.step.instructions``), in their order, and lowers each into
instructions of ``cosim/engine/step/c/loop.c`` by its type (no text in between): the FMUs' executor
runs (the same ``run_t`` structures the Python plan calls), the connections' ``factor * x +
offset``, the Sum/Gain/Delay blocks, blocks with a native form (``native_scalar()``: the
controllers' C law; ``native_block()``: a vector block, :func:`native_form`), the recording into the
recorder's mapped buffer and the one-step delays.
One foreign call then runs all steps up to the next event, recorder flush or progress tick
(the run loop of ``cosim.engine.run`` decides, exactly as for the Python plan), so results are
bit-identical to the Python plan's: same operations, same order, same C functions.

A system is native when every instruction has a native form: Co-Simulation FMUs (Float64 values),
the built-in blocks, and blocks with a native form.  Anything else (Model-Exchange FMUs, Python user
blocks, type conversions, components with their own step, ``set`` events on built-in blocks)
raises :class:`NotNative` with the reason and keeps the Python plan; :func:`make_plan` chooses
(``[run] engine = "native" | "python"``, default: native where possible) and run.json's
``engine_note`` says why.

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
import threading
from ctypes import POINTER, c_double, c_int32, c_int64, c_void_p
from pathlib import Path
from typing import Any

from cosim.engine.errors import SimulationError, UserError
from cosim.engine.fmi.fmu import FMUComponent
from cosim.engine.model.blocks import Delay, Gain, Sum
from cosim.engine.model.system import System
from cosim.engine.output.recorder import Recorder
from cosim.engine.output.runfolder import WHERE_SUFFIX, native_component  # noqa: F401 - the reader of signals.where
from cosim.engine.step import native
from cosim.engine.step.blockcheck import guard
from cosim.engine.step.instructions import (
    Backend,
    BinaryCopy,
    BinaryFill,
    BlockIn,
    BlockOut,
    BlockUpdate,
    Buf,
    Bus,
    Const,
    Every,
    Exchange,
    Exec,
    Instruction,
    MeCall,
    Move,
    Operand,
    Pace,
    Record,
    RecordTime,
    RowDone,
    ScalarOut,
    ScalarUpdate,
    Sig,
    Value,
)
from cosim.engine.step.plan import Plan

SOURCE = Path(__file__).resolve().parent / "c" / "loop.c"
ENGINES = ("native", "python")

(I_MOVE, I_REC, I_REC_T, I_RINC, I_EXEC, I_COUT, I_CUPD, I_SUM, I_GAIN, I_NOP, I_IF_N,
 I_VOUT, I_VUPD, I_PACE) = range(14)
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
            lib = native.load_built("loop", SOURCE, "native run loop")
            lib.cosim_native_steps.restype = ctypes.c_int
            lib.cosim_native_final.restype = ctypes.c_int
            _lib = lib
    return _lib


def _addr(arr: Any, index: int = 0) -> Any:
    """A POINTER(c_double) to element ``index`` of a ctypes double array."""
    return ctypes.cast(ctypes.addressof(arr) + 8 * index, POINTER(c_double))


def native_form(block: Any) -> str:
    """How the C loop runs ``block``: ``"sum"``, ``"gain"``, ``"delay"``, ``"scalar"``, ``"vector"``.

    The capabilities (documented in ``cosim.engine.model.blocks``): the built-in Sum, Gain and Delay; a
    block offering ``native_scalar()`` (one input, one output) or ``native_block()``.  Raises
    :class:`NotNative` with the reason for any other block.

    Parameters
    ----------
    block : object
        A block component (an instance of a ``[components.<name>] block`` class).
    """
    name = type(block).__name__
    if type(block) in _BUILTIN:
        return _BUILTIN[type(block)]
    if callable(getattr(block, "native_block", None)):
        return "vector"
    if callable(getattr(block, "native_scalar", None)):
        n_in, n_out = len(tuple(block.inputs)), len(tuple(block.outputs))
        if (n_in, n_out) != (1, 1):
            raise NotNative(f"{name}.native_scalar() needs one input and one output, the block has "
                            f"{n_in} and {n_out}: use native_block() (cosim.engine.model.blocks)")
        return "scalar"
    raise NotNative(f"{name} has no native form")


_BUILTIN = {Sum: "sum", Gain: "gain", Delay: "delay"}


class NativePlan:
    """The step plan's instructions run by loop.c (a :class:`cosim.engine.step.instructions.Backend`).

    ``run_steps(n0, n1, r) -> r`` and ``final_point(n, r) -> r`` are set by :meth:`bind`, with the
    Python plan's block checks around them.  Raises :class:`NotNative` (with the reason) if an
    instruction or a component has no native form.
    """

    engine = "native"

    def __init__(self, system: System, recorder: Recorder) -> None:
        self.py = Plan(system, recorder)
        self.system, self.names = system, self.py.names
        self.pacer = self.py.pacer
        self.owners: dict[int, Any] = {}   # no generated Python lines run: crashes are named by signals.where
        self.recorder = recorder
        self._blocks: dict[int, Any] = {}
        self._form: dict[int, str] = {}
        for i, cname in enumerate(self.names):
            c = system.components[cname]
            if isinstance(c, FMUComponent):
                if c.kind == "me":
                    raise NotNative(f"component {cname!r} is a Model-Exchange FMU")
                continue
            try:
                self._form[i] = native_form(c)
            except NotNative as exc:
                raise NotNative(f"component {cname!r}: {exc}") from None
            self._blocks[i] = c
        for ev in system.scenario.data.get("events", []):
            if ev["action"] == "set":
                target = ev["target"].split(".")[0]
                i = self.names.index(target) if target in self.names else -1
                # an FMU is set through FMI, a native-form block in its C workspace; the attribute of
                # a built-in block would not reach the C copy of its parameters
                if i >= 0 and self._form.get(i) in ("sum", "gain", "delay"):
                    raise NotNative(f"a set event targets the block {target!r}")
        self._bound = False
        self.where_path: Path | None = None
        self._parts = [self._lower_all(part) for part in self.py.program.parts()]

    # --- lowering: one ins_t per instruction ---------------------------------------------
    def _lower_all(self, part: list[Instruction]) -> list[Ins]:
        out: list[Ins] = []
        for ins in part:
            out += self._lower(ins)
        return out

    def _lower(self, ins: Instruction) -> list[Ins]:
        """The ``ins_t`` of one instruction (addresses only once bound); NotNative if it has none."""
        low = _LOWER.get(type(ins))
        if low is None:
            raise NotNative(_WHY_NOT.get(type(ins), f"step-plan instruction {type(ins).__name__}"))
        return low(self, ins)

    def _new(self, kind: int, comp: int = -1) -> Ins:
        x = Ins()
        x.kind, x.comp = kind, comp
        return x

    def _double(self, name: str) -> Any:
        buf = self.py.ns[name]
        if not (isinstance(buf, ctypes.Array) and buf._type_ is c_double):
            what = getattr(buf, "_type_", type(buf)).__name__
            raise NotNative(f"buffer {name!r} of the step plan holds {what}")
        return buf

    def _where(self, op: Operand) -> Any:
        """The address of an operand (NULL before bind)."""
        if isinstance(op, Bus):
            return _addr(self.py.bus, op.k)
        if isinstance(op, BlockIn):
            return _addr(self._bu[op.comp], op.j) if self._bound else None
        if isinstance(op, Buf):
            return _addr(self._double(op.name), op.j)
        if isinstance(op, Sig):
            return _addr(self.py.ns[f"sig{op.comp}"], op.m)
        raise NotNative(f"operand {op!r}")

    def _value(self, x: Ins, v: Value) -> Ins:
        """x.src / f / o / flags from a value: factor * x + offset, or a constant."""
        if v.to_float or v.cast is not None:
            raise NotNative("a connection converts between FMI types")
        if isinstance(v.src, Const):
            x.flags |= IS_CONST
            x.o = v.factor * v.src.x + v.offset
            return x
        x.src = self._where(v.src)
        if v.factor != 1.0:
            x.flags |= HAS_FACTOR
            x.f = v.factor
        if v.offset != 0.0:
            x.flags |= HAS_OFFSET
            x.o = v.offset
        return x

    def _move(self, ins: Move) -> list[Ins]:
        x = self._new(I_MOVE)
        x.dst = self._where(ins.dst)
        return [self._value(x, ins.value)]

    def _exec(self, ins: Exec) -> list[Ins]:
        if ins.via != "do":
            raise NotNative(f"component {self.names[ins.component]!r} is a Model-Exchange FMU")
        x = self._new(I_EXEC, ins.component)
        x.a = ins.run
        if self._bound:
            x.p = ctypes.cast(self.py.ns[f"run{ins.run}"], c_void_p)
            x.q = ctypes.cast(native.run_ops(), c_void_p)
        return [x]

    def _fns(self, i: int) -> tuple[int | None, int | None, int | None]:
        """(output function, update function, handle) of block i's native form (None before bind)."""
        if not self._bound:
            return None, None, None
        return self._native[i][:3]

    def _scalar_out(self, ins: ScalarOut) -> list[Ins]:
        self._need(ins.block, "scalar")
        x = self._new(I_COUT, ins.block)
        x.dst = _addr(self.py.bus, ins.slot)
        x.p, _, x.q = self._fns(ins.block)
        return [x]

    def _scalar_update(self, ins: ScalarUpdate) -> list[Ins]:
        self._need(ins.block, "scalar")
        x = self._new(I_CUPD, ins.block)
        _, x.p, x.q = self._fns(ins.block)
        return [self._value(x, ins.value)]

    def _need(self, i: int, form: str) -> None:
        if self._form.get(i) != form:
            c = self.system.components[self.names[i]]
            raise NotNative(f"component {self.names[i]!r} ({type(c).__name__}) has no native form")

    def _block_out(self, ins: BlockOut) -> list[Ins]:
        i, form = ins.block, self._form[ins.block]
        b = self._blocks[i]
        y = _addr(self._y[i], 0) if self._bound else None
        u = _addr(self._bu[i], 0) if self._bound else None
        if form == "sum":
            x = self._new(I_SUM)
            x.a, x.dst, x.src = len(b.signs), y, u
            x.p = ctypes.addressof(self._signs[i]) if self._bound else None
        elif form == "gain":
            x = self._new(I_GAIN)
            x.f, x.dst, x.src = b.k, y, u
        elif form == "delay":  # its output is its state
            x = self._new(I_MOVE)
            x.dst, x.src = y, (_addr(self._state[i], 0) if self._bound else None)
        elif form == "scalar":
            x = self._new(I_COUT, i)
            x.dst = y
            x.p, _, x.q = self._fns(i)
        else:
            x = self._new(I_VOUT, i)
            x.dst = y
            x.p, _, x.q = self._fns(i)
        out = [x]
        for k, m in ins.outs:
            mv = self._new(I_MOVE)
            mv.dst = _addr(self.py.bus, k)
            mv.src = _addr(self._y[i], m) if self._bound else None
            out.append(mv)
        return out

    def _block_update(self, ins: BlockUpdate) -> list[Ins]:
        i, form = ins.block, self._form[ins.block]
        u = _addr(self._bu[i], 0) if self._bound else None
        if form == "delay":
            x = self._new(I_MOVE)
            x.dst, x.src = (_addr(self._state[i], 0) if self._bound else None), u
        elif form == "scalar":
            x = self._new(I_CUPD, i)
            _, x.p, x.q = self._fns(i)
            x.src = u
        elif form == "vector":
            x = self._new(I_VUPD, i)
            _, x.p, x.q = self._fns(i)
            x.src = u
        else:  # Sum, Gain: no state
            return []
        return [x]

    def _exchange(self, ins: Exchange) -> list[Ins]:
        x = self._new(I_IF_N)
        body = [y for m in ins.moves for y in self._move(m)]
        x.a = len(body)
        return [x, *body]

    def _record_time(self, ins: RecordTime) -> list[Ins]:
        x = self._new(I_REC_T)
        x.dst = _addr(self.recorder.buf, 0)
        return [x]

    def _record(self, ins: Record) -> list[Ins]:
        if ins.store != "f":
            raise NotNative(f"recorded column {self.system.records[ins.column - 1][0]!r} is not a float")
        x = self._new(I_REC)
        x.dst = _addr(self.recorder.buf, ins.offset)
        return [self._value(x, ins.value)]

    def _row_done(self, ins: RowDone) -> list[Ins]:
        return [self._new(I_RINC)]

    def _pace(self, ins: Pace) -> list[Ins]:
        x = self._new(I_PACE)   # cosim_pace(state, n) of c/pace.c through its address (Python: ctypes)
        x.p = ctypes.cast(self.pacer.ptr, c_void_p)
        x.q = self.pacer.address
        return [x]

    def bind(self) -> None:
        """Bind the Python plan (FMU handles, executor runs), then lower the instructions with addresses."""
        self.py.bind()
        blocks = self._blocks
        self._bu = {i: (c_double * max(1, len(b.inputs)))() for i, b in blocks.items()}
        self._y = {i: (c_double * max(1, len(b.outputs)))() for i, b in blocks.items()}
        self._signs = {i: (c_double * len(b.signs))(*b.signs) for i, b in blocks.items()
                       if self._form[i] == "sum"}
        self._state = {i: (c_double * 1)(b.state) for i, b in blocks.items() if self._form[i] == "delay"}
        self._delays = [(i, b) for i, b in blocks.items() if self._form[i] == "delay"]
        self._native: dict[int, tuple[int, int, int]] = {}
        for i, b in blocks.items():
            if self._form[i] == "scalar":
                self._native[i] = tuple(b.native_scalar())
            elif self._form[i] == "vector":
                self._native[i] = _vector_form(self.names[i], b)
        self._bound = True
        parts = [self._lower_all(part) for part in self.py.program.parts()]
        self._arrays = [(Ins * max(1, len(p)))(*p) for p in parts]
        self._where_map, where = self._open_where()
        L = Loop()
        for j, arr in enumerate(self._arrays):
            L.part[j] = ctypes.cast(arr, POINTER(Ins))
            L.count[j] = len(parts[j])
        L.t0, L.h, L.k = self.py.t0, self.py.h, self.py.k
        L.th = _addr(self.py.ns["th_"], 0)
        L.where = ctypes.cast(where, POINTER(c_int64))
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
        if self.where_path is not None:
            self.where_path.unlink(missing_ok=True)

    # --- running -------------------------------------------------------------------------
    def _call(self, fn: Any, n0: int, n1: int, r: int) -> int:
        L = self._loop
        L.n0, L.n1, L.r, L.n = n0, n1, r, n0
        for i, b in self._delays:   # a step the guard ran in Python may have moved a Delay
            self._state[i][0] = b.state
        try:
            failed = fn(self._ptr)
        except BaseException as exc:   # an interrupt delivered as the call returns
            exc.cosim_rows, exc.cosim_step = L.r, L.n
            raise
        for i, b in self._delays:   # keep the Python blocks' state current (events, reads)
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


def _vector_form(cname: str, block: Any) -> tuple[int, int, int]:
    """(output function, update function, handle) of a block's ``native_block()``, its sizes checked."""
    got = tuple(block.native_block())
    if len(got) != 5:
        raise SimulationError(f"component {cname!r}: {type(block).__name__}.native_block() must return "
                              f"(output_fn, update_fn, handle, n_in, n_out), got {len(got)} values")
    out, upd, handle, n_in, n_out = got
    if (n_in, n_out) != (len(block.inputs), len(block.outputs)) or not (out and upd):
        raise SimulationError(f"component {cname!r}: {type(block).__name__}.native_block() says "
                              f"{n_in} inputs and {n_out} outputs (functions {out}, {upd}); the block has "
                              f"{len(block.inputs)} and {len(block.outputs)}")
    return out, upd, handle


#: the lowering of each instruction type (an instruction type not here has no native form)
_LOWER = {
    Move: NativePlan._move, Exec: NativePlan._exec, ScalarOut: NativePlan._scalar_out,
    ScalarUpdate: NativePlan._scalar_update, BlockOut: NativePlan._block_out,
    BlockUpdate: NativePlan._block_update, Exchange: NativePlan._exchange,
    RecordTime: NativePlan._record_time, Record: NativePlan._record, RowDone: NativePlan._row_done,
    Pace: NativePlan._pace,
}
#: why the instructions without a native form have none
_WHY_NOT = {
    MeCall: "a Model-Exchange FMU is integrated in Python",
    Every: "a component steps at its own multiple of the communication step",
    BinaryFill: "Binary ports", BinaryCopy: "Binary ports",
}


def requested_engine(system: System) -> str | None:
    """``[run] engine`` of the scenario (None: not given), checked."""
    value = system.scenario.run.get("engine")
    if value is not None and value not in ENGINES:
        raise UserError(f"{system.scenario.source}: [run] key 'engine': must be one of "
                        f"{', '.join(map(repr, ENGINES))}, got {value!r}.")
    return value


def make_plan(system: System, recorder: Recorder) -> tuple[Backend, str]:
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


