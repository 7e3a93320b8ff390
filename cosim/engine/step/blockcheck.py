"""Run-time checks of Python blocks around the compiled step plan, at almost no cost per step.

An FMU whose output is NaN or inf fails the run (the step plan checks every
FMU output); a Python block must fail it too, and so must one that returns the
wrong number or type of values.  Checking each call inside the hot loop would
cost microseconds per step, so :func:`guard` checks in three cheap places:

1. the first step runs through a copy of the plan whose block methods are
   wrapped: ``output`` must return one finite float per output port
   (:func:`cosim.engine.model.blocks.check_output`); at every later step the plan
   unpacks what ``output`` returned into exactly as many targets as the block has
   outputs (``BlockOut``), so a wrong count fails at the step it happens, for no
   more than the indexing it replaces;
2. after every chunk of steps, one vectorized ``isfinite`` over the recorded
   rows of block outputs and over the bus slots of every block output (a NaN
   that is not recorded also reaches the bus, and from there the FMUs);
3. an exception raised in a block's code (also ``SystemExit``: a block does not end the run's
   process) becomes a failure naming the
   component, the method, and the last frames of the user's own file.

Each becomes a :class:`cosim.engine.errors.StepFailure`, which the run reports
as failed (exit 1) with the rows recorded up to then kept.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from cosim.engine.errors import StepFailure
from cosim.engine.model.blocks import ScalarBlock, check_output, user_frames
from cosim.engine.step.instructions import BlockOut

#: the compiled step plan (cosim.engine.step.plan.Plan), which calls this module: not imported, so the two
#: modules form no cycle (tests/test_layers.py)
Plan = Any

PROTOCOL = "block protocol: cosim.engine.model.blocks"


def _wrap_output(plan: Plan, i: int, block: Any, scalar: bool) -> Callable:
    """``block``'s output method, checked: raise StepFailure on anything but finite floats."""
    name = type(block).__name__
    if scalar:
        fn = block.output_scalar

        def checked(t: float) -> float:
            x = fn(t)
            problem = check_output((x,), 1) if isinstance(x, float | int | np.floating) else (
                f"a float, got {type(x).__name__} {x!r:.60}")
            if problem:
                raise StepFailure(i, f"{name}.output(t) must return {problem} ({PROTOCOL})", 0, t)
            return x

        return checked
    fn = block.output
    outs = tuple(block.outputs)

    def checked_seq(t: float, u: list[float]) -> Any:
        r = fn(t, u)
        problem = check_output(r, len(outs))
        if problem:
            raise StepFailure(
                i, f"{name}.output(t, u) must return {problem} (outputs: {', '.join(outs)}; {PROTOCOL})", 0, t
            )
        return r

    return checked_seq


class _Guard:
    """The checked ``run_steps`` / ``final_point`` of a bound plan (see the module docstring)."""

    def __init__(self, plan: Plan, fast_steps: Callable, fast_final: Callable) -> None:
        from cosim.engine.fmi.fmu import FMUComponent  # noqa: PLC0415

        self.plan = plan
        self.fast_steps, self.fast_final = fast_steps, fast_final
        comps = plan.system.components
        blocks = {i: c for i, c in enumerate(comps.values()) if not isinstance(c, FMUComponent)}
        self.blocks = blocks
        self.first = bool(blocks)
        # the recorded columns and bus slots holding block outputs
        records = plan.system.records
        rec = np.frombuffer(plan.ns["rec"], dtype=np.float64)
        self.rec = rec.reshape(len(records) + 1, rec.size // (len(records) + 1))
        self.cols = [(j, cname, port) for j, (_, cname, port) in enumerate(records, 1)
                     if not isinstance(comps[cname], FMUComponent) and port in comps[cname].outputs]
        self.bus = np.frombuffer(plan.bus, dtype=np.float64)
        self.slots = [(k, cname, port) for (cname, port), k in plan.slot.items()
                      if not isinstance(comps[cname], FMUComponent)]
        self.slot_idx = np.array([k for k, _, _ in self.slots], dtype=np.intp)
        self.col_idx = np.array([j for j, _, _ in self.cols], dtype=np.intp)
        self.checked_steps = fast_steps
        if blocks:
            ns = dict(plan.ns)
            for i, c in blocks.items():
                if isinstance(c, ScalarBlock):
                    ns[f"cout{i}"] = _wrap_output(plan, i, c, True)
                else:
                    ns[f"bout{i}"] = _wrap_output(plan, i, c, False)
            exec(compile(plan.source, "<cosim step plan>", "exec"), ns)
            self.checked_steps = ns["run_steps"]

    def run_steps(self, n0: int, n1: int, r: int) -> int:
        r0 = r
        try:
            if self.first and n1 > n0:
                self.first = False
                r = self.checked_steps(n0, n0 + 1, r)
                n0 += 1
            if n1 > n0:
                r = self.fast_steps(n0, n1, r)
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # also a block's sys.exit() or its own BaseException: a failure
            raise self._from_exception(exc) from exc
        self._check(r0, r, n1)
        return r

    def final_point(self, n: int, r: int) -> int:
        r0 = r
        try:
            r = self.fast_final(n, r)
        except KeyboardInterrupt:
            raise
        except BaseException as exc:
            raise self._from_exception(exc) from exc
        self._check(r0, r, n)
        return r

    def _check(self, r0: int, r: int, n: int) -> None:
        """One vectorized isfinite over this chunk's recorded block outputs and the block output slots."""
        if self.col_idx.size and r > r0:
            chunk = self.rec[self.col_idx, r0:r]
            if not np.isfinite(chunk).all():
                bad = ~np.isfinite(chunk)
                row = int(np.flatnonzero(bad.any(axis=0))[0])
                j, cname, port = self.cols[int(np.flatnonzero(bad[:, row])[0])]
                t = float(self.rec[0, r0 + row])
                exc = StepFailure(self._index(cname), self._nonfinite(cname, port, chunk[self.cols.index(
                    (j, cname, port)), row]), 0, t)
                exc.cosim_rows = r0 + row + 1  # the data end with the first non-finite value
                exc.cosim_step = int(round((t - self.plan.t0) / self.plan.h))
                raise exc
        if self.slot_idx.size and not np.isfinite(self.bus[self.slot_idx]).all():
            k, cname, port = self.slots[int(np.flatnonzero(~np.isfinite(self.bus[self.slot_idx]))[0])]
            t = self.plan.t0 + (n - 1) * self.plan.h
            what = self._nonfinite(cname, port, self.bus[k]) + " (found at the end of a chunk of steps)"
            exc = StepFailure(self._index(cname), what, 0, t)
            exc.cosim_rows, exc.cosim_step = r, n
            raise exc

    def _blame_block(self, exc: Any) -> Any:
        """An FMU that failed on a non-finite input a block produced: the block is at fault, say so."""
        if exc.comp in self.blocks or not self.slot_idx.size:
            return exc
        bad = np.flatnonzero(~np.isfinite(self.bus[self.slot_idx]))
        if not bad.size:
            return exc
        k, cname, port = self.slots[int(bad[0])]
        failure = StepFailure(self._index(cname), self._nonfinite(cname, port, self.bus[k]), 0, exc.t)
        failure.cosim_rows = getattr(exc, "cosim_rows", 0)
        failure.cosim_step = getattr(exc, "cosim_step", 0)
        return failure

    def _index(self, cname: str) -> int:
        return self.plan.names.index(cname)

    def _nonfinite(self, cname: str, port: str, x: float) -> str:
        c = self.plan.system.components[cname]
        meth = "output(t)" if isinstance(c, ScalarBlock) else "output(t, u)"
        return f"non-finite output {port} ({x}) from {type(c).__name__}.{meth}; a block must return finite " \
               f"floats ({PROTOCOL})"

    def _from_exception(self, exc: BaseException) -> BaseException:
        """An exception raised in a block's code -> StepFailure naming the component and its frames."""
        if isinstance(exc, StepFailure):
            return self._blame_block(exc)
        # the instruction of the plan's line the exception went through (unpacking what a block's
        # output returned is part of its BlockOut instruction)
        owners = self.plan.owners
        call = None
        tb = exc.__traceback__
        while tb is not None:
            if tb.tb_frame.f_code.co_filename == "<cosim step plan>":
                call = owners.get(tb.tb_lineno, call)
            tb = tb.tb_next
        if call is None or call.comp not in self.blocks or not call.method:
            return exc
        i = call.comp
        c = self.blocks[i]
        n = getattr(exc, "cosim_step", 0)
        if _unpacking(exc) and isinstance(call, BlockOut):  # the plan's own check of what output returned
            outs = tuple(c.outputs)
            what = (f"{type(c).__name__}.{call.method} must return {len(outs)} value(s), one per output "
                    f"(outputs: {', '.join(outs)}): {exc} ({PROTOCOL})")
        else:
            what = (f"{type(c).__name__}.{call.method} raised {type(exc).__name__}: {exc}"
                    f"{user_frames(exc.__traceback__)}")
        failure = StepFailure(i, what, 0, self.plan.t0 + n * self.plan.h)
        failure.cosim_rows = getattr(exc, "cosim_rows", 0)
        failure.cosim_step = n
        return failure


def _unpacking(exc: BaseException) -> bool:
    """Whether ``exc`` is the step plan's unpacking of an output's result failing (not the block's code)."""
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    in_plan = tb is not None and tb.tb_frame.f_code.co_filename == "<cosim step plan>"
    return in_plan and isinstance(exc, ValueError | TypeError) and "unpack" in str(exc)


def guard(plan: Plan, fast_steps: Callable, fast_final: Callable) -> tuple[Callable, Callable]:
    """``run_steps`` and ``final_point`` of ``plan`` with the block checks of this module.

    A plan without Python blocks gets its compiled functions back unchanged.
    """
    g = _Guard(plan, fast_steps, fast_final)
    if not g.blocks:
        return fast_steps, fast_final
    return g.run_steps, g.final_point
