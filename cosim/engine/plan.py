"""The master algorithm: a flat step plan compiled once, then a tight loop of direct FMI calls.

Per communication step at t_n = start + n h (never accumulated, so runs are
bit-reproducible):

1. evaluate the output ports in feedthrough order (``System.order``): for an
   FMU, push the inputs whose sources are already current (``fmi2SetReal`` /
   ``fmi3SetFloat64``) and pull its outputs (``fmi2GetReal`` /
   ``fmi3GetFloat64``) straight into the signal bus; for a block, call
   ``output(t, u)``; e.g. controller u, then plant y (D != 0), then y + d;
2. push every remaining input (zero-order hold over the step) and call each
   block's ``update(t, u)`` (the controller's adaptive law, eq. (16)-(18));
3. record every k-th point; copy one-step-delay connections;
4. ``doStep(t_n, h)`` every FMU (Model-Exchange: CVode over [t_n, t_n + h]).

The plan is generated as Python source with every buffer, value-reference
array and ctypes function bound to a local name, so the loop does no name
lookups, no dict access and no allocation per step.  Consecutive FMI calls of
one Co-Simulation FMU (e.g. set u, get y; or its doStep) are one foreign call
of the step executor (``cosim.engine.native``, ``cosim/c/exec.c``), which calls the
FMU's functions in the planned order; Model-Exchange FMUs keep one ctypes call
per set/get and integrate in Python.  Each FMI status is checked;
error/discard or a non-finite output stops the run with the FMU's own log
message.  A run of executor ops never spans two components, so a line of the
compiled plan still names the one component it calls (crash attribution,
``cosim.engine.run.plan_owners``).
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from ctypes import POINTER, byref, c_double, c_void_p
from dataclasses import dataclass, field
from typing import Any

from cosim.engine import native
from cosim.engine.blocks import ScalarBlock
from cosim.engine.fmu import STATUS, FMUComponent
from cosim.engine.recorder import Recorder
from cosim.engine.system import System, ports


class StepFailure(Exception):
    """Raised inside the compiled loop; carries where and why."""

    def __init__(self, comp: int, what: str, status: int, t: float) -> None:
        super().__init__(comp, what, status, t)
        self.comp, self.what, self.status, self.t = comp, what, status, t


@dataclass
class _FmuOp:
    """One planned FMI call: set inputs, get outputs, or doStep."""

    comp: int
    kind: str  # "set" | "get" | "do"
    what: str  # the FMI function's name in error messages
    vr: str = ""  # ns name of the value-reference array
    vals: str = ""  # ns name of the value buffer (set) or of the pointer into the bus (get)
    n: int = 0
    lines: list[str] = field(default_factory=list)  # set: the Python lines filling the buffer
    reads: set[int] = field(default_factory=set)  # set: bus slots those lines read
    writes: set[int] = field(default_factory=set)  # get: bus slots written
    names: str = ""  # get with a finiteness check: ns name of ((slot, port), ...)


class Plan:
    """The compiled step plan of a system: ``run_steps(n0, n1, r) -> r`` and ``final_point(n, r) -> r``."""

    def __init__(self, system: System, recorder: Recorder) -> None:
        self.system = system
        run = system.scenario.run
        self.t0, self.h, self.k = run["start"], run["step"], run["record_every"]
        self.names = list(system.components)
        comps = system.components
        ns: dict[str, Any] = {"StepFailure": StepFailure}

        def nonfinite(i: int, names: tuple[tuple[int, str], ...], t: float) -> None:
            for k, p in names:
                x = self.bus[k]
                if x != x or x in (float("inf"), float("-inf")):
                    raise StepFailure(i, f"non-finite output {p} ({x})", 0, t)

        ns["nonfinite"] = nonfinite
        self.ns = ns
        slot: dict[tuple[str, str], int] = {}
        nslots = [1]  # slot 0 is scratch

        def new_slot() -> int:
            nslots[0] += 1
            return nslots[0] - 1

        # groups of consecutive output ports of one component, in evaluation order
        groups: list[tuple[str, list[str]]] = []
        for cname, port in system.order:
            if groups and groups[-1][0] == cname:
                groups[-1][1].append(port)
            else:
                groups.append((cname, [port]))
        for cname, plist in groups:
            for p in plist:
                slot[(cname, p)] = new_slot()
        delay_slot: dict[tuple[str, str], int] = {}
        for con in system.connections:
            if con.delay:
                delay_slot[con.dst] = new_slot()
        extra_slot: dict[tuple[str, str], int] = {}
        for _, cname, port in system.records:
            c = comps[cname]
            if isinstance(c, FMUComponent) and port in c.input_ports and (cname, port) not in system.inbound:
                extra_slot[(cname, port)] = new_slot()
        self.bus = (c_double * nslots[0])()
        ns["bus"] = self.bus
        ns["rec"] = recorder.buf
        ns["h"] = self.h
        ns["t0"] = self.t0

        def src_slot(dst: tuple[str, str]) -> int:
            con = system.inbound[dst]
            return delay_slot[dst] if con.delay else slot[con.src]

        def src_expr(dst: tuple[str, str]) -> str | None:
            con = system.inbound.get(dst)
            if con is None:
                return None
            s = f"bus[{delay_slot[dst] if con.delay else slot[con.src]}]"
            if con.factor != 1.0:
                s = f"{con.factor!r} * {s}"
            if con.offset != 0.0:
                s = f"{s} + {con.offset!r}"
            return s

        idx = {n: i for i, n in enumerate(self.names)}
        computed: set[tuple[str, str]] = set()
        pushed: dict[str, set[str]] = {n: set() for n in self.names}
        body: list[str | _FmuOp] = []

        def ready(dst: tuple[str, str]) -> bool:
            con = system.inbound.get(dst)
            return con is not None and (con.delay or con.src in computed)

        def fmu_call(i: int, c: FMUComponent, fn: str, vr: str, n: int, vals: str) -> str:
            extra = f", {n}" if c.fmi3 else ""
            return f"s = {fn}{i}(c{i}, {vr}, {n}, {vals}{extra})"

        def check(i: int, what: str) -> str:
            return f"if s > 1: raise StepFailure({i}, {what!r}, s, t)"

        def push(cname: str, inputs: list[str], tag: str) -> list[str]:
            c = comps[cname]
            i = idx[cname]
            if not inputs:
                return []
            ns[f"vi{i}_{tag}"] = c.vr_array(inputs)
            ns[f"ui{i}_{tag}"] = (c_double * len(inputs))()
            lines = [f"ui{i}_{tag}[{j}] = {src_expr((cname, p))}" for j, p in enumerate(inputs)]
            setter = "fmi3SetFloat64" if c.fmi3 else "fmi2SetReal"
            pushed[cname].update(inputs)
            reads = {src_slot((cname, p)) for p in inputs}
            return [_FmuOp(i, "set", setter, f"vi{i}_{tag}", f"ui{i}_{tag}", len(inputs), lines, reads)]

        for gi, (cname, plist) in enumerate(groups):
            c = comps[cname]
            i = idx[cname]
            if isinstance(c, FMUComponent):
                todo = [p for p in c.input_ports if p not in pushed[cname] and ready((cname, p))]
                body += push(cname, todo, f"g{gi}")
                ns[f"vo{i}_g{gi}"] = c.vr_array(plist)
                ns[f"po{i}_g{gi}"] = ctypes.cast(
                    byref(self.bus, slot[(cname, plist[0])] * 8), POINTER(c_double)
                )
                getter = "fmi3GetFloat64" if c.fmi3 else "fmi2GetReal"
                ks = [slot[(cname, p)] for p in plist]
                ns[f"names{i}_g{gi}"] = tuple(zip(ks, plist, strict=True))
                body.append(
                    _FmuOp(i, "get", getter, f"vo{i}_g{gi}", f"po{i}_g{gi}", len(plist), writes=set(ks),
                           names=f"names{i}_g{gi}")
                )
            elif isinstance(c, ScalarBlock):
                body.append(f"bus[{slot[(cname, plist[0])]}] = cout{i}(t)")
            else:
                inputs = list(c.inputs)
                for j, p in enumerate(inputs):
                    if ready((cname, p)) and p not in pushed[cname]:
                        body.append(f"bu{i}[{j}] = {src_expr((cname, p))}")
                        pushed[cname].add(p)
                body.append(f"r_ = bout{i}(t, bu{i})")
                outs = list(c.outputs)
                for p in plist:
                    body.append(f"bus[{slot[(cname, p)]}] = r_[{outs.index(p)}]")
            computed.update((cname, p) for p in plist)

        # 2. remaining inputs (ZOH over the step) and block updates
        for cname in self.names:
            c = comps[cname]
            i = idx[cname]
            if isinstance(c, FMUComponent):
                todo = [p for p in c.input_ports if p not in pushed[cname] and (cname, p) in system.inbound]
                body += push(cname, todo, "z")
            elif isinstance(c, ScalarBlock):
                e = src_expr((cname, "y")) or "0.0"
                body.append(f"cupd{i}(t, {e})")
            else:
                for j, p in enumerate(c.inputs):
                    if p not in pushed[cname] and (cname, p) in system.inbound:
                        body.append(f"bu{i}[{j}] = {src_expr((cname, p))}")
                body.append(f"bupd{i}(t, bu{i})")
        for (cname, port), k in extra_slot.items():
            c = comps[cname]
            i = idx[cname]
            ns[f"vx{i}_{k}"] = c.vr_array([port])
            ns[f"px{k}"] = ctypes.cast(byref(self.bus, k * 8), POINTER(c_double))
            body.append(_FmuOp(i, "get", "get input", f"vx{i}_{k}", f"px{k}", 1, writes={k}))

        # 3. record
        # column-major buffer: column j of row r is rec[j * capacity + r]
        cap = recorder.capacity
        rec = ["rec[r] = t"]
        for j, (_, cname, port) in enumerate(system.records, 1):
            c = comps[cname]
            i = idx[cname]
            if (cname, port) in slot:
                expr = f"bus[{slot[(cname, port)]}]"
            elif (cname, port) in extra_slot:
                expr = f"bus[{extra_slot[(cname, port)]}]"
            elif port in ports(c)[0]:
                expr = src_expr((cname, port)) or "0.0"
            else:  # a controller signal
                sv = c.signal_values
                ns[f"sigarr{i}"] = sv  # keep the numpy array alive under the ctypes view
                ns[f"sig{i}"] = (c_double * len(sv)).from_address(sv.ctypes.data)
                expr = f"sig{i}[{c.signal_names.index(port)}]"
            rec.append(f"rec[{j * cap} + r] = {expr}")
        rec.append("r += 1")
        delays = [f"bus[{k}] = bus[{slot[system.inbound[dst].src]}]" for dst, k in delay_slot.items()]

        # 4. doStep
        steps: list[str | _FmuOp] = []
        for cname in self.names:
            c = comps[cname]
            i = idx[cname]
            if isinstance(c, FMUComponent):
                steps.append(_FmuOp(i, "do", "fmi3DoStep" if c.fmi3 else "fmi2DoStep"))

        # Co-Simulation FMUs' consecutive calls -> one executor run each; the rest -> ctypes/Python lines
        self.runs: list[list[_FmuOp]] = []

        def lower(items: list[str | _FmuOp]) -> list[str]:
            out: list[str] = []
            run: list[_FmuOp] = []

            def flush() -> None:
                if run:
                    k = len(self.runs)
                    self.runs.append(list(run))
                    out.extend(x for op in run for x in op.lines)
                    out.append(f"if (s := do{run[0].comp}(run{k})) >= 0: failed_({k}, s, t)")
                    run.clear()

            for it in items:
                if isinstance(it, str):
                    flush()
                    out.append(it)
                    continue
                c = comps[self.names[it.comp]]
                if c.kind == "me":
                    flush()
                    out.extend(me_lines(it, c))
                    continue
                # a run holds one component, and a set whose values come from a get of this run
                # must wait for it: the buffer lines of a run are executed before the run
                if run and (run[0].comp != it.comp or it.reads & set().union(*(o.writes for o in run))):
                    flush()
                run.append(it)
            flush()
            return out

        def me_lines(op: _FmuOp, c: FMUComponent) -> list[str]:
            i = op.comp
            if op.kind == "do":
                return [f"s = do{i}(t, h)", check(i, op.what)]
            fn = "set" if op.kind == "set" else "get"
            lines = op.lines + [fmu_call(i, c, fn, op.vr, op.n, op.vals), check(i, op.what)]
            if op.names:
                # one test for the whole group: x * 0.0 is 0.0 for finite x, NaN for NaN/inf; the
                # slow path (also taken if the sum overflows) tests the outputs one by one
                total = " + ".join(f"bus[{k}]" for k, _ in ns[op.names])
                lines.append(f"if ({total}) * 0.0 != 0.0: nonfinite({i}, {op.names}, t)")
            return lines

        body_lines, step_lines = lower(body), lower(steps)
        self.body, self.rec, self.delays, self.steps = body_lines, rec, delays, step_lines
        ns["info_"] = (ctypes.c_int * 3)()
        ns["th_"] = (c_double * 2)(0.0, self.h)  # the executor's t and h; t is stored once per step

        def failed_(k: int, j: int, t: float) -> None:
            """Raise the StepFailure of op j of executor run k (what the per-call checks raised)."""
            info = ns["info_"]
            op = self.runs[k][j]
            s, why = info[0], info[1]
            if why == native.FAIL_NONFINITE:
                slot_k, port = ns[op.names][info[2]]
                raise StepFailure(op.comp, f"non-finite output {port} ({self.bus[slot_k]})", 0, t)
            if why == native.FAIL_TERMINATE:
                raise StepFailure(op.comp, "fmi3DoStep: terminateSimulation", s, t)
            raise StepFailure(op.comp, op.what, s, t)

        ns["failed_"] = failed_
        self.slot = slot
        self.source = ""

    def bind(self) -> None:
        """Bind the instantiated FMUs' handles and functions and the blocks' methods; compile the loop."""
        ns = self.ns
        for i, cname in enumerate(self.names):
            c = self.system.components[cname]
            if isinstance(c, FMUComponent):
                if c.kind == "me":
                    ns[f"c{i}"], ns[f"set{i}"], ns[f"get{i}"] = c.handle, c.raw_set, c.raw_get
                    ns[f"do{i}"] = c.do_step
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
        self.run_steps: Callable[[int, int, int], int] = ns["run_steps"]
        self.final_point: Callable[[int, int], int] = ns["final_point"]

    def _ops(self, run: list[_FmuOp]) -> ctypes.Array:
        """The executor's op array of one run (its buffers stay alive in ``ns``)."""
        ns = self.ns
        ops = (native.Op * len(run))()
        for o, op in zip(ops, run, strict=True):
            c = self.system.components[self.names[op.comp]]
            base = {"set": native.SET2, "get": native.GET2, "do": native.DO2}[op.kind]
            o.kind = base + (3 if c.fmi3 else 0)
            o.fn = ctypes.cast({"set": c.raw_set, "get": c.raw_get, "do": c.raw_do}[op.kind], c_void_p)
            o.inst = c.handle
            o.check_finite = bool(op.names)
            if op.kind != "do":
                o.vr = ctypes.addressof(ns[op.vr])
                o.n = op.n
                o.vals = ctypes.cast(ns[op.vals], POINTER(c_double))
            elif c.fmi3:
                flags, last = (ctypes.c_bool * 3)(), c_double()
                self._keep += [flags, last]
                o.out3 = ctypes.cast(flags, POINTER(ctypes.c_bool))
                o.last3 = ctypes.pointer(last)
        return ops

    def _source(self) -> str:
        names = sorted(k for k in self.ns if k not in ("StepFailure",))
        # bind everything as default arguments: locals, not globals, in the loop
        head = ", ".join(f"{n}={n}" for n in names)
        k = self.k
        rec = self.rec if k == 1 else [f"if n % {k} == 0:"] + ["    " + x for x in self.rec]

        def indent(lines: list[str], d: int) -> list[str]:
            return [" " * d + x for x in lines]

        src = [
            f"def run_steps(n0, n1, r, {head}):",
            "    n = n0",
            "    try:",
            "        for n in range(n0, n1):",
            "            t = t0 + n * h",
        ]
        if self.runs:
            src.append("            th_[0] = t")
        src += indent(self.body + rec + self.delays + self.steps, 12)
        src += [
            "    except BaseException as e_:",
            "        e_.cosim_rows = r",
            "        e_.cosim_step = n",
            "        raise",
            "    return r",
            "",
        ]
        src += [f"def final_point(n, r, {head}):", "    t = t0 + n * h", "    try:"]
        if self.runs:
            src.append("        th_[0] = t")
        src += indent(self.body + [x for x in self.rec], 8)
        src += [
            "    except BaseException as e_:",
            "        e_.cosim_rows = r",
            "        e_.cosim_step = n",
            "        raise",
            "    return r",
            "",
        ]
        return "\n".join(src)


def describe_failure(system: System, names: list[str], exc: StepFailure) -> str:
    """The failure in words, ending with the FMU's own log messages."""
    cname = names[exc.comp]
    c = system.components[cname]
    status = STATUS.get(exc.status, exc.status)
    what = exc.what if exc.what.startswith("non-finite") else f"{exc.what} returned {status}"
    log = c.last_log() if isinstance(c, FMUComponent) else ""
    return f"component {cname!r} at t = {exc.t:.9g} s: {what}{log or '; the FMU logged nothing.'}"
