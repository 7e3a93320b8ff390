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
lookups, no dict access and no allocation per step.  Each FMI status is
checked; error/discard or a non-finite output stops the run with the FMU's
own log message.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from ctypes import POINTER, byref, c_double
from typing import Any

from cosim.blocks import ControllerBlock
from cosim.fmu import STATUS, FMUComponent
from cosim.recorder import Recorder
from cosim.system import System, ports


class StepFailure(Exception):
    """Raised inside the compiled loop; carries where and why."""

    def __init__(self, comp: int, what: str, status: int, t: float) -> None:
        super().__init__(comp, what, status, t)
        self.comp, self.what, self.status, self.t = comp, what, status, t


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
        body: list[str] = []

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
            lines += [fmu_call(i, c, "set", f"vi{i}_{tag}", len(inputs), f"ui{i}_{tag}"), check(i, setter)]
            pushed[cname].update(inputs)
            return lines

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
                body.append(fmu_call(i, c, "get", f"vo{i}_g{gi}", len(plist), f"po{i}_g{gi}"))
                body.append(check(i, getter))
                # one test for the whole group: x * 0.0 is 0.0 for finite x, NaN for NaN/inf; the
                # slow path (also taken if the sum overflows) tests the outputs one by one
                ks = [slot[(cname, p)] for p in plist]
                total = " + ".join(f"bus[{k}]" for k in ks)
                ns[f"names{i}_g{gi}"] = tuple(zip(ks, plist, strict=True))
                body.append(f"if ({total}) * 0.0 != 0.0: nonfinite({i}, names{i}_g{gi}, t)")
            elif isinstance(c, ControllerBlock):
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
            elif isinstance(c, ControllerBlock):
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
            body.append(fmu_call(i, c, "get", f"vx{i}_{k}", 1, f"px{k}"))
            body.append(check(i, "get input"))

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
                sv = c.ctrl.signal_values
                ns[f"sigarr{i}"] = sv  # keep the numpy array alive under the ctypes view
                ns[f"sig{i}"] = (c_double * len(sv)).from_address(sv.ctypes.data)
                expr = f"sig{i}[{c.signal_names.index(port)}]"
            rec.append(f"rec[{j * cap} + r] = {expr}")
        rec.append("r += 1")
        delays = [f"bus[{k}] = bus[{slot[system.inbound[dst].src]}]" for dst, k in delay_slot.items()]

        # 4. doStep
        steps: list[str] = []
        for cname in self.names:
            c = comps[cname]
            i = idx[cname]
            if isinstance(c, FMUComponent):
                if c.kind == "me":
                    steps.append(f"s = do{i}(t, h)")
                elif c.fmi3:
                    steps.append(f"s = do{i}(c{i}, t, h, True, *da{i})")
                else:
                    steps.append(f"s = do{i}(c{i}, t, h, 1)")
                steps.append(check(i, "fmi3DoStep" if c.fmi3 else "fmi2DoStep"))
                if c.fmi3 and c.kind == "cs":
                    steps.append(
                        f"if term{i}.value: raise StepFailure({i}, 'fmi3DoStep: terminateSimulation', s, t)"
                    )
        self.body, self.rec, self.delays, self.steps = body, rec, delays, steps
        self.slot = slot
        self.source = ""

    def bind(self) -> None:
        """Bind the instantiated FMUs' handles and functions and the blocks' methods; compile the loop."""
        ns = self.ns
        for i, cname in enumerate(self.names):
            c = self.system.components[cname]
            if isinstance(c, FMUComponent):
                ns[f"c{i}"], ns[f"set{i}"], ns[f"get{i}"] = c.handle, c.raw_set, c.raw_get
                ns[f"do{i}"] = c.do_step if c.kind == "me" else c.raw_do
                if c.fmi3:
                    ns[f"da{i}"], ns[f"term{i}"] = c.do_args, c.term
            elif isinstance(c, ControllerBlock):
                ns[f"cout{i}"], ns[f"cupd{i}"] = c.ctrl.output, c.ctrl.update
            else:
                ns[f"bout{i}"], ns[f"bupd{i}"] = c.output, c.update
                ns[f"bu{i}"] = [0.0] * len(c.inputs)
        self.source = self._source()
        exec(compile(self.source, "<cosim step plan>", "exec"), ns)
        self.run_steps: Callable[[int, int, int], int] = ns["run_steps"]
        self.final_point: Callable[[int, int], int] = ns["final_point"]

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
