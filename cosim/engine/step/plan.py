"""The master algorithm: a flat step plan compiled once, then a tight loop of direct FMI calls.

Per communication step at t_n = start + n h (never accumulated, so runs are
bit-reproducible):

1. evaluate the output ports in feedthrough order (``System.order``): for an
   FMU, push the inputs whose sources are already current (``fmi2SetReal`` /
   ``fmi3SetFloat64``) and pull its outputs (``fmi2GetReal`` /
   ``fmi3GetFloat64``) straight into the signal bus; for a block, call
   ``output(t, u)``; e.g. controller u, then plant y (D != 0), then y + d.
   Only the outputs a connection or a record uses are read; ports of the other
   FMI types (Integer, Boolean, String, Enumeration, Float32, Int8..UInt64) are
   read and written with their own functions into buffers of their C type;
2. push every remaining input (zero-order hold over the step) and call each
   block's ``update(t, u)`` (the controller's adaptive law, eq. (16)-(18));
3. record every k-th point; copy one-step-delay connections;
4. ``doStep(t_n, h)`` every FMU (Model-Exchange: CVode over [t_n, t_n + h]); an FMU
   with its own step (``[components.X] step``) steps every m-th step with m h, or
   takes m sub-steps of h / m, its inputs held.

``[run] schedule = "jacobi"`` (fmpy's ``simulate_ssp``): every connection has a slot holding its
source's value at the last communication point (as a ``delay = true`` one does); part 1 reads
every output from the inputs held over the previous step (set again from the slots), then all
slots take the sources' outputs at t_n at once (the exchange), then part 2 sets every input from
its slot.  So each input over [t_n, t_n + h] is its source's output at t_n, computed before any
input of t_n was set.  The first exchange is at t_1: over the first step every source's value is
0.0 (then factor/offset), as fmpy's connectors start at 0.0.

The plan is built once as a list of typed instructions per part of the step
(``Plan.program``, :mod:`cosim.engine.step.instructions`: ``Move``, ``Exec``,
``BlockOut``, ``Record``, ...).  Two backends run it: this module renders it as
Python source with every buffer, value-reference array and ctypes function
bound to a local name, so the loop does no name lookups, no dict access and no
allocation per step; ``cosim.engine.step.native_loop`` lowers the same instructions
to the C loop.  Consecutive FMI calls of one Co-Simulation FMU (e.g. set u, get
y; or its doStep) are one foreign call of the step executor
(``cosim.engine.step.native``, ``cosim/engine/step/c/exec.c``), which calls the FMU's
functions in the planned order; Model-Exchange FMUs keep one ctypes call per
set/get and integrate in Python.  Each FMI status is checked; error/discard or a
non-finite output stops the run with the FMU's own log message.  A run of
executor ops never spans two components, so each instruction names the one
component it calls, and ``Plan.owners`` maps each generated line to its
instruction (crash attribution, ``cosim.engine.output.runfolder.plan_owners``; block
checks, ``cosim.engine.step.blockcheck``).
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Callable
from ctypes import POINTER, byref, c_double, c_void_p
from dataclasses import dataclass, field
from typing import Any

from cosim.engine.errors import (
    StepFailure,  # noqa: F401 - raised by the plan; imported from here too
    Terminated,
)
from cosim.engine.fmi.fmu import INT_RANGE, STATUS, FMUComponent
from cosim.engine.model.blocks import ScalarBlock
from cosim.engine.model.system import System, ports
from cosim.engine.output.recorder import Recorder
from cosim.engine.step import native, pacing
from cosim.engine.step.blockcheck import guard
from cosim.engine.step.instructions import (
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
    StepProgram,
    Value,
)


@dataclass
class _FmuOp:
    """One planned FMI call: set inputs, get outputs, or doStep."""

    comp: int
    kind: str  # "set" | "get" | "do"
    what: str  # the FMI function's name in error messages
    vr: str = ""  # ns name of the value-reference array
    vals: str = ""  # ns name of the value buffer (set) or of the pointer into the bus (get)
    n: int = 0
    fills: list[Instruction] = field(default_factory=list)  # set: the instructions filling the buffer
    reads: set[int | str] = field(default_factory=set)  # set: bus slots / typed buffers those lines read
    writes: set[int | str] = field(default_factory=set)  # get: bus slots / typed buffer written
    names: str = ""  # get with a finiteness check: ns name of ((slot or index, port), ...)
    vtype: str = "Float64"  # the values' FMI 3 type (its own fmi3Get*/fmi2Get* function)
    nvr: int = 0  # number of value references if not n (an FMI 3 array: one reference, all its elements)
    sizes: str = ""  # Binary: ns name of the value-size array (fmi3GetBinary / fmi3SetBinary)


class Plan:
    """The step plan of a system and its Python backend (a :class:`cosim.engine.step.instructions.Backend`).

    ``Plan(system, recorder)`` plans (``_Builder``: bus slots, FMI calls, recording, lowering to
    executor runs) into :attr:`program`, the typed instructions every backend reads; :meth:`bind`
    binds the instantiated FMUs, renders the instructions as one Python loop and compiles it:
    ``run_steps(n0, n1, r) -> r`` and ``final_point(n, r) -> r``.  :attr:`owners` maps each line
    of that source to the instruction it came from (crash attribution, block checks).
    """

    engine = "python"

    def __init__(self, system: System, recorder: Recorder) -> None:
        self.system = system
        run = system.scenario.run
        self.t0, self.h, self.k = run["start"], run["step"], run["record_every"]
        self.names = list(system.components)
        self.ns: dict[str, Any] = {"StepFailure": StepFailure, "nonfinite": self._nonfinite}
        self.runs: list[list[_FmuOp]] = []
        self.me_exec: set[int] = set()  # Model-Exchange FMUs whose typed gets/sets use the executor
        b = _Builder(self, recorder)
        b.slots()
        jacobi = run.get("schedule") == "jacobi"  # every connection is delayed (System)
        body = b.outputs()
        if jacobi and system.connections:  # the exchange, then every input set again from its slot
            body.append(Exchange(tuple(b.delays())))
            b.pushed = {n: set() for n in self.names}
        body += b.inputs_and_updates() + b.input_reads()
        paced = pacing.settings(run)   # [run] realtime: every step waits for its deadline first
        self.pacer = pacing.Pacer(self.t0, self.h, *paced) if paced else None
        if self.pacer is not None:
            body.insert(0, Pace())
            self.ns["pace_fn_"], self.ns["pace_"] = self.pacer.fn, self.pacer.ptr
        rec, delays = b.record(recorder.capacity), [] if jacobi else b.delays()
        self.program = StepProgram(b.lower(body), rec, list(delays), b.lower(b.do_steps()))
        self.owners: dict[int, Instruction] = {}
        self.ns["info_"] = (ctypes.c_int * 3)()
        self.ns["th_"] = (c_double * 2)(0.0, self.h)  # the executor's t and h; t is stored once per step
        self.ns["failed_"] = self._failed
        self.slot = b.slot
        self.source = ""

    def _nonfinite(self, i: int, names: tuple[tuple[int, str], ...], t: float) -> None:
        for k, p in names:
            x = self.bus[k]
            if x != x or x in (float("inf"), float("-inf")):
                raise StepFailure(i, f"non-finite output {p} ({x})", 0, t)

    def _failed(self, k: int, j: int, t: float) -> None:
        """Raise the StepFailure of op j of executor run k (what the per-call checks raised)."""
        info = self.ns["info_"]
        op = self.runs[k][j]
        s, why = info[0], info[1]
        if why == native.FAIL_NONFINITE:
            slot_k, port = self.ns[op.names][info[2]]
            x = self.ns[op.vals][slot_k] if op.vtype == "Float32" else self.bus[slot_k]
            raise StepFailure(op.comp, f"non-finite output {port} ({x})", 0, t)
        if why == native.FAIL_TERMINATE:  # fmi3DoStep's terminateSimulation: a normal end, "terminated"
            raise Terminated(self.names[op.comp], t, in_step=True)
        c = self.system.components[self.names[op.comp]]
        if op.kind == "do" and s == 2 and not c.fmi3:  # FMI 2 says "terminate" as Discard + fmi2Terminated
            verdict = c.discard_verdict()
            if verdict is None:
                raise Terminated(self.names[op.comp], t, in_step=True)
            raise StepFailure(op.comp, verdict, s, t)
        raise StepFailure(op.comp, op.what, s, t)

    def bind(self) -> None:
        """Bind the instantiated FMUs' handles and functions and the blocks' methods; compile the loop."""
        ns = self.ns
        for i, cname in enumerate(self.names):
            c = self.system.components[cname]
            if isinstance(c, FMUComponent):
                if c.kind == "me":
                    ns[f"c{i}"], ns[f"set{i}"], ns[f"get{i}"] = c.handle, c.raw_set, c.raw_get
                    ns[f"do{i}"] = c.do_step
                    if c.nz:  # new inputs may flip an event indicator: the event before any output is read
                        ns[f"ev{i}"] = c.input_event
                    if i in self.me_exec:  # its calls of the other types
                        ns[f"ex{i}"] = native.run_ops()
                else:  # every call of this FMU goes through the executor
                    ns[f"do{i}"] = native.run_ops()
            elif isinstance(c, ScalarBlock):
                ns[f"cout{i}"], ns[f"cupd{i}"] = c.output_scalar, c.update_scalar
            else:
                ns[f"bout{i}"], ns[f"bupd{i}"] = c.output, c.update
                ns[f"bu{i}"] = [0.0] * len(c.inputs)
        self._keep: list[Any] = []  # fmi3DoStep's out-arguments, referenced only from the op arrays
        for k, run in enumerate(self.runs):
            ops = self._ops(run)
            self._keep.append(ops)
            ns[f"run{k}"] = ctypes.pointer(native.Run(ops, len(run), ns["th_"], ns["info_"]))
        self.source = self._source()
        exec(compile(self.source, "<cosim step plan>", "exec"), ns)
        # Python blocks: first step checked, NaN/inf per chunk, their exceptions attributed (blockcheck)
        self.run_steps: Callable[[int, int, int], int]
        self.final_point: Callable[[int, int], int]
        self.run_steps, self.final_point = guard(self, ns["run_steps"], ns["final_point"])

    def _ops(self, run: list[_FmuOp]) -> ctypes.Array:
        """The executor's op array of one run (its buffers stay alive in ``ns``)."""
        ns = self.ns
        ops = (native.Op * len(run))()
        for o, op in zip(ops, run, strict=True):
            c = self.system.components[self.names[op.comp]]
            base = {"set": native.SET2, "get": native.GET2, "do": native.DO2}[op.kind]
            o.kind = base + (3 if c.fmi3 else 0)
            if op.vtype == "Binary":  # (vr, n, sizes, values, n): a call shape of its own
                o.kind = native.SETB3 if op.kind == "set" else native.GETB3
                o.sizes = ctypes.cast(ns[op.sizes], POINTER(ctypes.c_size_t))
            if op.kind == "do":
                fn = c.raw_do
            elif op.vtype == "Float64":
                fn = c.raw_set if op.kind == "set" else c.raw_get
            else:  # same call shape as Float64 (vr, n, values[, n]), the type's own function
                fn = c.raw_fn(op.kind, op.vtype)
            o.fn = ctypes.cast(fn, c_void_p)
            o.inst = c.handle
            o.check_finite = (native.FINITE_FLOAT32 if op.vtype == "Float32" else 1) if op.names else 0
            if op.kind != "do":
                o.vr = ctypes.addressof(ns[op.vr])
                o.n = op.n
                o.nvr = op.nvr or op.n
                o.vals = ctypes.cast(ns[op.vals], POINTER(c_double))
            if op.kind == "do" and (c.every > 1 or c.substeps > 1):
                o.hop, o.nsub = c.step, c.substeps
            if op.kind == "do" and c.fmi3:
                flags, last = (ctypes.c_bool * 3)(), c_double()
                self._keep += [flags, last]
                o.out3 = ctypes.cast(flags, POINTER(ctypes.c_bool))
                o.last3 = ctypes.pointer(last)
        return ops

    def close(self) -> None:
        """Nothing outside the process to release (the protocol of ``cosim.engine.step.instructions``)."""

    def _source(self) -> str:
        """The Python loop of :attr:`program`; fills :attr:`owners` (line number -> instruction)."""
        names = sorted(k for k in self.ns if k not in ("StepFailure",))
        # bind everything as default arguments: locals, not globals, in the loop
        head = ", ".join(f"{n}={n}" for n in names)
        k = self.k
        prog = self.program
        src: list[str] = []
        owners = self.owners

        def indent(items: list[Instruction], d: int, cond: str = "") -> list[str]:
            """The lines of ``items`` at depth d (under ``cond`` if given), their owners noted."""
            out = []
            if cond:
                out.append(" " * d + cond)
                d += 4
            for ins in items:
                for line in ins.python():
                    if ins.comp >= 0:
                        owners[len(src) + len(out) + 1] = ins
                    out.append(" " * d + line)
            return out

        src += [
            f"def run_steps(n0, n1, r, {head}):",
            "    n = n0",
            "    try:",
            "        for n in range(n0, n1):",
            "            t = t0 + n * h",
        ]
        if self.runs:
            src.append("            th_[0] = t")
        src += indent(prog.body, 12)
        src += indent(prog.record, 12, "" if k == 1 else f"if n % {k} == 0:")
        # any exception leaving a function says where it happened: rows recorded, step (blockcheck, run)
        tail = ["    except BaseException as e_:", "        e_.cosim_rows = r", "        e_.cosim_step = n",
                "        raise", "    return r", ""]
        src += indent(prog.delays + prog.steps, 12)
        src += tail
        src += [f"def final_point(n, r, {head}):", "    t = t0 + n * h", "    try:"]
        if self.runs:
            src.append("        th_[0] = t")
        src += indent(prog.body + prog.record, 8)
        src += tail
        return "\n".join(src)


class _Builder:
    """Plans one system's step, one method per job; used once by ``Plan.__init__``.

    The jobs, in the order ``Plan`` calls them: bus slots (:meth:`slots`), the FMI calls and block
    calls of a step (:meth:`outputs`, :meth:`inputs_and_updates`, :meth:`input_reads`,
    :meth:`do_steps`), recording (:meth:`record`, :meth:`delays`) and lowering the planned calls to
    executor runs and Python lines (:meth:`lower`).  Every buffer the lines use goes into the plan's
    namespace ``ns`` under the name the lines use.

    Only the FMU outputs a connection or a record uses are read.  Float64 values live in the bus
    (``bus[k]``, one contiguous run of slots per get); a port of another type is read and written
    with its own FMI function into a buffer of its C type (``ot<i>_g<group>_<type>[j]``), read
    where it is used, converted by the connection rules of ``cosim.engine.model.system.check_types``.
    """

    def __init__(self, plan: Plan, recorder: Recorder) -> None:
        self.plan = plan
        self.system = plan.system
        self.comps = plan.system.components
        self.names = plan.names
        self.ns = plan.ns
        self.recorder = recorder
        self.idx = {n: i for i, n in enumerate(self.names)}
        self.slot: dict[tuple[str, str], int] = {}  # Float64 output port -> bus slot
        self.delay_slot: dict[tuple[str, str], int] = {}  # input with a one-step delay -> its slot
        self.extra_slot: dict[tuple[str, str], int] = {}  # recorded unconnected FMU input -> slot
        self.value_of: dict[tuple[str, str], Operand] = {}  # computed output -> where its value is
        self.key_of: dict[tuple[str, str], int | str] = {}  # ... -> its bus slot or typed buffer
        self.nslots = 1  # slot 0 is scratch
        self.computed: set[tuple[str, str]] = set()
        self.pushed: dict[str, set[str]] = {n: set() for n in self.names}
        # groups of consecutive output ports of one component, in evaluation order; an FMU's
        # outputs that nothing uses are not read
        self.groups: list[tuple[str, list[str]]] = []
        for cname, port in self.system.read_order():
            if self.groups and self.groups[-1][0] == cname:
                self.groups[-1][1].append(port)
            else:
                self.groups.append((cname, [port]))

    # --- slots ---------------------------------------------------------------------------
    def new_slot(self) -> int:
        self.nslots += 1
        return self.nslots - 1

    def is_float64(self, cname: str, port: str) -> bool:
        return self.system.port_type(cname, port) == "Float64"

    def slots(self) -> None:
        """A bus slot per Float64 output port, per delayed connection and per recorded unconnected input."""
        system = self.system
        for cname, plist in self.groups:
            for p in plist:
                if self.is_float64(cname, p):
                    self.slot[(cname, p)] = k = self.new_slot()
                    self.value_of[(cname, p)], self.key_of[(cname, p)] = Bus(k), k
        for con in system.connections:
            if con.delay:
                self.delay_slot[con.dst] = self.new_slot()
        for _, cname, port in system.records:
            c = self.comps[cname]
            if isinstance(c, FMUComponent) and port in c.input_ports and (cname, port) not in system.inbound:
                self.extra_slot[(cname, port)] = self.new_slot()
        plan = self.plan
        plan.bus = (c_double * self.nslots)()
        self.ns.update(bus=plan.bus, rec=self.recorder.buf, h=plan.h, t0=plan.t0)

    def src_key(self, dst: tuple[str, str]) -> int | str:
        con = self.system.inbound[dst]
        return self.delay_slot[dst] if con.delay else self.key_of[con.src]

    def src_value(self, dst: tuple[str, str]) -> Value | None:
        """Input ``dst``'s value: its source through the SSP linear transformation, then the cast."""
        con = self.system.inbound.get(dst)
        if con is None:
            return None
        src = Bus(self.delay_slot[dst]) if con.delay else self.value_of[con.src]
        if con.src_type in ("String", "Binary"):
            return Value(src)
        cast = None
        if con.cast is not None and con.dst_type in INT_RANGE:
            lo, hi = INT_RANGE[con.dst_type]
            self.ns[f"cast_{con.cast}"] = _CASTS[con.cast]
            cast = (con.cast, lo, hi)
        to_float = con.src_type != "Float64" and con.dst_type == "Float64"  # exact: Integer, Float32, ...
        return Value(src, con.factor, con.offset, to_float, cast)

    def src_or_zero(self, dst: tuple[str, str]) -> Value:
        """Input ``dst``'s value, 0.0 if nothing drives it."""
        return self.src_value(dst) or Value(Const(0.0))

    def ready(self, dst: tuple[str, str]) -> bool:
        con = self.system.inbound.get(dst)
        return con is not None and (con.delay or con.src in self.computed)

    # --- FMI call planning ---------------------------------------------------------------
    def push(self, cname: str, inputs: list[str], tag: str) -> list[Instruction | _FmuOp]:
        """The set ops of an FMU's ``inputs``: Float64 ones into buffer ``ui<i>_<tag>``, others by type."""
        if not inputs:
            return []
        c = self.comps[cname]
        i = self.idx[cname]
        ns = self.ns
        ops: list[Instruction | _FmuOp] = []
        inputs = c.whole_arrays(inputs)  # an array input is set whole; unconnected elements keep their start
        self.pushed[cname].update(inputs)
        for vtype, ps in _by_type(c, inputs):
            if vtype == "Binary":
                ops.append(self.binary_set(cname, ps, tag))
                continue
            if vtype == "Float64":
                vr, buf = f"vi{i}_{tag}", f"ui{i}_{tag}"
                ns[buf] = (c_double * len(ps))()
                setter = "fmi3SetFloat64" if c.fmi3 else "fmi2SetReal"
            else:
                vr, buf = f"wi{i}_{tag}_{vtype}", f"wu{i}_{tag}_{vtype}"
                ns[buf] = (c.ctype(vtype) * len(ps))()
                setter = c.fn_name("set", vtype)
            ns[vr] = c.vr_array(ps)
            fills: list[Instruction] = []
            reads: set[int | str] = set()
            for j, p in enumerate(ps):
                if (cname, p) in self.system.inbound:
                    fills.append(Move(Buf(buf, j), self.src_value((cname, p))))
                    reads.add(self.src_key((cname, p)))
                else:  # an unconnected element of an array input
                    ns[buf][j] = c.start_of(p)
            ops.append(_FmuOp(i, "set", setter, vr, buf, len(ps), fills, reads, vtype=vtype, nvr=len(ns[vr])))
        return ops

    def binary_set(self, cname: str, ps: list[str], tag: str) -> _FmuOp:
        """fmi3SetBinary of ``ps``: each value's bytes and size, the bytes kept alive by the buffer."""
        c, i, ns = self.comps[cname], self.idx[cname], self.ns
        vr, buf, sz = f"wi{i}_{tag}_Binary", f"wu{i}_{tag}_Binary", f"wz{i}_{tag}_Binary"
        n = len(ps)
        ns[vr], ns[buf], ns[sz] = c.vr_array(ps), (ctypes.c_char_p * n)(), (ctypes.c_size_t * n)()
        fills: list[Instruction] = [BinaryFill(buf, sz, j, self.src_value((cname, p)))
                                    for j, p in enumerate(ps)]
        reads = {self.src_key((cname, p)) for p in ps}
        return _FmuOp(i, "set", "fmi3SetBinary", vr, buf, len(ps), fills, reads, vtype="Binary", sizes=sz)

    def binary_get(self, cname: str, ps: list[str], name: str) -> list[Instruction | _FmuOp]:
        """fmi3GetBinary of ``ps``, then each value copied into a bytes object (``ob<name>[j]``).

        The FMU's pointers are valid only until its next call, so the copy is made at once.
        """
        c, i, ns = self.comps[cname], self.idx[cname], self.ns
        vr, buf, sz, got = f"wo{name}_Binary", f"ot{name}_Binary", f"oz{name}_Binary", f"ob{name}_Binary"
        n = len(ps)
        ns[vr], ns[buf], ns[sz] = c.vr_array(ps), (c_void_p * n)(), (ctypes.c_size_t * n)()
        ns[got] = [b""] * n
        ns["string_at_"] = ctypes.string_at
        for j, p in enumerate(ps):
            self.value_of[(cname, p)], self.key_of[(cname, p)] = Buf(got, j), got
        op = _FmuOp(i, "get", "fmi3GetBinary", vr, buf, n, writes={got}, vtype="Binary", sizes=sz)
        return [op, *(BinaryCopy(got, buf, sz, j) for j in range(n))]

    def fmu_gets(self, cname: str, plist: list[str], gi: int) -> list[Instruction | _FmuOp]:
        """Get ops of one group of an FMU's used outputs: Float64 into the bus, each other type by itself."""
        c = self.comps[cname]
        i = self.idx[cname]
        ns = self.ns
        ops: list[Instruction | _FmuOp] = []
        for vtype, ps in _by_type(c, plist):
            if vtype == "Float64":
                ns[f"vo{i}_g{gi}"] = c.vr_array(ps)
                ns[f"po{i}_g{gi}"] = ctypes.cast(
                    byref(self.plan.bus, self.slot[(cname, ps[0])] * 8), POINTER(c_double)
                )
                getter = "fmi3GetFloat64" if c.fmi3 else "fmi2GetReal"
                ks = [self.slot[(cname, p)] for p in ps]
                ns[f"names{i}_g{gi}"] = tuple(zip(ks, ps, strict=True))
                ops.append(
                    _FmuOp(i, "get", getter, f"vo{i}_g{gi}", f"po{i}_g{gi}", len(ps), writes=set(ks),
                           names=f"names{i}_g{gi}", nvr=len(ns[f"vo{i}_g{gi}"]))
                )
                continue
            if vtype == "Binary":
                ops += self.binary_get(cname, ps, f"{i}_g{gi}")
                continue
            vr, buf = f"wo{i}_g{gi}_{vtype}", f"ot{i}_g{gi}_{vtype}"
            ns[vr], ns[buf] = c.vr_array(ps), (c.ctype(vtype) * len(ps))()
            names = ""
            if vtype == "Float32":
                names = f"names{i}_g{gi}_{vtype}"
                ns[names] = tuple(enumerate(ps))
            for j, p in enumerate(ps):
                self.value_of[(cname, p)], self.key_of[(cname, p)] = Buf(buf, j), buf
            ops.append(_FmuOp(i, "get", c.fn_name("get", vtype), vr, buf, len(ps), writes={buf}, names=names,
                              vtype=vtype, nvr=len(ns[vr])))
        return ops

    def outputs(self) -> list[Instruction | _FmuOp]:
        """Step part 1: the output ports in evaluation order, each FMU's ready inputs pushed first."""
        body: list[Instruction | _FmuOp] = []
        for gi, (cname, plist) in enumerate(self.groups):
            c = self.comps[cname]
            i = self.idx[cname]
            if isinstance(c, FMUComponent):
                todo = [p for p in c.input_ports if p not in self.pushed[cname] and self.ready((cname, p))]
                body += self.push(cname, self.whole_ready(c, cname, todo), f"g{gi}")
                body += self.fmu_gets(cname, plist, gi)
            elif isinstance(c, ScalarBlock):
                body.append(ScalarOut(i, self.slot[(cname, plist[0])]))
            else:
                for j, p in enumerate(c.inputs):
                    if self.ready((cname, p)) and p not in self.pushed[cname]:
                        body.append(Move(BlockIn(i, j), self.src_value((cname, p))))
                        self.pushed[cname].add(p)
                outs = list(c.outputs)
                used = tuple((self.slot[(cname, p)], outs.index(p)) for p in plist)
                body.append(BlockOut(i, used, len(outs)))
            self.computed.update((cname, p) for p in plist)
        return body

    def whole_ready(self, c: FMUComponent, cname: str, todo: list[str]) -> list[str]:
        """``todo`` without the elements of arrays that have a connected element not ready yet
        (an array input is set whole, once all its connected elements are current)."""
        late = {c.array_of(p) for p in c.input_ports
                if c.array_of(p) and (cname, p) in self.system.inbound and not self.ready((cname, p))}
        return [p for p in todo if c.array_of(p) is None or c.array_of(p) not in late]

    def inputs_and_updates(self) -> list[Instruction | _FmuOp]:
        """Step part 2: every remaining input (zero-order hold over the step) and the blocks' updates."""
        body: list[Instruction | _FmuOp] = []
        for cname in self.names:
            c = self.comps[cname]
            i = self.idx[cname]
            if isinstance(c, FMUComponent):
                inbound = self.system.inbound
                todo = [p for p in c.input_ports if p not in self.pushed[cname] and (cname, p) in inbound]
                body += self.push(cname, todo, "z")
            elif isinstance(c, ScalarBlock):
                body.append(ScalarUpdate(i, self.src_or_zero((cname, "y"))))
            else:
                for j, p in enumerate(c.inputs):
                    if p not in self.pushed[cname] and (cname, p) in self.system.inbound:
                        body.append(Move(BlockIn(i, j), self.src_value((cname, p))))
                body.append(BlockUpdate(i))
        return body

    def input_reads(self) -> list[Instruction | _FmuOp]:
        """Reads of the recorded FMU inputs that no connection drives (their value is the FMU's)."""
        body: list[Instruction | _FmuOp] = []
        for (cname, port), k in self.extra_slot.items():
            c = self.comps[cname]
            i = self.idx[cname]
            vtype = c.port_type(port)
            self.ns[f"vx{i}_{k}"] = c.vr_array([port])
            if vtype == "Float64":
                self.ns[f"px{k}"] = ctypes.cast(byref(self.plan.bus, k * 8), POINTER(c_double))
                self.value_of[(cname, port)] = Bus(k)
                body.append(_FmuOp(i, "get", "get input", f"vx{i}_{k}", f"px{k}", 1, writes={k}))
            elif vtype == "Binary":
                body += self.binary_get(cname, [port], f"{i}_x{k}")
            else:
                self.ns[f"px{k}"] = (c.ctype(vtype) * 1)()
                self.value_of[(cname, port)] = Buf(f"px{k}", 0)
                body.append(_FmuOp(i, "get", c.fn_name("get", vtype), f"vx{i}_{k}", f"px{k}", 1,
                                   writes={f"px{k}"}, vtype=vtype))
        return body

    def do_steps(self) -> list[Instruction | _FmuOp]:
        """Step part 4: doStep every FMU (Model-Exchange: CVode over the step)."""
        return [
            _FmuOp(self.idx[cname], "do", "the Model-Exchange step (CVode, events)" if c.kind == "me"
                   else "fmi3DoStep" if c.fmi3 else "fmi2DoStep")
            for cname, c in self.comps.items()
            if isinstance(c, FMUComponent)
        ]

    # --- recording -----------------------------------------------------------------------
    def record(self, cap: int) -> list[Instruction]:
        """Step part 3: the instructions writing one row; column j of row r is ``rec[j * cap + r]``.

        Integer and Boolean columns are written through the recorder's int64 / uint64 views of the
        same buffer (``reci`` / ``recu``), String columns as codes of the recorder's string table.
        """
        rec: list[Instruction] = [RecordTime()]
        for j, (_, cname, port) in enumerate(self.system.records, 1):
            c = self.comps[cname]
            i = self.idx[cname]
            if (cname, port) in self.value_of:  # a computed output or a recorded unconnected input
                value = Value(self.value_of[(cname, port)])
            elif port in ports(c)[0]:
                value = self.src_or_zero((cname, port))
            else:  # a controller signal
                sv = c.signal_values
                self.ns[f"sigarr{i}"] = sv  # keep the numpy array alive under the ctypes view
                self.ns[f"sig{i}"] = (c_double * len(sv)).from_address(sv.ctypes.data)
                value = Value(Sig(i, c.signal_names.index(port)))
            store = self.recorder.storage[j]
            if store != "f":
                self.ns.update(reci=self.recorder.buf_i64, recu=self.recorder.buf_u64)
            if store == "s":
                self.ns["strcode_"] = self.recorder.string_code
            elif store == "b":
                self.ns["bincode_"] = self.recorder.binary_code
            rec.append(Record(j, j * cap, value, store))
        rec.append(RowDone())
        return rec

    def delays(self) -> list[Move]:
        """Copy each delayed connection's source into its slot, for the next step."""
        inbound = self.system.inbound
        return [Move(Bus(k), Value(Bus(self.slot[inbound[dst].src]))) for dst, k in self.delay_slot.items()]

    # --- lowering ------------------------------------------------------------------------
    def lower(self, items: list[Instruction | _FmuOp]) -> list[Instruction]:
        """Consecutive calls of one FMU -> one executor run each (its buffer fills, then ``Exec``).

        A Model-Exchange FMU's Float64 calls and its doStep stay ctypes/Python lines (its doStep
        integrates in Python); its calls of the other types go through the executor (``ex<i>``).
        """
        out: list[Instruction] = []
        run: list[_FmuOp] = []
        runs = self.plan.runs

        def flush() -> None:
            if run:
                k = len(runs)
                runs.append(list(run))
                i = run[0].comp
                call = "ex" if self.comps[self.names[i]].kind == "me" else "do"
                body = [x for op in run for x in op.fills]
                body.append(Exec(k, i, call))
                out.extend(self.every(i, body))
                run.clear()

        for it in items:
            if not isinstance(it, _FmuOp):
                flush()
                out.append(it)
                continue
            c = self.comps[self.names[it.comp]]
            if c.kind == "me" and (it.kind == "do" or it.vtype == "Float64"):
                flush()
                out.extend(self.every(it.comp, [MeCall(it.comp, tuple(self.me_lines(it, c)))]))
                continue
            if c.kind == "me":
                self.plan.me_exec.add(it.comp)
            # a run holds one component, and a set whose values come from a get of this run
            # must wait for it: the buffer lines of a run are executed before the run
            if run and (run[0].comp != it.comp or it.reads & set().union(*(o.writes for o in run))):
                flush()
            run.append(it)
        flush()
        return out

    def every(self, i: int, body: list[Instruction]) -> list[Instruction]:
        """``body`` of component i, run only at its own steps when it steps every m-th master step."""
        m = self.comps[self.names[i]].every
        if m <= 1:
            return body
        return [Every(m, tuple(body))]

    def me_lines(self, op: _FmuOp, c: FMUComponent) -> list[str]:
        """A Model-Exchange FMU's Float64 call as ctypes/Python lines (its doStep integrates in Python)."""
        i = op.comp
        check = f"if s > 1: raise StepFailure({i}, {op.what!r}, s, t)"
        if op.kind == "do":
            return [f"s = do{i}(t, {'h' if c.every == 1 else repr(c.step)})", check]
        fn = "set" if op.kind == "set" else "get"
        extra = f", {op.n}" if c.fmi3 else ""
        lines = [x for f in op.fills for x in f.python()]
        lines += [f"s = {fn}{i}(c{i}, {op.vr}, {op.nvr or op.n}, {op.vals}{extra})", check]
        if op.kind == "set" and c.nz:
            lines += [f"s = ev{i}(t)", f"if s > 1: raise StepFailure({i}, 'event at new inputs', s, t)"]
        if op.names:
            # one test for the whole group: x * 0.0 is 0.0 for finite x, NaN for NaN/inf; the
            # slow path (also taken if the sum overflows) tests the outputs one by one
            total = " + ".join(f"bus[{k}]" for k, _ in self.ns[op.names])
            lines.append(f"if ({total}) * 0.0 != 0.0: nonfinite({i}, {op.names}, t)")
        return lines


def _by_type(c: FMUComponent, port_list: list[str]) -> list[tuple[str, list[str]]]:
    """``port_list`` split by port type, Float64 first, then the types in order of appearance."""
    groups: dict[str, list[str]] = {"Float64": []}
    for p in port_list:
        groups.setdefault(c.port_type(p), []).append(p)
    return [(t, ps) for t, ps in groups.items() if ps]


def _round_half_away(x: float) -> int:
    return int(math.floor(abs(x) + 0.5)) * (1 if x >= 0 else -1)


def _caster(fn: Callable[[float], int], name: str) -> Callable[[float, int, int], int]:
    def cast(x: float, lo: int, hi: int) -> int:
        if x != x or x in (math.inf, -math.inf):
            raise ValueError(f"cast = {name!r}: cannot convert {x} into an integer input")
        k = fn(x)
        if not lo <= k <= hi:
            raise ValueError(f"cast = {name!r}: {x} -> {k} is outside the input's range [{lo}, {hi}]")
        return k

    return cast


#: the connection casts into integer inputs (``cosim.engine.model.system.CASTS``), range-checked
_CASTS = {
    "round": _caster(_round_half_away, "round"),
    "floor": _caster(math.floor, "floor"),
    "ceil": _caster(math.ceil, "ceil"),
    "trunc": _caster(math.trunc, "trunc"),
}


def describe_failure(system: System, names: list[str], exc: StepFailure) -> str:
    """The failure in words, ending with the FMU's own log messages."""
    cname = names[exc.comp]
    c = system.components[cname]
    if not isinstance(c, FMUComponent):  # a Python block (cosim.engine.step.blockcheck): the words are whole
        return f"component {cname!r} at t = {exc.t:.9g} s: {exc.what}"
    status = STATUS.get(exc.status, exc.status)
    whole = exc.what.startswith("non-finite") or " returned " in exc.what  # already says what happened
    what = exc.what if whole else f"{exc.what} returned {status}"
    log = c.last_log() if isinstance(c, FMUComponent) else ""
    return f"component {cname!r} at t = {exc.t:.9g} s: {what}{log or '; the FMU logged nothing.'}"
