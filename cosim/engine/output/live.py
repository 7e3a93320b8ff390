"""Reading a run folder's signals, also while its run is going (issue 28, the live view).

A live run's rows reach the disk as complete record batches of the Arrow IPC stream
``signals.arrows`` (``cosim.engine.output.recorder``: a batch every ``capacity`` rows and at least
once a second of wall time).  :class:`StreamFollower` reads that stream message by message from
where it stopped; a message the writer has not finished is left for the next poll (the file only
grows, and every message says its own length), so a reader never sees a torn batch and what it
returns is a prefix of the run's final ``signals.parquet`` (the same batches, in order).  The
rows of ``signals.tail`` (written in place by the loop) are never read while the run is alive.

:func:`read_signals` is ``cosim.read_signals``: a finished folder's ``signals.parquet``; a live
run's rows so far; a folder left "running" by a dead process is recovered first (as every reader
does, ``runfolder.recover_if_dead``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pyarrow as pa

from cosim.engine.output import runfolder
from cosim.engine.output.names import RUN_JSON, SIGNALS, STREAM
from cosim.engine.output.recorder import read_parquet, select


class StreamFollower:
    """The complete record batches of a growing Arrow IPC stream file, read incrementally.

    Parameters
    ----------
    path : path-like
        The stream (``signals.arrows``).  It may not exist yet; :meth:`poll` then finds nothing.

    Notes
    -----
    The file is kept open once found: when the run ends and the recorder removes the stream (after
    ``signals.parquet`` is in place), the follower still reads it to its end.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.schema: pa.Schema | None = None
        self.batches: list[pa.RecordBatch] = []
        self.rows = 0
        self._src: pa.OSFile | None = None
        self._pos = 0  # byte offset of the first message not read yet

    def poll(self) -> int:
        """Read the messages completed since the last call; return the number of new rows."""
        if self._src is None:
            try:
                self._src = pa.OSFile(str(self.path), "rb")
            except (FileNotFoundError, OSError):
                return 0
        new = 0
        while True:
            self._src.seek(self._pos)
            try:
                msg = pa.ipc.read_message(self._src)
            except (EOFError, pa.ArrowInvalid, OSError):  # not written yet (or the end-of-stream mark)
                break
            if msg is None:
                break
            if msg.type == "schema":
                self.schema = pa.ipc.read_schema(msg)
            elif self.schema is not None and msg.type == "record batch":
                batch = pa.ipc.read_record_batch(msg, self.schema)
                self.batches.append(batch)
                new += batch.num_rows
            self._pos = self._src.tell()
        self.rows += new
        return new

    def table(self) -> pa.Table | None:
        """The rows read so far as one table (None before the schema is on disk)."""
        if self.schema is None:
            return None
        return pa.Table.from_batches(self.batches, schema=self.schema)

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._src is not None:
            self._src.close()
            self._src = None

    def __enter__(self) -> StreamFollower:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def is_live(folder: str | os.PathLike) -> bool:
    """True when a run is writing ``folder`` now: run.json says "running" and a live process holds its lock.

    Parameters
    ----------
    folder : path-like
        A run folder.
    """
    folder = Path(folder)
    return runfolder.read_run_json(folder).get("status") == "running" and runfolder.is_locked(folder)


def live_table(folder: str | os.PathLike) -> pa.Table | None:
    """The rows a live run has flushed so far (its stream's complete batches); None without a stream.

    Parameters
    ----------
    folder : path-like
        A run folder whose run is going (:func:`is_live`).
    """
    with StreamFollower(Path(folder) / STREAM) as f:
        f.poll()
        return f.table()


def _empty(folder: Path) -> pa.Table:
    """A live run's table before its first flush: ``time`` and the recorded aliases, no rows."""
    record = (runfolder.read_run_json(folder).get("scenario", {}) or {}).get("record", {}) or {}
    return pa.table({c: pa.array([], pa.float64()) for c in ["time", *record]})


def read_table(path: str | os.PathLike, columns: list[str] | None = None) -> tuple[pa.Table, bool]:
    """A run folder's signals (or a ``signals.parquet``'s) as an Arrow table, and whether its run is live.

    A live run gives the rows flushed so far; a folder a dead process left ``"running"`` is
    recovered first; otherwise ``signals.parquet`` is read.

    Parameters
    ----------
    path : path-like
        A run folder or its ``signals.parquet``.
    columns : list of str, optional
        Only these columns (``time`` and the recorded aliases); default all.

    Raises
    ------
    UserError
        No signals there, a column not recorded, or the file cannot be read.
    """
    p = Path(path)
    in_folder = p.name == SIGNALS and (p.parent / RUN_JSON).is_file()  # a running folder's file to come
    folder = p if p.is_dir() else (p.parent if in_folder else None)
    f = p / SIGNALS if p.is_dir() else p
    if p.is_dir() and not (p / RUN_JSON).is_file() and not f.is_file() and runfolder.is_locked(p):
        return select(pa.table({"time": pa.array([], pa.float64())}), columns, f), True  # a run starting
    if folder is not None:
        if is_live(folder):
            table = live_table(folder)
            if table is None and not f.is_file():  # the recorder is not open yet (the run is setting up)
                table = _empty(folder)
            if table is not None:
                return select(table, columns, f), True
            # else the run has just ended: the stream is gone and signals.parquet is whole
        else:
            runfolder.recover_if_dead(folder)
    return read_parquet(p, columns), False


def read_signals(path: str | os.PathLike, columns: list[str] | None = None) -> Any:
    """The recorded signals of a run folder (or of a ``signals.parquet`` file) as a pandas DataFrame.

    Parameters
    ----------
    path
        A run folder or its ``signals.parquet``.  While the folder's run is going: the rows it has
        flushed so far (about once a second of wall time), a prefix of what the finished run holds.
    columns
        Only these columns (``time`` and the recorded aliases); default all.

    Returns
    -------
    pandas.DataFrame
        ``time`` and one column per recorded alias, one row per recorded point.
    """
    return read_table(path, columns)[0].to_pandas()
