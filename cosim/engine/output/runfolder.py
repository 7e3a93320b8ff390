"""The run folder: the one module that names, writes, locks and recovers its files.

A run folder holds ``run.json`` (the scenario, status, message, provenance),
``signals.parquet`` and, while a run is going, the recorder's working files
``signals.arrows`` / ``signals.tail``, the isolated child's ``crash.log`` and
the lock file ``.cosim.lock``.  Their names are the constants below and
nowhere else.

* Every JSON file is written atomically (:func:`write_json_atomic`): a reader
  sees the old file or the whole new one, never half, also on a full disk.
* :class:`FolderLock` is an ``fcntl.flock`` on the lock file, held by the
  process that writes the folder; a second run into the same folder exits 2
  naming the folder and the holder's PID.  The kernel drops the lock when
  its holder dies, however it dies, so "running" without a holder means dead.
* :func:`recover_run` turns the folder of a dead run into a normal one (status
  ``crashed``, ``interrupted`` or ``timed out``) from what reached the disk;
  :func:`recover_if_dead` does that for any reader that finds such a folder.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import functools
import json
import math
import os
import platform
import re
import signal
import sys
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

from cosim.engine.errors import SimulationError, UserError, disk_error  # noqa: F401 - re-exported

# the file names of a run folder (one place: cosim.engine.output.names), re-exported as this module's
from cosim.engine.output.names import (  # noqa: F401
    RUN_JSON,
    SIGNALS,
    STREAM,
    STREAM_SUFFIX,
    STRINGS,
    STRINGS_SUFFIX,
    TAIL,
    TAIL_SUFFIX,
)
from cosim.engine.output.result import RunResult

#: the native run loop's crash-attribution cell next to signals.parquet (cosim.engine.step.native_loop)
WHERE_SUFFIX = ".where"


def native_component(signals: Path) -> str | None:
    """The component the native run loop was calling when the process died (from ``signals.where``:
    an int64, then the component names one per line), or None."""
    try:
        data = Path(signals).with_suffix(WHERE_SUFFIX).read_bytes()
    except OSError:
        return None
    if len(data) < 8:
        return None
    i = int.from_bytes(data[:8], "little", signed=True)
    names = data[8:].decode(errors="replace").split("\n")
    return names[i] if 0 <= i < len(names) else None

#: faulthandler's native traceback of a crashed child (first lines: which component was being called)
CRASH_LOG = "crash.log"
#: the lock file (hidden: a finished folder lists run.json and signals.parquet only)
LOCK = ".cosim.lock"
#: signals meaning the process crashed in native code (as opposed to being stopped from outside)
CRASH_SIGNALS = (signal.SIGSEGV, signal.SIGABRT, signal.SIGBUS, signal.SIGFPE, signal.SIGILL)

_PACKAGES = ("fmpy", "numpy", "scipy", "control", "pandas", "pyarrow", "pythonfmu")
_PLAN_LINES = "cosim plan lines: "
_COMPONENT = "cosim component: "
_PLAN_FRAME = re.compile(r'File "<cosim step plan>", line (\d+)')


def versions() -> dict[str, str]:
    """Python, platform and the versions of the packages a run depends on (for run.json).

    Read once per process (each lookup parses a package's METADATA: tens of ms in all) and
    inherited by forked children when the parent read them first (``isolate.warm_up``).
    """
    return dict(_versions())


@functools.lru_cache(maxsize=1)
def _versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for p in _PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            pass
    blas = _blas()
    if blas:
        out["blas"] = blas
    return out


def _blas() -> str:
    """The BLAS numpy calls and the kernels it chose (``openblas 0.3.31 Haswell``), or "".

    Part of what can make a run's bits: the adaptive law's set-up uses no BLAS, but θ*'s convex
    program and the identification of G0 do, and kernels for another CPU (or ``OPENBLAS_CORETYPE``)
    round their products differently in the last bit.  Two runs of such a scenario that differ in
    this entry may differ in their bits.
    """
    try:
        import numpy  # noqa: F401, PLC0415 - loads the BLAS whose kernels are asked for
        from threadpoolctl import threadpool_info  # noqa: PLC0415
    except ImportError:
        return ""
    libs = [" ".join(str(x) for x in (d.get("internal_api"), d.get("version"), d.get("architecture")) if x)
            for d in threadpool_info() if d.get("user_api") == "blas"]
    return ", ".join(libs)


# --- writing ---------------------------------------------------------------------------------------


def run_folder(scenario: Any, out_dir: str | os.PathLike | None = None) -> Path:
    """The run folder: ``out_dir``, else ``[run] output`` (relative to the current directory)."""
    return Path(out_dir if out_dir is not None else scenario.run["output"])


def scenario_identity(source: str) -> str:
    """What makes two runs "the same scenario": its file, as an absolute path (``<dict>`` as is).

    Parameters
    ----------
    source : str
        A scenario's source: a file path, or ``<...>`` when built in Python.
    """
    return source if source.startswith("<") else str(Path(source).resolve())


def refuse_other_scenario(folder: str | os.PathLike, source: str, name: str) -> None:
    """``UserError`` (exit 2) when ``folder`` holds a run of another scenario: it would be replaced.

    The same scenario file (or, built in Python, the same ``[run] name``) may rerun into its own
    folder: that is the quick iteration of ``--set`` changes.  The caller skips this check to
    overwrite (``cosim run --overwrite``, ``cosim.simulate(..., overwrite=True)``).

    Parameters
    ----------
    folder : path-like
        The run folder about to be written.
    source : str
        The scenario's source (file path or ``<dict>``).
    name : str
        The scenario's ``[run] name``.
    """
    meta = Path(folder) / RUN_JSON
    if not meta.is_file():
        return
    try:
        old = json.loads(meta.read_text())
    except (OSError, ValueError):
        return  # not a readable run: nothing of value to protect from this run's own files
    old_id = old.get("source_path") or scenario_identity(str(old.get("source", "<dict>")))
    old_name = (old.get("scenario", {}).get("run", {}) or {}).get("name")
    if old_id == scenario_identity(source) and (not old_id.startswith("<") or old_name == name):
        return
    raise UserError(
        f"--out {folder}: holds a run of another scenario ({old.get('source', '?')}, run {old_name!r}, "
        f"status {old.get('status', '?')}, started {old.get('started', '?')}); choose another folder, or "
        "replace it with --overwrite (in Python: overwrite=True)."
    )


def open_new(path: str | os.PathLike, mode: str = "w") -> Any:
    """A new file at ``path`` (whatever was there is unlinked first), never opened through a link.

    For the temporary files of atomic writes: a symbolic link planted under the name is removed,
    not followed, so its target is never written.

    Parameters
    ----------
    path : str or os.PathLike
        The file to create.
    mode : str, optional
        The mode of the returned file object (``"w"`` or ``"wb"``).

    Returns
    -------
    file object
        Open for writing; created exclusively with ``O_NOFOLLOW``.
    """
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    return os.fdopen(fd, mode)


def write_json_atomic(path: str | os.PathLike, obj: Any, indent: int = 2) -> None:
    """Write JSON so that a reader sees the old file or the whole new one, never half.

    The temporary file is removed whatever happens (a full disk raises the
    ``OSError`` after cleaning up).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    text = json.dumps(obj, indent=indent, default=str)
    try:
        with open_new(tmp) as f:
            f.write(text)
            f.flush()
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def jsonable(x: Any) -> Any:
    """Non-finite floats as strings ("inf", "nan"): run.json stays strict JSON."""
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    return x


def read_run_json(run_dir: str | os.PathLike) -> dict[str, Any]:
    """``run.json`` as a dict; ``{}`` when missing or unreadable."""
    try:
        doc = json.loads((Path(run_dir) / RUN_JSON).read_text())
    except (OSError, ValueError):
        return {}
    return doc if isinstance(doc, dict) else {}


#: blank space kept at the end of a "running" run.json: the final one can overwrite it on a full disk
_RESERVE = 16384


def write_run_json(run_dir: str | os.PathLike, doc: dict[str, Any]) -> None:
    """``run.json``, atomically, strict JSON (non-finite numbers as strings).

    A ``"running"`` record ends in blank space (JSON allows it) so that, when
    the disk is full at the end of the run and the atomic write finds no room,
    the final record overwrites it in place: the folder never stays "running".
    """
    path = Path(run_dir) / RUN_JSON
    doc = jsonable(doc)
    text = json.dumps(doc, indent=2)
    if doc.get("status") == "running":
        text += " " * _RESERVE + "\n"
    try:
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            with open_new(tmp) as f:
                f.write(text)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise
    except OSError as exc:
        if disk_error(exc, path) is None or not path.exists():
            raise
        data = text.encode()
        if len(data) > path.stat().st_size:
            raise
        fd = os.open(path, os.O_WRONLY)
        try:
            os.pwrite(fd, data, 0)
            os.ftruncate(fd, len(data))
        finally:
            os.close(fd)


def now() -> str:
    """The current UTC time, ISO 8601 to the second (run.json's time stamps)."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


#: the temporary files of this package's atomic writes in a run folder (``.run.json.<pid>.tmp``, ...)
_OUR_TMP = re.compile(r"\.(?:run\.json|signals\.parquet)\.\d+\.tmp")


def remove_working_files(run_dir: str | os.PathLike) -> None:
    """Remove what a previous run left in the folder (the caller holds its lock).

    Only this package's own files: the recorder's working files, ``crash.log`` and the atomic
    writes' temporary files (``.run.json.<pid>.tmp``; a user's ``.notes.tmp`` stays).  A folder
    without ``run.json`` that holds a file of a run folder's names (``signals.parquet``,
    ``crash.log``, ...) is not a run folder: ``UserError`` (exit 2) instead of overwriting it.
    """
    d = Path(run_dir)
    if not (d / RUN_JSON).is_file():  # not a run folder (yet): files with our names are the user's
        theirs = [n for n in (SIGNALS, CRASH_LOG, STREAM, TAIL, STRINGS) if os.path.lexists(d / n)]
        if theirs:
            raise UserError(
                f"--out {d}: the folder holds {theirs[0]} but no {RUN_JSON}, so it is not a run folder "
                f"and a run would overwrite that file; move it or choose another --out."
            )
    # unlinked, not opened: a symbolic link planted under one of these names goes, its target stays
    for name in (STREAM, TAIL, STRINGS, CRASH_LOG, "signals" + WHERE_SUFFIX):
        with contextlib.suppress(OSError):
            (d / name).unlink()
    for p in d.glob(".*.tmp"):
        if _OUR_TMP.fullmatch(p.name):
            with contextlib.suppress(OSError):
                p.unlink()


def remove_results(run_dir: str | os.PathLike, run_json: bool = True) -> None:
    """Remove the previous run's results (``signals.parquet``, and ``run.json`` unless told not to).

    A new run into the folder calls this as it starts: what the folder then holds is the new run's,
    also when the new run ends before it recorded anything.

    Parameters
    ----------
    run_dir : str or os.PathLike
        The run folder.
    run_json : bool, optional
        Remove ``run.json`` too (default True).
    """
    d = Path(run_dir)
    for name in (SIGNALS, *((RUN_JSON,) if run_json else ())):
        with contextlib.suppress(OSError):
            (d / name).unlink()


def file_id(path: str | os.PathLike) -> tuple[int, int, int] | None:
    """Which file ``path`` is (device, inode, mtime), or None: an atomic rewrite gives a new one.

    Parameters
    ----------
    path : str or os.PathLike
        The file (typically a run folder's ``run.json``).
    """
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_dev, st.st_ino, st.st_mtime_ns)


# --- the lock --------------------------------------------------------------------------------------


class FolderLock:
    """An exclusive ``flock`` on ``<folder>/.cosim.lock``; the file holds the holder's PID.

    The file is removed on release.  A process that opened the old file
    before that finds, once it holds the lock, that the path now names
    another file (or none) and tries again, so two holders are impossible.
    The descriptor is not inherited by child processes.
    """

    def __init__(self, folder: str | os.PathLike, what: str = "run folder") -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK
        self.what = what
        self.fd: int | None = None

    def acquire(self) -> FolderLock:
        """Take the folder's lock (``flock``), or raise UserError naming the folder and the holder's PID."""
        for _ in range(100):
            try:  # never through a symbolic link: a planted one would have us truncate its target
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o644)
            except OSError as exc:
                if exc.errno != errno.ELOOP:
                    raise
                raise UserError(
                    f"{self.what} {self.folder}: {self.path} is a symbolic link, not a lock file; "
                    "remove it (cosim writes no file of a run folder through a link)."
                ) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_pid(fd)
                os.close(fd)
                who = f"process {holder}" if holder else "another process"
                raise UserError(
                    f"{self.what} {self.folder} is in use by another cosim run ({who} holds "
                    f"{self.path}); wait for it to finish or choose another --out."
                ) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # released and removed under us: lock the new file
                os.close(fd)
                continue
            try:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
            except OSError:
                pass  # a full disk: the lock holds without the PID in it
            self.fd = fd
            return self
        raise UserError(f"{self.what} {self.folder}: cannot take the lock {self.path}")

    def release(self) -> None:
        """Give the lock back and remove the lock file (idempotent)."""
        fd, self.fd = self.fd, None
        if fd is None:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()
        os.close(fd)

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode().strip()
        return int(text) if text else None
    except (OSError, ValueError):
        return None


def is_locked(folder: str | os.PathLike) -> bool:
    """True when a live process holds the folder's lock."""
    path = Path(folder) / LOCK
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def prepare_folder(folder: str | os.PathLike) -> Path:
    """Create the run folder, with a message naming ``--out`` when it cannot be (exit 2)."""
    out = Path(folder)
    for p in (out, *out.parents):
        if p.exists() and not p.is_dir():
            raise UserError(
                f"--out {out}: {p} is a file, not a folder; choose another output folder."
            )
        if p.exists():
            break
    try:
        out.mkdir(parents=True, exist_ok=True)
    except PermissionError:
        raise UserError(f"--out {out}: permission denied; choose a folder you can write to.") from None
    except OSError as exc:
        raise UserError(f"--out {out}: cannot create the folder ({exc.strerror}).") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise UserError(f"--out {out}: the folder is not writable; choose a folder you can write to.")
    return out


@contextlib.contextmanager
def locked(folder: str | os.PathLike, what: str = "run folder") -> Iterator[Path]:
    """Create ``folder`` and hold its lock for the ``with`` block."""
    out = prepare_folder(folder)
    with FolderLock(out, what):
        yield out


# --- crash logs ------------------------------------------------------------------------------------


def plan_owners(plan: Any) -> dict[int, str]:
    """Line number of the compiled Python step plan -> the component that line calls.

    From the plan's own map of lines to instructions (``Plan.owners``); the native backend runs no
    generated lines (it names the component in ``signals.where``) and has none.
    """
    return {no: plan.names[ins.comp] for no, ins in plan.owners.items()}


def plan_line(plan: Any) -> str:
    """The crash log's line mapping plan lines to components."""
    return _PLAN_LINES + json.dumps(plan_owners(plan)) + "\n"


def component_line(name: str) -> str:
    """The crash log's line naming the component about to be called outside the plan (loading, probing)."""
    return _COMPONENT + name + "\n"


def crashed_component(log: Path) -> str | None:
    """The component whose call was running when the process died, from crash.log (or None)."""
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return None
    owners: dict[str, str] = {}
    current = None
    for line in text.splitlines():
        if line.startswith(_PLAN_LINES):
            try:
                owners = json.loads(line[len(_PLAN_LINES):])
            except ValueError:
                owners = {}
        elif line.startswith(_COMPONENT):
            current = line[len(_COMPONENT):].strip() or None
    m = _PLAN_FRAME.search(text)  # faulthandler prints the most recent call first
    if m and m.group(1) in owners:
        return owners[m.group(1)]
    return current


def signal_name(signum: int) -> str:
    """A signal's name (``SIGSEGV``), or ``signal N`` for an unknown number.

    Parameters
    ----------
    signum : int
        The signal number.
    """
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


# --- recovery --------------------------------------------------------------------------------------


def recover_run(
    run_dir: str | Path,
    signum: int | None = None,
    exit_code: int | None = None,
    wall_time: float | None = None,
    status: str = "crashed",
    reason: str | None = None,
) -> RunResult | None:
    """Make the folder of a run whose process died a normal run folder.

    What the recorder's working files hold (the complete batches of
    ``signals.arrows``, then the rows of ``signals.tail`` after them) becomes
    ``signals.parquet``; ``run.json`` gets ``status`` (default ``"crashed"``)
    and a message naming ``reason``, else the signal (``signum``) or exit code
    if known, the component whose FMU was being called (from ``crash.log``,
    written by the isolated child) and the time up to which results are kept.

    Parameters
    ----------
    run_dir
        The run folder.
    signum, exit_code
        How the process ended, if known (``-returncode`` of a child killed by a signal).
    wall_time
        The run's wall time, if known; default: from ``started`` to the last write.
    status, reason
        The status to record and what happened ("timed out after 5 s"); default: from the signal.

    Returns
    -------
    The run's result, or None when the folder is not that of a dead run (no
    working files and ``run.json`` not ``"running"``): nothing is changed then.
    A full disk does not make it raise: the message then says what could not
    be written.
    """
    from cosim.engine.output.recorder import recover_in_memory, recover_signals  # noqa: PLC0415 - pyarrow only when needed

    run_dir = Path(run_dir)
    signals = run_dir / SIGNALS
    working = [run_dir / STREAM, run_dir / TAIL]
    doc = read_run_json(run_dir)
    if doc.get("status") != "running" and not any(p.exists() for p in working):
        return None
    scen = doc.get("scenario", {})
    record = list(scen.get("record", {}))
    schema = None
    if record:
        import pyarrow as pa  # noqa: PLC0415

        schema = pa.schema([(c, pa.float64()) for c in ["time", *record]])
    disk = ""
    try:
        recover_signals(signals, schema)
    except OSError as exc:
        if disk_error(exc, signals) is None:
            raise
        for p in (run_dir.glob(f".{SIGNALS}.*.tmp")):
            with contextlib.suppress(OSError):
                p.unlink()
        try:  # no room next to the working files: swap them for the (smaller) Parquet file via memory
            recover_in_memory(signals, schema)
        except OSError as exc2:
            if disk_error(exc2, signals) is None:
                raise
            disk = f"; no space left on device while writing {signals}"
    t_last = _last_time(signals) if not disk else _last_time_working(run_dir, schema)
    run = scen.get("run", {})
    t0, h = float(run.get("start", 0.0)), run.get("step")
    steps = int(round((t_last - t0) / h)) if t_last is not None and h else 0
    log = run_dir / CRASH_LOG
    comp = crashed_component(log) or native_component(signals)  # the C loop notes its component
    signals.with_suffix(WHERE_SUFFIX).unlink(missing_ok=True)
    when = f"t ≈ {t_last:.9g} s" if t_last is not None else "the start, before the first recorded point"
    if reason is not None:
        what = f"{reason} at {when}"
    elif signum is not None and signum in [int(s) for s in CRASH_SIGNALS]:
        if comp is None:
            who = "native code"
        else:
            who = f"the FMU of component {comp!r}" if comp in doc.get("fmus", {}) else f"component {comp!r}"
        what = f"{who} crashed the process ({signal_name(signum)}) at {when}"
    elif signum is not None:
        what = f"the run process was killed by {signal_name(signum)} at {when}"
    elif exit_code is not None:
        what = f"the run process exited with code {exit_code} at {when}"
    else:
        what = f"the run process died at {when}"
    if disk:
        kept = f"the recorded rows are in {run_dir / STREAM} and {run_dir / TAIL}{disk}"
    elif t_last is not None:
        kept = f"results up to t = {t_last:.9g} s kept in {signals}"
    else:
        kept = "nothing was recorded"
    native = f" (native traceback in {log})" if has_traceback(log) else ""
    if not native:  # only our notes of which component was called: nothing for the vendor
        with contextlib.suppress(OSError):
            log.unlink()
    message = f"{what}; {kept}{native}"
    if wall_time is None:
        try:
            began = _dt.datetime.fromisoformat(doc["started"]).timestamp()
            wall_time = max(0.0, max(p.stat().st_mtime for p in run_dir.iterdir()) - began)
        except (KeyError, ValueError, OSError):
            wall_time = float("nan")
    doc.update(status=status, message=message, wall_time=wall_time, steps=steps)
    if (run_dir / LOCK).exists() and not is_locked(run_dir):  # the dead process's lock file
        with contextlib.suppress(OSError):
            (run_dir / LOCK).unlink()
    try:
        write_run_json(run_dir, doc)
    except OSError as exc:
        if disk_error(exc, run_dir / RUN_JSON) is None:
            raise
        message += f"; no space left on device while writing {run_dir / RUN_JSON}"
    return RunResult(status, run_dir, message, wall_time, steps, signum)


def has_traceback(log: Path) -> bool:
    """True when the crash log holds faulthandler's traceback (not just the component notes)."""
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return False
    return any(not ln.startswith((_PLAN_LINES, _COMPONENT)) and ln.strip() for ln in text.splitlines())


def _last_time(signals: Path) -> float | None:
    if not signals.exists():
        return None
    import pyarrow.parquet as pq  # noqa: PLC0415

    try:
        with pq.ParquetFile(signals) as f:  # not read_table: its dataset layer loads pandas
            times = f.read(columns=["time"]).column(0)
    except (OSError, ValueError):
        return None
    return float(times[-1].as_py()) if len(times) else None


def _last_time_working(run_dir: Path, schema: Any) -> float | None:
    """The last recorded time from the working files (when they could not be converted)."""
    from cosim.engine.output.recorder import read_stream, read_tail  # noqa: PLC0415

    found, batches = read_stream(run_dir / STREAM)
    last = float("nan")
    for b in batches:
        if b.num_rows:
            last = float(b.column(0)[-1].as_py())
    schema = found or schema
    if schema is not None:
        rest = read_tail(run_dir / TAIL, schema, last)
        if rest is not None:
            last = float(rest.column(0)[-1].as_py())
    return None if last != last else last


def recover_if_dead(run_dir: str | os.PathLike) -> RunResult | None:
    """Recover a folder left "running" by a process that is gone; None when there is nothing to do.

    Any reader of run folders calls this first (``cosim report``, a run into
    the folder, the sweep): a live run holds the lock and is left alone.
    """
    run_dir = Path(run_dir)
    doc = read_run_json(run_dir)
    if doc.get("status") != "running" and not (run_dir / STREAM).exists():
        return None
    try:
        lock = FolderLock(run_dir).acquire()
    except (UserError, OSError):
        return None  # alive (or not ours to write)
    try:
        return recover_run(run_dir)
    finally:
        lock.release()
