"""The two kinds of failure a user meets, and what the CLI does with them.

``UserError``: bad input (scenario, FMU file, variable name, option).  The CLI
prints its message, no traceback, and exits 2.

``SimulationError``: the simulation itself failed (an FMU returned error or
discard, produced NaN, crashed).  The CLI prints the message and exits 1; the
results simulated so far are already on disk.
"""


class UserError(Exception):
    """Bad input; the message names the file, table/key or variable and what to do."""


class SimulationError(Exception):
    """A run failed while simulating; the message carries the FMU's own log."""
