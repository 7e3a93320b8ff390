"""The step plan as data: one list of typed instructions per part of a communication step.

``cosim.engine.step.plan`` builds these once from a :class:`cosim.engine.model.system.System` (see its module
docstring for the four parts of a step); every consumer reads the same objects:

- the Python backend (``cosim.engine.step.plan.Plan``) renders each instruction as Python source and
  compiles one loop (:meth:`Instruction.python` -- the instructions know their own lines);
- the C backend (``cosim.engine.step.native_loop.NativePlan``) lowers each instruction to one ``ins_t``
  of ``c/loop.c`` (no text between the two: it dispatches on the instruction's type);
- the crash-owner map (``signals.where`` and the crash log's ``plan lines``) and the block checks
  (``cosim.engine.step.blockcheck``) read :attr:`Instruction.comp` and :attr:`Instruction.method`.

Operands name where a value lives: a bus slot (:class:`Bus`, Float64 outputs and delay slots), a
block's input vector (:class:`BlockIn`), a planned buffer of the plan's namespace (:class:`Buf`: an
FMU's input buffer or a typed output buffer), a controller signal (:class:`Sig`) or a constant.
A :class:`Value` is an operand through the connection's SSP linear transformation (eq. of the SSP
standard: ``factor * x + offset``), an exact conversion to a double and an integer cast.

Both backends implement :class:`Backend`: ``run_steps``, ``final_point``, ``engine``, ``close``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Protocol, runtime_checkable


# --- operands ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Bus:
    """Slot ``k`` of the signal bus (one double per Float64 output, delay and extra input slot).

    Parameters
    ----------
    k : int
        Index of the slot in the bus (``bus[k]``).
    """

    k: int

    def python(self) -> str:
        """The operand as a Python expression of the generated loop."""
        return f"bus[{self.k}]"


@dataclass(frozen=True)
class BlockIn:
    """Element ``j`` of block ``comp``'s input vector ``u`` (what ``output(t, u)`` / ``update(t, u)`` get).

    Parameters
    ----------
    comp : int
        Index of the block among the system's components (the plan's ``names`` order).
    j : int
        Index into the block's input vector (the order of its ``inputs``).
    """

    comp: int
    j: int

    def python(self) -> str:
        """The operand as a Python expression of the generated loop."""
        return f"bu{self.comp}[{self.j}]"


@dataclass(frozen=True)
class Buf:
    """Element ``j`` of the planned buffer ``name`` (an FMU's input buffer, a typed output buffer).

    Parameters
    ----------
    name : str
        The buffer's name in the plan's namespace (e.g. ``ui0_a``, a ctypes array or a list).
    j : int
        Index of the element in the buffer.
    """

    name: str
    j: int = 0

    def python(self) -> str:
        """The operand as a Python expression of the generated loop."""
        return f"{self.name}[{self.j}]"


@dataclass(frozen=True)
class Sig:
    """Signal ``m`` of controller block ``comp`` (``signal_values``, updated in place by its law).

    Parameters
    ----------
    comp : int
        Index of the block among the system's components.
    m : int
        Index of the signal in the block's ``signal_names`` / ``signal_values``.
    """

    comp: int
    m: int

    def python(self) -> str:
        """The operand as a Python expression of the generated loop."""
        return f"sig{self.comp}[{self.m}]"


@dataclass(frozen=True)
class Const:
    """A constant (an unconnected input reads 0.0).

    Parameters
    ----------
    x : float
        The value (default 0.0).
    """

    x: float = 0.0

    def python(self) -> str:
        """The operand as a Python expression of the generated loop."""
        return repr(self.x)


Operand = Bus | BlockIn | Buf | Sig | Const


@dataclass(frozen=True)
class Value:
    """``src`` as an input receives it: ``float()`` if converted, ``factor * x + offset``, then ``cast``.

    ``cast`` is ``(name, lo, hi)``: the connection's rounding into an integer input of range [lo, hi]
    (``cosim.engine.step.plan._CASTS``).  A String or Binary value is passed as it is (``plain``).

    Parameters
    ----------
    src : Bus, BlockIn, Buf, Sig or Const
        Where the source value lives.
    factor : float
        The connection's SSP factor (1.0: none).
    offset : float
        The connection's SSP offset (0.0: none).
    to_float : bool
        Convert the source to a double first (a non-Float64 source into a Float64 input: exact).
    cast : tuple of (str, int, int) or None
        ``(name, lo, hi)``: round with the connection's ``cast`` (``"round"``, ``"floor"``,
        ``"ceil"``, ``"trunc"``) into the integer range [lo, hi]; None: no cast.
    """

    src: Operand
    factor: float = 1.0
    offset: float = 0.0
    to_float: bool = False
    cast: tuple[str, int, int] | None = None

    def python(self) -> str:
        """The value as a Python expression (the same text, operation for operation, as the C loop's)."""
        s = self.src.python()
        if self.to_float:
            s = f"float({s})"
        if self.factor != 1.0:
            s = f"{self.factor!r} * {s}"
        if self.offset != 0.0:
            s = f"{s} + {self.offset!r}"
        if self.cast is not None:
            name, lo, hi = self.cast
            s = f"cast_{name}({s}, {lo}, {hi})"
        return s


# --- instructions -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Instruction:
    """Base of the instructions: ``comp`` is the component called (-1: none), ``method`` what of it."""

    @property
    def comp(self) -> int:
        """Index of the component this instruction calls (crash attribution), -1 if none."""
        return -1

    @property
    def method(self) -> str:
        """The block method called, for messages (``"output(t, u)"``), or ``""``."""
        return ""

    def python(self) -> list[str]:
        """The instruction's lines of the generated Python loop."""
        raise NotImplementedError


@dataclass(frozen=True)
class Move(Instruction):
    """``dst = value``: an input set from its source, a delay slot copied, a block output unpacked.

    Parameters
    ----------
    dst : Bus, BlockIn, Buf, Sig or Const
        Where the value is stored (in practice a bus slot, a block input or a buffer element).
    value : Value
        The value stored.
    """

    dst: Operand
    value: Value

    def python(self) -> list[str]:
        """``dst = value``."""
        return [f"{self.dst.python()} = {self.value.python()}"]


@dataclass(frozen=True)
class Exec(Instruction):
    """Executor run ``run`` of FMU ``component`` (``cosim.engine.step.native``): its planned FMI calls.

    ``via`` is the plan's name of the run function: ``"do"`` (a Co-Simulation FMU, every call) or
    ``"ex"`` (a Model-Exchange FMU's calls of the non-Float64 types).

    Parameters
    ----------
    run : int
        Index of the executor run in the plan's ``runs`` (the FMI calls made by one call).
    component : int
        Index of the FMU among the system's components.
    via : str
        ``"do"`` or ``"ex"``, as above.
    """

    run: int
    component: int
    via: str = "do"

    @property
    def comp(self) -> int:
        """The FMU called."""
        return self.component

    def python(self) -> list[str]:
        """The executor call and the failure check."""
        i, k = self.component, self.run
        return [f"if (s := {self.via}{i}(run{k})) >= 0: failed_({k}, s, t)"]


@dataclass(frozen=True)
class MeCall(Instruction):
    """A Model-Exchange FMU's Float64 call or integration step, as ctypes/Python lines (Python only).

    Parameters
    ----------
    component : int
        Index of the FMU among the system's components.
    lines : tuple of str
        The lines of the generated Python loop, unindented.
    """

    component: int
    lines: tuple[str, ...]

    @property
    def comp(self) -> int:
        """The FMU called."""
        return self.component

    def python(self) -> list[str]:
        """The planned lines."""
        return list(self.lines)


@dataclass(frozen=True)
class BlockCall(Instruction):
    """Base of the calls of block ``block``: names it (``comp``) and the method called (``method``).

    Parameters
    ----------
    block : int
        Index of the block among the system's components.
    """

    block: int
    called: ClassVar[str] = ""

    @property
    def comp(self) -> int:
        """The block called."""
        return self.block

    @property
    def method(self) -> str:
        """The method called, as the block protocol writes it."""
        return self.called


@dataclass(frozen=True)
class ScalarOut(BlockCall):
    """``bus[slot] = output_scalar(t)`` of a one-input one-output block (``ScalarBlock``).

    Parameters
    ----------
    block : int
        Index of the block among the system's components.
    slot : int
        The bus slot of the block's output.
    """

    slot: int
    called: ClassVar[str] = "output(t)"

    def python(self) -> list[str]:
        """The call."""
        return [f"bus[{self.slot}] = cout{self.block}(t)"]


@dataclass(frozen=True)
class ScalarUpdate(BlockCall):
    """``update_scalar(t, value)`` of a ``ScalarBlock`` (e.g. the adaptive law, eqs. (16)-(18)).

    Parameters
    ----------
    block : int
        Index of the block among the system's components.
    value : Value
        The block's one input, as it receives it.
    """

    value: Value
    called: ClassVar[str] = "update(t, y)"

    def python(self) -> list[str]:
        """The call."""
        return [f"cupd{self.block}(t, {self.value.python()})"]


@dataclass(frozen=True)
class BlockOut(BlockCall):
    """``y = output(t, u)`` of block ``block``; ``outs`` lists (bus slot, index into y) to keep.

    Parameters
    ----------
    block : int
        Index of the block among the system's components.
    outs : tuple of (int, int)
        ``(k, m)`` for each output used: ``bus[k] = y[m]``.
    n : int
        The block's number of outputs: ``y`` must hold exactly ``n`` values at every step.
    """

    outs: tuple[tuple[int, int], ...]
    n: int
    called: ClassVar[str] = "output(t, u)"

    def python(self) -> list[str]:
        """The call unpacked into the used outputs' slots (``o_`` for the others).

        Unpacking checks the count at every step for no more than indexing costs (a ``ValueError``
        "too many values to unpack" becomes the block's failure in ``cosim.engine.step.blockcheck``).
        """
        i = self.block
        slot = dict((m, k) for k, m in self.outs)
        targets = [f"bus[{slot[m]}]" if m in slot else "o_" for m in range(self.n)]
        return [f"{', '.join(targets)}, = bout{i}(t, bu{i})"]


@dataclass(frozen=True)
class BlockUpdate(BlockCall):
    """``update(t, u)`` of block ``block`` at the end of the communication step.

    Parameters
    ----------
    block : int
        Index of the block among the system's components.
    """

    called: ClassVar[str] = "update(t, u)"

    def python(self) -> list[str]:
        """The call."""
        return [f"bupd{self.block}(t, bu{self.block})"]


@dataclass(frozen=True)
class Every(Instruction):
    """``body`` only at every ``m``-th master step (a component with its own, longer step).

    Parameters
    ----------
    m : int
        The component's step in master steps (``n % m == 0`` runs the body).
    body : tuple of Instruction
        The component's instructions.
    """

    m: int
    body: tuple[Instruction, ...]

    @property
    def comp(self) -> int:
        """The component of the body."""
        return next((x.comp for x in self.body if x.comp >= 0), -1)

    def python(self) -> list[str]:
        """``if n % m == 0:`` and the body, indented."""
        return [f"if n % {self.m} == 0:", *("    " + x for ins in self.body for x in ins.python())]


@dataclass(frozen=True)
class Exchange(Instruction):
    """The Jacobi exchange (``[run] schedule = "jacobi"``): ``moves`` at every step but the first.

    Parameters
    ----------
    moves : tuple of Move
        Each connection's source copied into its delay slot.
    """

    moves: tuple[Move, ...]

    def python(self) -> list[str]:
        """``if n:`` and the moves, indented."""
        return ["if n:", *("    " + x for m in self.moves for x in m.python())]


@dataclass(frozen=True)
class BinaryFill(Instruction):
    """Element ``j`` of an fmi3SetBinary buffer: the value's bytes and size (Python only).

    Parameters
    ----------
    buf : str
        Name of the value buffer (``c_char_p`` array) in the plan's namespace.
    sizes : str
        Name of the size buffer (``c_size_t`` array) in the plan's namespace.
    j : int
        Index of the element in both buffers.
    value : Value
        The bytes set.
    """

    buf: str
    sizes: str
    j: int
    value: Value

    def python(self) -> list[str]:
        """The bytes object and its size into the buffers."""
        j = self.j
        return [f"b_ = {self.value.python()}", f"{self.buf}[{j}] = b_", f"{self.sizes}[{j}] = len(b_)"]


@dataclass(frozen=True)
class BinaryCopy(Instruction):
    """Element ``j`` of an fmi3GetBinary result copied into a bytes object at once (Python only).

    Parameters
    ----------
    got : str
        Name of the list of bytes objects that receives the copy (the value read by the plan).
    buf : str
        Name of the pointer buffer fmi3GetBinary filled.
    sizes : str
        Name of the size buffer fmi3GetBinary filled.
    j : int
        Index of the element in the three.
    """

    got: str
    buf: str
    sizes: str
    j: int

    def python(self) -> list[str]:
        """The copy (the FMU's pointer is valid only until its next call)."""
        j = self.j
        return [f"{self.got}[{j}] = string_at_({self.buf}[{j}] or 0, {self.sizes}[{j}])"]


@dataclass(frozen=True)
class Pace(Instruction):
    """Wait for step ``n``'s wall-clock deadline (``[run] realtime``, :mod:`cosim.engine.step.pacing`).

    The first instruction of every step of a paced run (and of the final point); a run that is not
    paced has none.  Both backends call ``cosim_pace(state, n)`` of ``c/pace.c``.
    """

    def python(self) -> list[str]:
        """The pacer's call through ctypes."""
        return ["pace_fn_(pace_, n)"]


@dataclass(frozen=True)
class RecordTime(Instruction):
    """Column 0 of the row: ``t``."""

    def python(self) -> list[str]:
        """The store."""
        return ["rec[r] = t"]


@dataclass(frozen=True)
class Record(Instruction):
    """Column ``column`` of the row (element ``offset + r`` of the recorder's buffer): ``value``.

    ``store`` is the recorder's storage of the column: ``"f"`` float64, ``"i"`` int64, ``"u"``
    uint64, ``"s"`` / ``"b"`` a code of its string / binary table.

    Parameters
    ----------
    column : int
        Index of the column (from 1; column 0 is the time).
    offset : int
        Where the column starts in the recorder's buffer (``column * cap``, cap rows per column).
    value : Value
        The value recorded.
    store : str
        ``"f"``, ``"i"``, ``"u"``, ``"s"`` or ``"b"``, as above.
    """

    column: int
    offset: int
    value: Value
    store: str = "f"

    def python(self) -> list[str]:
        """The store into the buffer view of the column's storage."""
        buf = {"f": "rec", "i": "reci", "u": "recu", "s": "reci", "b": "reci"}[self.store]
        expr = self.value.python()
        if self.store == "s":
            expr = f"strcode_({expr})"
        elif self.store == "b":
            expr = f"bincode_({expr})"
        return [f"{buf}[{self.offset} + r] = {expr}"]


@dataclass(frozen=True)
class RowDone(Instruction):
    """The row is complete: ``r += 1``."""

    def python(self) -> list[str]:
        """The increment."""
        return ["r += 1"]


@dataclass
class StepProgram:
    """The four parts of a step (body: outputs, exchange, inputs and updates; record; delays; doSteps).

    ``record`` runs at every ``k``-th step (``[run] record_every``) and at the final point, which runs
    ``body`` and ``record`` only.

    Parameters
    ----------
    body : list of Instruction
        Outputs, exchange, inputs and block updates, in evaluation order.
    record : list of Instruction
        The writes of one row.
    delays : list of Instruction
        Each delayed connection's source copied into its slot, for the next step.
    steps : list of Instruction
        The doStep of every FMU.
    """

    body: list[Instruction] = field(default_factory=list)
    record: list[Instruction] = field(default_factory=list)
    delays: list[Instruction] = field(default_factory=list)
    steps: list[Instruction] = field(default_factory=list)

    def parts(self) -> list[list[Instruction]]:
        """The parts in loop.c's order: body, record, delays, doSteps."""
        return [self.body, self.record, self.delays, self.steps]


@runtime_checkable
class Backend(Protocol):
    """What the run loop (``cosim.engine.run``) needs of a compiled plan, Python or native.

    ``engine`` is ``"python"`` or ``"native"`` (run.json); ``pacer`` the real-time pacer (None: not
    paced; its statistics go to run.json); after ``bind()``, ``run_steps(n0, n1, r)``
    runs steps n0 .. n1 - 1 and returns the rows recorded, ``final_point(n, r)`` evaluates and
    records the last point; ``close()`` is called once when the run ends normally.

    Parameters
    ----------
    self, *args, **kwargs
        The signature ``typing.Protocol`` gives every protocol's ``__init__``: a protocol is not
        instantiated (``Backend()`` raises TypeError), each backend has its own constructor.

    Attributes
    ----------
    engine : str
        ``"python"`` or ``"native"``.
    names : list of str
        The component names; an instruction's ``comp`` indexes this list.
    """

    engine: str
    names: list[str]
    pacer: object   # the run's cosim.engine.step.pacing.Pacer ([run] realtime), or None

    def bind(self) -> None:
        """Bind the instantiated FMUs and compile."""

    def run_steps(self, n0: int, n1: int, r: int) -> int:
        """Steps ``n0 .. n1 - 1``; the rows after them.

        Parameters
        ----------
        n0, n1 : int
            The first step and the one after the last (step n starts at t = t0 + n h).
        r : int
            The rows recorded so far (the next row's index).
        """

    def final_point(self, n: int, r: int) -> int:
        """Outputs and record of the final point ``n``; the rows after it.

        Parameters
        ----------
        n : int
            The number of steps run: the final point is t = t0 + n h.
        r : int
            The rows recorded so far (the next row's index).
        """

    def close(self) -> None:
        """The run ended: release what the backend holds outside the process (files)."""
