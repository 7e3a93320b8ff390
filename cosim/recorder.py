"""Recorded signals: a preallocated columnar buffer streamed to Parquet row groups.

The master writes one row per recorded communication point straight into a
ctypes buffer (no allocation per step); every ``capacity`` rows the buffer
becomes one Parquet row group.  Memory stays flat on long runs, and whatever
was recorded before an error or Ctrl-C is flushed and the file closed
properly (``close`` runs in the master's ``finally``).
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq


class Recorder:
    """Column ``time`` + one float64 column per alias, written to ``path`` in row groups.

    Parameters
    ----------
    path
        The ``signals.parquet`` file.
    aliases
        Column names after ``time``, in order.
    capacity
        Rows per buffer (and per row group).
    """

    def __init__(self, path: str | Path, aliases: list[str], capacity: int = 16384) -> None:
        self.path = Path(path)
        self.columns = ["time", *aliases]
        self.ncols = len(self.columns)
        self.capacity = int(capacity)
        self.buf = (ctypes.c_double * (self.capacity * self.ncols))()
        # column-major: each signal is one contiguous column, handed to Arrow without reshuffling
        self.view = np.frombuffer(self.buf, dtype=np.float64).reshape(self.ncols, self.capacity)
        self.schema = pa.schema([(c, pa.float64()) for c in self.columns])
        self.writer: pq.ParquetWriter | None = pq.ParquetWriter(self.path, self.schema, compression="zstd")
        self.rows = 0  # rows written to the file so far

    def flush(self, nrows: int) -> None:
        """Write the first ``nrows`` buffered rows as one row group."""
        if nrows <= 0 or self.writer is None:
            return
        # copies: the buffer is overwritten by the next rows while the writer may still hold the arrays
        arrays = [pa.array(self.view[j, :nrows].copy()) for j in range(self.ncols)]
        self.writer.write_table(pa.Table.from_arrays(arrays, schema=self.schema), row_group_size=nrows)
        self.rows += nrows

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
