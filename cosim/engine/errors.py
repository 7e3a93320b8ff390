"""The two kinds of failure a user meets, and what the CLI does with them.

``UserError``: bad input (scenario, FMU file, variable name, option).  The CLI
prints its message, no traceback, and exits 2.

``SimulationError``: the simulation itself failed (an FMU returned error or
discard, produced NaN, crashed).  The CLI prints the message and exits 1; the
results simulated so far are already on disk.
"""

import errno
import os
import re

#: C0 and C1 control characters and the bidirectional overrides: text from an FMU (its log, its
#: messages) must not drive the terminal (set its title, clear it, colour a fake verdict)
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")
_CONTROL_KEEP_LINES = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")


def printable(text: str, lines: bool = False) -> str:
    """``text`` with every control character escaped (``\\x1b``), so it prints as what it is.

    With ``lines``, newlines and tabs stay (a message of several lines); an FMU's log line keeps none.

    Parameters
    ----------
    text : str
        Text from outside (an FMU's log, a name from a file) about to be printed or stored.
    lines : bool, optional
        Keep newlines and tabs (default False: escape them too).

    Returns
    -------
    str
        The text with each other control character written as ``\\xNN`` (or ``\\uNNNN``).
    """
    pattern = _CONTROL_KEEP_LINES if lines else _CONTROL
    return pattern.sub(lambda m: f"\\x{ord(m.group()):02x}" if ord(m.group()) < 256
                       else f"\\u{ord(m.group()):04x}", text)


class UserError(Exception):
    """Bad input; the message names the file, table/key or variable and what to do."""


class SimulationError(Exception):
    """A run failed while simulating; the message carries the FMU's own log."""


class Terminated(Exception):
    """An FMU asked to end the simulation (``terminateSimulation``): a normal end, not a failure.

    Raised inside the step plan by an FMU's step: ``t`` is when a Model-Exchange FMU asked, or
    (``in_step``) the communication point whose Co-Simulation step asked.  The run ends with status
    ``"terminated"``, its rows up to the last communication point kept (CLI exit 0).
    """

    def __init__(self, component: str, t: float, in_step: bool = False) -> None:
        super().__init__(component, t, in_step)
        self.component, self.t, self.in_step = component, t, in_step


class StepFailure(Exception):
    """Raised inside the compiled step plan (``cosim.engine.step.plan``); carries where and why.

    The run turns it into status ``"failed"`` with a message naming the
    component (``comp`` is its index in the plan), what failed and when.
    """

    def __init__(self, comp: int, what: str, status: int, t: float) -> None:
        super().__init__(comp, what, status, t)
        self.comp, self.what, self.status, self.t = comp, what, status, t


def disk_error(exc: OSError, path: str | os.PathLike) -> SimulationError | None:
    """The one message of a full disk or quota, naming the file; None for other errors."""
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return SimulationError(f"no space left on device while writing {path}")
    return None


def missing_input(what: str, value: str, base: os.PathLike | str, named_by: str = "the scenario file") -> str:
    """The message for an input file that is not there: the absolute path tried, and the rule.

    The one rule of relative paths: an *input* a file names (an FMU, a model
    JSON, an SSP) is relative to the folder of that file; an *output* (``--out``,
    ``[run] output``) is relative to the folder the command runs in.  When the
    value would name an existing file from the current folder, the message
    says how to write it relative to ``base`` instead.

    Parameters
    ----------
    what : str
        What the file is (``"FMU file"``, ``"model JSON file"``).
    value : str
        The path as written.
    base : path-like
        The folder a relative path is resolved against.
    named_by : str
        The file that names it, for the message.
    """
    base = os.path.abspath(base)
    tried = os.path.normpath(os.path.join(base, value))
    msg = (f"{what} {value!r} does not exist: tried {tried} (a relative path is resolved against "
           f"the folder of {named_by}, {base})")
    here = os.path.abspath(value)
    if not os.path.isabs(value) and here != tried and os.path.exists(here):
        msg += f"; it exists relative to the current folder: write {os.path.relpath(here, base)!r}"
    return msg + "."
