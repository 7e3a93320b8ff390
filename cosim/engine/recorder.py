"""Recorded signals, crash-safe: a file-backed columnar buffer, an Arrow IPC stream, then Parquet.

The master writes one row per recorded communication point straight into a
ctypes buffer (no allocation per step).  That buffer is a shared memory map
of the file ``signals.tail``, so the rows written since the last flush live
in the kernel's page cache and survive the process dying (a segfault in an
FMU, SIGKILL).  Every ``capacity`` rows, and at least every ``flush_every``
seconds of wall time (the run loop asks :meth:`Recorder.due`), the buffered
rows are appended as one record batch to the Arrow IPC *stream*
``signals.arrows``; a stream stays readable up to its last complete batch
whatever happens to the writer.

At a normal end (ok, failed, interrupted) :meth:`Recorder.close` converts the
stream into ``signals.parquet`` (row groups of ``capacity`` rows, zstd,
written to a temporary name and renamed, so a ``signals.parquet`` is always
whole) and removes the two working files.  After a crash,
:func:`recover_signals` does the same from what is on disk: the complete
batches of the stream, then the rows of the tail that come after them.
"""

from __future__ import annotations

import ctypes
import mmap
import os
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

#: Suffixes of the working files next to ``signals.parquet`` while a run is going.
STREAM_SUFFIX = ".arrows"
TAIL_SUFFIX = ".tail"


class Recorder:
    """Column ``time`` + one float64 column per alias, ending up in ``path`` (Parquet).

    Parameters
    ----------
    path
        The ``signals.parquet`` file; the working files are ``path`` with the
        suffixes ``.arrows`` (the stream) and ``.tail`` (the buffer).
    aliases
        Column names after ``time``, in order.
    capacity
        Rows per buffer (and per Parquet row group).
    flush_every
        Wall-clock seconds after which :meth:`due` asks for a flush of a
        partly filled buffer.
    """

    def __init__(
        self, path: str | Path, aliases: list[str], capacity: int = 16384, flush_every: float = 1.0
    ) -> None:
        self.path = Path(path)
        self.stream_path = self.path.with_suffix(STREAM_SUFFIX)
        self.tail_path = self.path.with_suffix(TAIL_SUFFIX)
        self.columns = ["time", *aliases]
        self.ncols = len(self.columns)
        self.capacity = int(capacity)
        self.flush_every = float(flush_every)
        self.schema = pa.schema([(c, pa.float64()) for c in self.columns])
        # the stream (with its schema) first: a reader of the tail needs the column names
        self.sink: pa.OSFile | None = pa.OSFile(str(self.stream_path), "wb")
        self.writer: pa.ipc.RecordBatchStreamWriter | None = pa.ipc.new_stream(self.sink, self.schema)
        self.sink.flush()
        nbytes = self.capacity * self.ncols * 8
        fd = os.open(self.tail_path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            os.ftruncate(fd, nbytes)
            self._map = mmap.mmap(fd, nbytes)  # MAP_SHARED: written pages belong to the file
        finally:
            os.close(fd)
        self.buf = (ctypes.c_double * (self.capacity * self.ncols)).from_buffer(self._map)
        # column-major: each signal is one contiguous column, handed to Arrow without reshuffling
        self.view = np.frombuffer(self.buf, dtype=np.float64).reshape(self.ncols, self.capacity)
        # NaN times mark never-written rows (a reader of the tail stops at the first one)
        self.view[0, :] = np.nan
        self.rows = 0  # rows written to the stream so far
        self.last_flush = time.perf_counter()

    def due(self) -> bool:
        """True when the last flush is more than ``flush_every`` seconds ago."""
        return time.perf_counter() - self.last_flush > self.flush_every

    def flush(self, nrows: int) -> None:
        """Append the first ``nrows`` buffered rows to the stream as one record batch."""
        self.last_flush = time.perf_counter()
        if nrows <= 0 or self.writer is None:
            return
        # no copies: the batch is serialized into the file before write_batch returns
        arrays = [pa.array(self.view[j, :nrows]) for j in range(self.ncols)]
        self.writer.write_batch(pa.RecordBatch.from_arrays(arrays, schema=self.schema))
        self.sink.flush()
        self.rows += nrows

    def close(self) -> None:
        """End the stream, convert it into ``path`` (Parquet) and remove the working files."""
        if self.writer is None:
            return
        self.writer.close()
        self.sink.close()
        self.writer = self.sink = None
        _, batches = read_stream(self.stream_path)
        write_parquet(self.path, self.schema, batches, self.capacity)
        # the map stays valid (the compiled plan may still reference it) after the file is gone
        for p in (self.stream_path, self.tail_path):
            p.unlink(missing_ok=True)


def read_stream(path: Path) -> tuple[pa.Schema | None, Iterator[pa.RecordBatch]]:
    """The schema and a lazy iterator over the complete record batches of an IPC stream file.

    Lazy so that converting a long run holds one row group in memory, not the
    whole run; a torn last message (the writer died mid-batch) is dropped.
    """
    try:
        src = pa.OSFile(str(path), "rb")
    except OSError:
        return None, iter(())
    try:
        reader = pa.ipc.open_stream(src)
    except (pa.ArrowInvalid, OSError):  # not even the schema made it to disk
        src.close()
        return None, iter(())

    def batches() -> Iterator[pa.RecordBatch]:
        try:
            while True:
                try:
                    yield reader.read_next_batch()
                except StopIteration:
                    return
                except (pa.ArrowInvalid, OSError):  # the writer died in the middle of a batch
                    return
        finally:
            src.close()

    return reader.schema, batches()


def read_tail(path: Path, schema: pa.Schema, after: float) -> pa.RecordBatch | None:
    """The rows of a tail buffer recorded after time ``after`` (NaN: none yet).

    The buffer holds the rows since the last flush at the front, then older
    rows (already in the stream) or never-written ones (time NaN); the valid
    rows are the leading run of finite times, strictly increasing and later
    than ``after``.
    """
    ncols = len(schema)
    try:
        raw = np.fromfile(path, dtype=np.float64)
    except OSError:
        return None
    if raw.size == 0 or raw.size % ncols:
        return None
    view = raw.reshape(ncols, raw.size // ncols)
    t = view[0]
    ok = np.isfinite(t)
    if after == after:
        ok &= t > after
    ok[1:] &= np.diff(t) > 0
    n = int(np.argmin(ok)) if not ok.all() else t.size
    if n == 0:
        return None
    return pa.RecordBatch.from_arrays([pa.array(view[j, :n].copy()) for j in range(ncols)], schema=schema)


def write_parquet(path: Path, schema: pa.Schema, batches: Iterable[pa.RecordBatch], capacity: int) -> int:
    """Write ``batches`` to ``path`` in row groups of ``capacity`` rows; return the row count.

    Each row group is one contiguous chunk, so the file's bytes depend only on
    the rows, not on how the stream was batched (a flush forced by wall time).
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    total = 0
    with pq.ParquetWriter(tmp, schema, compression="zstd") as writer:
        pending: list[pa.RecordBatch] = []
        npend = 0

        def emit(n: int) -> None:
            nonlocal pending, npend
            table = pa.Table.from_batches(pending, schema=schema)
            writer.write_table(table.slice(0, n).combine_chunks(), row_group_size=n)
            pending, npend = table.slice(n).to_batches(), npend - n

        for b in batches:
            if b.num_rows == 0:
                continue
            pending.append(b)
            npend += b.num_rows
            total += b.num_rows
            while npend >= capacity:
                emit(capacity)
        if npend:
            emit(npend)
    os.replace(tmp, path)
    return total


def recover_signals(path: str | Path, schema: pa.Schema | None = None) -> int | None:
    """Rebuild ``path`` (signals.parquet) from the working files a dead process left; return its rows.

    ``schema`` is used when the stream has none (the process died at once).
    Returns None when there is nothing to recover from.  The working files are
    removed once the Parquet file is written.
    """
    path = Path(path)
    stream, tail = path.with_suffix(STREAM_SUFFIX), path.with_suffix(TAIL_SUFFIX)
    if not stream.exists() and not tail.exists():
        return None
    found, streamed = read_stream(stream)
    schema = found or schema
    if schema is None:
        return None
    capacity = (tail.stat().st_size // (8 * len(schema))) if tail.exists() else 16384

    def batches() -> Iterator[pa.RecordBatch]:
        last = float("nan")
        for b in streamed:
            if b.num_rows:
                last = float(b.column(0)[-1].as_py())
            yield b
        rest = read_tail(tail, schema, last)  # the rows after the last flush
        if rest is not None:
            yield rest

    rows = write_parquet(path, schema, batches(), max(1, capacity))
    # a conversion the dead process had begun leaves its temporary file
    for p in (stream, tail, *path.parent.glob(f".{path.name}.*.tmp")):
        p.unlink(missing_ok=True)
    return rows


#: The signals file of a run folder.
SIGNALS = "signals.parquet"


def read_signals(path: str | os.PathLike, columns: list[str] | None = None):
    """The recorded signals of a run folder (or of a ``signals.parquet`` file) as a pandas DataFrame.

    Parameters
    ----------
    path
        A run folder or its ``signals.parquet``.
    columns
        Only these columns (``time`` and the recorded aliases); default all.

    Returns
    -------
    pandas.DataFrame
        ``time`` and one column per recorded alias, one row per recorded point.
    """
    from cosim.engine.errors import UserError
    from cosim.engine.suggest import did_you_mean

    p = Path(path)
    f = p / SIGNALS if p.is_dir() else p
    if not f.is_file():
        what = "no signals.parquet in this folder" if p.is_dir() else "no such file or run folder"
        raise UserError(f"{p}: {what} (give a run folder written by `cosim run` or cosim.simulate)")
    try:
        names = pq.read_schema(f).names
        missing = [c for c in columns or () if c not in names]
        if missing:
            raise UserError(f"{f}: no column {missing[0]!r}{did_you_mean(missing[0], names)}")
        return pq.read_table(f, columns=columns).to_pandas()
    except UserError:
        raise
    except Exception as exc:  # pyarrow raises several types for a damaged file
        raise UserError(f"{f}: cannot be read as Parquet ({exc})") from None
