"""How a run ended: :class:`RunResult` (kept free of the run loop's imports, so ``import cosim`` is fast)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass
class RunResult:
    """How a run ended and where its folder is (``cosim.simulate``, ``cosim run``).

    Attributes
    ----------
    status : str
        ``"ok"``, ``"failed"`` (an FMU or block error, NaN), ``"interrupted"``
        (Ctrl-C, SIGTERM), ``"timed out"``, ``"crashed"`` (the process died; its folder recovered) or
        ``"terminated"`` (an FMU asked to end the simulation, terminateSimulation: a normal end, rows
        up to the last communication point kept).
    out_dir : pathlib.Path
        The run folder: ``signals.parquet`` and ``run.json``.
    message : str
        Why the run did not end ``"ok"`` (empty when it did).
    wall_time : float
        Wall-clock seconds of the simulation loop.
    steps : int
        Communication steps done.
    signum : int or None
        The signal that ended the run's process, when it died of one.
    """

    status: str  # "ok" | "terminated" | "failed" | "interrupted" | "timed out" | "crashed" (isolated path)
    out_dir: Path
    message: str
    wall_time: float
    steps: int
    signum: int | None = None

    def signals(self, columns: list[str] | None = None):
        """The recorded signals as a pandas DataFrame (``time`` + one column per ``[record]`` alias).

        Parameters
        ----------
        columns : list of str, optional
            Only these columns; default all.

        Returns
        -------
        pandas.DataFrame
            What the run recorded, up to its end or failure.
        """
        from cosim.engine.output.recorder import read_parquet  # a finished run: its signals.parquet

        return read_parquet(self.out_dir, columns).to_pandas()
