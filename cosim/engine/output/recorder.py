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

import contextlib
import ctypes
import io
import json
import mmap
import os
import signal
import threading
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from cosim.engine.errors import SimulationError, disk_error
from cosim.engine.output.names import SIGNALS, STREAM_SUFFIX, STRINGS_SUFFIX, TAIL_SUFFIX

#: above this many bytes of stream, a full disk leaves the working files as they are (see close())
_IN_MEMORY_MAX = 1 << 30


@contextlib.contextmanager
def _disk(path: Path) -> Iterator[None]:
    """A full disk while writing ``path`` becomes one SimulationError naming it."""
    try:
        yield
    except OSError as exc:
        err = disk_error(exc, path)
        if err is None:
            raise
        raise err from None


@contextlib.contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold SIGINT/SIGTERM back until the block is done, then deliver them (main thread only).

    A flush must write its batch *and* record that it did, or not write it:
    an interrupt between the two would make the final flush write the batch
    a second time.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []

    def hold(signum, frame):
        pending.append(signum)

    old = {s: signal.signal(s, hold) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        for s in dict.fromkeys(pending):
            signal.raise_signal(s)  # the restored handler runs now, after the state is consistent

#: FMI 3 port type -> (Arrow column type, storage in the 8-byte cells of the buffer: f = double,
#: i = int64, u = uint64, s = int64 code into the string table, b = the same for Binary values)
COLUMN_TYPES: dict[str, tuple[pa.DataType, str]] = {
    "Float64": (pa.float64(), "f"),
    "Float32": (pa.float32(), "f"),
    "Boolean": (pa.bool_(), "i"),
    "UInt64": (pa.uint64(), "u"),
    "String": (pa.string(), "s"),
    "Binary": (pa.binary(), "b"),
    **{t: (pa.int64(), "i") for t in ("Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64",
                                      "Enumeration")},
}


def _storage(field: pa.Field) -> str:
    t = field.type
    if pa.types.is_string(t):
        return "s"
    if pa.types.is_binary(t):
        return "b"
    if pa.types.is_uint64(t):
        return "u"
    if pa.types.is_integer(t) or pa.types.is_boolean(t):
        return "i"
    return "f"


#: numpy dtype of each fixed-width Arrow type a column may have
_NUMPY = {
    pa.float64(): np.float64, pa.float32(): np.float32,
    pa.int8(): np.int8, pa.int16(): np.int16, pa.int32(): np.int32, pa.int64(): np.int64,
    pa.uint8(): np.uint8, pa.uint16(): np.uint16, pa.uint32(): np.uint32, pa.uint64(): np.uint64,
}


def _from_numpy(x: np.ndarray, typ: pa.DataType) -> pa.Array:
    """``pa.array(x, type=typ)`` for numbers and booleans, from the array's own memory.

    ``pa.array`` imports pandas on its first call (to ask whether ``x`` is a pandas object):
    about a second of every run's start for a library the run never uses.  An integer that
    does not fit ``typ`` goes to ``pa.array``, which raises as it always did.
    """
    if pa.types.is_boolean(typ):
        bits = np.packbits(np.asarray(x, bool), bitorder="little")
        return pa.Array.from_buffers(typ, len(x), [None, pa.py_buffer(bits)])
    dtype = _NUMPY.get(typ)
    if dtype is None:
        return pa.array(x, type=typ)
    y = np.ascontiguousarray(x, dtype=dtype)
    if y.dtype.kind in "iu" and not np.array_equal(y, x):
        return pa.array(x, type=typ)
    return pa.Array.from_buffers(typ, len(y), [None, pa.py_buffer(y)])


def column_values(col: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """The values of a numeric column without nulls as a numpy array (float64 columns from their memory).

    ``Array.to_numpy`` imports pandas on its first call (about a second); a reader that wants two
    columns of a run (``cosim run``'s summary line) does not need it.  Other columns, or columns
    with nulls, go through ``to_numpy``.
    """
    chunks = col.chunks if isinstance(col, pa.ChunkedArray) else [col]
    parts = []
    for c in chunks:
        if c.type == pa.float64() and c.null_count == 0:
            parts.append(np.frombuffer(c.buffers()[1], np.float64, count=len(c), offset=8 * c.offset))
        else:
            parts.append(c.to_numpy(zero_copy_only=False))
    return np.concatenate(parts) if len(parts) != 1 else parts[0]


def _column(cells: np.ndarray, field: pa.Field, strings: list[str | bytes | None]) -> pa.Array:
    """One column from its 8-byte cells (a float64 array viewed as the column's storage)."""
    store = _storage(field)
    if store == "f":
        x = cells if pa.types.is_float64(field.type) else cells.astype(np.float32)
        return _from_numpy(x, field.type)
    ints = cells.view(np.uint64 if store == "u" else np.int64)
    if store in ("s", "b"):  # text: rare, pa.array (and its pandas import) is fine here
        return pa.array([strings[k] if 0 <= k < len(strings) else None for k in ints.tolist()], field.type)
    if pa.types.is_boolean(field.type):
        return _from_numpy(ints != 0, field.type)
    return _from_numpy(ints, field.type)


def _read_strings(path: Path) -> list[str | bytes | None]:
    """The string table of a run (code 0 is a missing string); Binary values are ``{"hex": ...}``."""
    out: list[str | bytes | None] = [None]
    try:
        with open(path, encoding="utf-8") as f:
            for line in f:
                if line.endswith("\n"):  # a torn last line (the writer died) is dropped
                    x = json.loads(line)
                    out.append(bytes.fromhex(x["hex"]) if isinstance(x, dict) else x)
    except (OSError, ValueError):
        pass
    return out


class Recorder:
    """Column ``time`` + one float64 column per alias, ending up in ``path`` (Parquet).

    Parameters
    ----------
    path
        The ``signals.parquet`` file; the working files are ``path`` with the
        suffixes ``.arrows`` (the stream) and ``.tail`` (the buffer).
    aliases
        Column names after ``time``, in order.
    types, units
        Per alias: the port's FMI 3 type (``COLUMN_TYPES``; default Float64) and unit (kept in the
        column's metadata as ``unit``).  Integer and Boolean values are stored exactly in the
        buffer's 8-byte cells through int64/uint64 views (``buf_i64``, ``buf_u64``), strings as
        codes of a string table (:meth:`string_code`).
    capacity
        Rows per buffer (and per Parquet row group).
    flush_every
        Wall-clock seconds after which :meth:`due` asks for a flush of a
        partly filled buffer.
    """

    def __init__(
        self,
        path: str | Path,
        aliases: list[str],
        capacity: int = 16384,
        flush_every: float = 1.0,
        types: list[str] | None = None,
        units: list[str | None] | None = None,
    ) -> None:
        self.path = Path(path)
        self.stream_path = self.path.with_suffix(STREAM_SUFFIX)
        self.tail_path = self.path.with_suffix(TAIL_SUFFIX)
        self.strings_path = self.path.with_suffix(STRINGS_SUFFIX)
        self.columns = ["time", *aliases]
        self.ncols = len(self.columns)
        self.capacity = int(capacity)
        self.flush_every = float(flush_every)
        types = ["Float64", *(types or ["Float64"] * len(aliases))]
        units = [None, *(units or [None] * len(aliases))]
        fields = []
        for c, t, u in zip(self.columns, types, units, strict=True):
            meta = {"unit": u} if u else None
            fields.append(pa.field(c, COLUMN_TYPES[t][0], metadata=meta))
        self.schema = pa.schema(fields)
        #: per column: how its cells are stored (f, i, u, s; ``COLUMN_TYPES``)
        self.storage = [COLUMN_TYPES[t][1] for t in types]
        self.strings: list[str | bytes | None] = [None]
        self._codes: dict[Any, int] = {None: 0}  # bytes of a string, ("b", bytes) of a Binary value
        self._strings_fd: int | None = None
        # new files, unlinked first: a symbolic link planted under a working file's name is never followed
        for p in (self.stream_path, self.tail_path, self.strings_path):
            p.unlink(missing_ok=True)
        # the stream (with its schema) first: a reader of the tail needs the column names
        with _disk(self.stream_path):
            self.sink: pa.OSFile | None = pa.OSFile(str(self.stream_path), "wb")
            self.writer: pa.ipc.RecordBatchStreamWriter | None = pa.ipc.new_stream(self.sink, self.schema)
            self.sink.flush()
        nbytes = self.capacity * self.ncols * 8
        with _disk(self.tail_path), self._cleanup_on_error():
            fd = os.open(self.tail_path, os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o644)
            try:
                # blocks allocated now: a full disk fails here, not as SIGBUS on a write into the map
                if hasattr(os, "posix_fallocate"):
                    os.posix_fallocate(fd, 0, nbytes)
                else:
                    os.ftruncate(fd, nbytes)
                self._map = mmap.mmap(fd, nbytes)  # MAP_SHARED: written pages belong to the file
            finally:
                os.close(fd)
        self.buf = (ctypes.c_double * (self.capacity * self.ncols)).from_buffer(self._map)
        self.buf_i64 = (ctypes.c_int64 * (self.capacity * self.ncols)).from_buffer(self._map)
        self.buf_u64 = (ctypes.c_uint64 * (self.capacity * self.ncols)).from_buffer(self._map)
        # column-major: each signal is one contiguous column, handed to Arrow without reshuffling
        self.view = np.frombuffer(self.buf, dtype=np.float64).reshape(self.ncols, self.capacity)
        # NaN times mark never-written rows (a reader of the tail stops at the first one)
        self.view[0, :] = np.nan
        self.rows = 0  # rows written to the stream so far
        self.last_time = float("-inf")  # time of the last row in the stream
        self.last_flush = time.perf_counter()

    @contextlib.contextmanager
    def _cleanup_on_error(self) -> Iterator[None]:
        """A recorder that could not be set up (a full disk) leaves no working files behind."""
        try:
            yield
        except BaseException:
            with contextlib.suppress(OSError):
                self.sink.close()
            self.writer = self.sink = None
            for p in (self.stream_path, self.tail_path):
                p.unlink(missing_ok=True)
            raise

    def string_code(self, value: bytes | None) -> int:
        """The code of a recorded string (an FMU's ``char *`` as bytes); a new one is appended to the table.

        The table file is written with ``os.write`` before the code is used, so it is on disk
        (page cache) whenever a row holding the code is, also when the process dies.
        """
        k = self._codes.get(value)
        if k is None:
            text = value.decode("utf-8", "replace")
            k = self._codes[value] = self._append(text, text)
        return k

    def binary_code(self, value: bytes) -> int:
        """The code of a recorded Binary value, in the same table as strings (as ``{"hex": ...}``)."""
        k = self._codes.get(("b", value))
        if k is None:
            k = self._codes[("b", value)] = self._append({"hex": value.hex()}, value)
        return k

    def _append(self, entry: str | dict, value: str | bytes) -> int:
        if self._strings_fd is None:
            self._strings_fd = os.open(self.strings_path,
                                       os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o644)
        os.write(self._strings_fd, (json.dumps(entry) + "\n").encode())
        self.strings.append(value)
        return len(self.strings) - 1

    def due(self) -> bool:
        """True when the last flush is more than ``flush_every`` seconds ago."""
        return time.perf_counter() - self.last_flush > self.flush_every

    def flush(self, nrows: int) -> None:
        """Append the first ``nrows`` buffered rows to the stream as one record batch.

        Idempotent: rows already in the stream (by time, which only grows) are
        skipped, so calling it again with the same ``nrows`` (the loop's final
        flush after an interrupted one) writes nothing twice.  Signals are
        held back while it runs (:func:`deferred_signals`).
        """
        self.last_flush = time.perf_counter()
        if nrows <= 0 or self.writer is None:
            return
        with deferred_signals():
            view, schema = self.view, self.schema
            times = view[0, :nrows]
            first = 0
            if times[0] <= self.last_time:
                first = int(np.searchsorted(times, self.last_time, side="right"))
            if first >= nrows:
                return
            # no copies: the batch is serialized into the file before write_batch returns
            arrays = [_column(view[j, first:nrows], schema.field(j), self.strings) for j in range(self.ncols)]
            with _disk(self.stream_path):
                self.writer.write_batch(pa.RecordBatch.from_arrays(arrays, schema=self.schema))
                self.sink.flush()
            self.rows += nrows - first
            self.last_time = float(times[nrows - 1])

    def close(self) -> None:
        """End the stream, convert it into ``path`` (Parquet) and remove the working files."""
        if self.writer is None:
            return
        writer, sink, self.writer, self.sink = self.writer, self.sink, None, None
        full = None
        try:
            with _disk(self.stream_path):
                writer.close()
        except SimulationError as exc:
            full = exc
        with contextlib.suppress(OSError):
            sink.close()
        if self._strings_fd is not None:
            os.close(self._strings_fd)
            self._strings_fd = None
        try:
            _, batches = read_stream(self.stream_path)
            with _disk(self.path):
                write_parquet(self.path, self.schema, batches, self.capacity)
        except SimulationError as exc:
            full = full or exc
            self._close_on_full_disk()
            raise full from None
        # the map stays valid (the compiled plan may still reference it) after the file is gone
        for p in (self.stream_path, self.tail_path, self.strings_path):
            p.unlink(missing_ok=True)
        if full is not None:
            raise full

    def _close_on_full_disk(self) -> None:
        """No room for signals.parquet next to the stream: build it in memory, then swap the files.

        The Parquet file is smaller than the stream and tail it replaces
        (compressed), so once they are gone it fits.  A stream too large for
        memory is left as it is (``recover_signals`` converts it once there is
        room again).
        """
        for p in self.path.parent.glob(f".{self.path.name}.*.tmp"):
            p.unlink(missing_ok=True)
        try:
            if self.stream_path.stat().st_size > _IN_MEMORY_MAX:
                return
        except OSError:
            return
        _, streamed = read_stream(self.stream_path)
        batches = [b for b in streamed if b.num_rows]
        last = float(batches[-1].column(0)[-1].as_py()) if batches else float("nan")
        rest = read_tail(self.tail_path, self.schema, last, self.strings)  # rows the failed flush missed
        if rest is not None:
            batches.append(rest)
        buf = io.BytesIO()
        write_parquet(buf, self.schema, batches, self.capacity)
        # truncated before they are removed: a descriptor the failed close left open, or the map
        # (numpy/ctypes views pin it), would keep their blocks; nothing reads them after the run's end
        for p in (self.stream_path, self.tail_path):
            with contextlib.suppress(OSError):
                os.truncate(p, 0)
            p.unlink(missing_ok=True)
        try:
            self.path.unlink(missing_ok=True)  # never written through a planted link
            with open(self.path, "wb") as f:
                f.write(buf.getbuffer())
        except OSError:  # still no room: put the rows back as a stream, which fitted before
            self.path.unlink(missing_ok=True)
            with contextlib.suppress(OSError), pa.OSFile(str(self.stream_path), "wb") as sink:
                with pa.ipc.new_stream(sink, self.schema) as w:
                    for b in batches:
                        w.write_batch(b)
            return
        self.strings_path.unlink(missing_ok=True)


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


def read_tail(
    path: Path, schema: pa.Schema, after: float, strings: list[str | bytes | None] | None = None
) -> pa.RecordBatch | None:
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
    strings = strings or [None]
    cols = [_column(view[j, :n].copy(), schema.field(j), strings) for j in range(ncols)]
    return pa.RecordBatch.from_arrays(cols, schema=schema)


def _dictionary_columns(schema: pa.Schema) -> list[str]:
    """The columns Parquet dictionary-encodes: text, bytes and integers, which repeat few values.

    Not floats: a recorded signal rarely repeats a value, so the writer built a hash table of every
    row group's values only to fall back to plain encoding; that was three quarters of the end of a
    run (paper_fig5, 100,001 rows x 11 columns: 0.25 s -> 0.07 s, and a 20 % smaller file).
    """
    return [f.name for f in schema if pa.types.is_string(f.type) or pa.types.is_binary(f.type)
            or pa.types.is_integer(f.type)]


def write_parquet(path: Path, schema: pa.Schema, batches: Iterable[pa.RecordBatch], capacity: int) -> int:
    """Write ``batches`` to ``path`` in row groups of ``capacity`` rows; return the row count.

    Each row group is one contiguous chunk, so the file's bytes depend only on
    the rows, not on how the stream was batched (a flush forced by wall time).
    """
    in_memory = isinstance(path, io.BytesIO)
    tmp = path if in_memory else path.with_name(f".{path.name}.{os.getpid()}.tmp")
    if not in_memory:  # a symbolic link planted under the temporary name is removed, not written through
        tmp.unlink(missing_ok=True)
    total = 0
    dictionary = _dictionary_columns(schema)
    with pq.ParquetWriter(tmp, schema, compression="zstd", use_dictionary=dictionary) as writer:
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
    if not in_memory:
        os.replace(tmp, path)
    return total


def recover_in_memory(path: str | Path, schema: pa.Schema | None = None) -> int | None:
    """:func:`recover_signals` when the disk has no room for the Parquet file next to the working files.

    The Parquet file is built in memory, the working files are truncated and
    removed, then it is written; if even that fails, the rows go back as a
    stream (which fitted before) and the ``OSError`` is raised.
    """
    path = Path(path)
    stream, tail = path.with_suffix(STREAM_SUFFIX), path.with_suffix(TAIL_SUFFIX)
    found, streamed = read_stream(stream)
    schema = found or schema
    if schema is None:
        return None
    batches = [b for b in streamed if b.num_rows]
    last = float(batches[-1].column(0)[-1].as_py()) if batches else float("nan")
    rest = read_tail(tail, schema, last, _read_strings(path.with_suffix(STRINGS_SUFFIX)))
    if rest is not None:
        batches.append(rest)
    capacity = (tail.stat().st_size // (8 * len(schema))) if tail.exists() else 16384
    buf = io.BytesIO()
    rows = write_parquet(buf, schema, batches, max(1, capacity))
    for p in (stream, tail, *path.parent.glob(f".{path.name}.*.tmp")):
        with contextlib.suppress(OSError):
            os.truncate(p, 0)
        p.unlink(missing_ok=True)
    try:
        path.unlink(missing_ok=True)  # never written through a planted link
        with open(path, "wb") as f:
            f.write(buf.getbuffer())
    except OSError:
        path.unlink(missing_ok=True)
        with contextlib.suppress(OSError), pa.OSFile(str(stream), "wb") as sink:
            with pa.ipc.new_stream(sink, schema) as w:
                for b in batches:
                    w.write_batch(b)
        raise
    path.with_suffix(STRINGS_SUFFIX).unlink(missing_ok=True)
    return rows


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
        # the rows after the last flush
        rest = read_tail(tail, schema, last, _read_strings(path.with_suffix(STRINGS_SUFFIX)))
        if rest is not None:
            yield rest

    rows = write_parquet(path, schema, batches(), max(1, capacity))
    # a conversion the dead process had begun leaves its temporary file
    for p in (stream, tail, path.with_suffix(STRINGS_SUFFIX), *path.parent.glob(f".{path.name}.*.tmp")):
        p.unlink(missing_ok=True)
    return rows


def read_parquet(path: str | os.PathLike, columns: list[str] | None = None) -> pa.Table:
    """A finished run's ``signals.parquet`` (``path``: the file or its run folder) as an Arrow table.

    Parameters
    ----------
    path : path-like
        A run folder or its ``signals.parquet``.
    columns : list of str, optional
        Only these columns (``time`` and the recorded aliases); default all.

    Raises
    ------
    UserError
        No such file, a column not recorded, or the file cannot be read as Parquet.
    """
    from cosim.engine.errors import UserError  # noqa: PLC0415

    p = Path(path)
    f = p / SIGNALS if p.is_dir() else p
    if not f.is_file():
        what = "no signals.parquet in this folder" if p.is_dir() else "no such file or run folder"
        raise UserError(f"{p}: {what} (give a run folder written by `cosim run` or cosim.simulate)")
    try:
        with pq.ParquetFile(f) as pf:  # not read_table: its dataset layer loads pandas
            select(pf.schema_arrow.empty_table(), columns, f)
            return pf.read(columns=columns)
    except UserError:
        raise
    except Exception as exc:  # pyarrow raises several types for a damaged file
        raise UserError(f"{f}: cannot be read as Parquet ({exc})") from None


def select(table: pa.Table, columns: list[str] | None, where: Path) -> pa.Table:
    """``table`` with only ``columns`` (all when None); ``UserError`` naming an unknown one.

    Parameters
    ----------
    table : pyarrow.Table
        Recorded signals.
    columns : list of str or None
        The columns wanted, in this order.
    where : Path
        The file named in the message.
    """
    from cosim.engine.errors import UserError  # noqa: PLC0415
    from cosim.engine.model.suggest import did_you_mean  # noqa: PLC0415

    if columns is None:
        return table
    names = table.schema.names
    missing = [c for c in columns if c not in names]
    if missing:
        raise UserError(f"{where}: no column {missing[0]!r}{did_you_mean(missing[0], names)}")
    return table.select(list(columns))
