"""FMU archives are untrusted input: check one before anything is extracted or loaded.

An FMU is a zip file from a vendor.  Before we unpack it or ``dlopen`` its
binary we refuse entries that would land outside the extraction folder
(``../x``, absolute paths, symbolic links), archives that carry no binary
for this platform, and zip bombs, with a message that says what is wrong and
what to do.

Zip-bomb limits (:func:`limits`), settable through the environment:

===============================  =========  ==========================================
variable                         default    refuses
===============================  =========  ==========================================
``COSIM_ARCHIVE_MAX_ENTRIES``    10000      more entries than this
``COSIM_ARCHIVE_MAX_BYTES``      4 GiB      more unpacked bytes in all (declared sizes)
``COSIM_ARCHIVE_MAX_ENTRY``      2 GiB      an entry unpacking to more than this
``COSIM_ARCHIVE_MAX_RATIO``      200        an entry over 1 MiB, or the archive, packed tighter
===============================  =========  ==========================================

The declared sizes are checked before anything is written; while extracting,
an entry that unpacks to more than it declared stops the extraction, and
the half-extracted folder is removed (exit 2, nothing left on disk).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING

from cosim.engine.errors import UserError

if TYPE_CHECKING:
    from fmpy.model_description import ModelDescription

_S_IFMT = 0o170000
_S_IFLNK = 0o120000


@dataclass(frozen=True)
class ArchiveInfo:
    """What a checked archive offers: its model description and runnable kinds."""

    path: Path
    model_description: ModelDescription
    fmi_version: str  # "2.0" or "3.0"
    kinds: tuple[str, ...]  # subset of ("cs", "me") that have a binary for this platform
    sha256: str


def binary_dir() -> dict[str, str]:
    """Platform folder names under ``binaries/`` for FMI 2 and FMI 3 on this machine."""
    import fmpy  # noqa: PLC0415 - fmpy (lxml, ~0.4 s) only when an FMU is read, not to parse a scenario

    return {"2": fmpy.platform, "3": fmpy.platform_tuple}


def _unsafe_entry(info: zipfile.ZipInfo) -> str | None:
    name = info.filename.replace("\\", "/")
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        return "an absolute path"
    if ".." in PurePosixPath(name).parts:
        return "a path leaving the archive ('..')"
    if (info.external_attr >> 16) & _S_IFMT == _S_IFLNK:
        return "a symbolic link"
    return None


#: zip-bomb limits for untrusted archives (FMUs, SSPs): a large plant FMU is tens of MB, these leave room
#: (defaults; the environment variables of the module doc override them, see limits())
MAX_ENTRIES = 10_000
MAX_TOTAL_BYTES = 4 << 30
MAX_ENTRY_BYTES = 2 << 30
MAX_RATIO = 200  # uncompressed / compressed, checked for entries over 1 MiB
_LIMIT_ENV = {
    "entries": ("COSIM_ARCHIVE_MAX_ENTRIES", MAX_ENTRIES),
    "total": ("COSIM_ARCHIVE_MAX_BYTES", MAX_TOTAL_BYTES),
    "entry": ("COSIM_ARCHIVE_MAX_ENTRY", MAX_ENTRY_BYTES),
    "ratio": ("COSIM_ARCHIVE_MAX_RATIO", MAX_RATIO),
}


def limits() -> dict[str, int]:
    """The zip-bomb limits in force: the defaults, or the environment's ``COSIM_ARCHIVE_MAX_*``."""
    out = {}
    for key, (var, default) in _LIMIT_ENV.items():
        text = os.environ.get(var)
        try:
            out[key] = int(text) if text else default
        except ValueError:
            raise UserError(f"{var}={text!r}: must be a whole number") from None
    return out


def check_zip_entries(path: Path, infos: list[zipfile.ZipInfo], what: str = "FMU", pre: str = "") -> None:
    """Refuse an archive whose entries could escape the extraction folder or that is a zip bomb.

    ``what`` names the kind of archive in the message (``"FMU"``, ``"SSP"``); ``pre`` prefixes it.
    The sizes are the ones the archive declares; extraction reads no more than that.
    """
    head = f"{pre}refusing {what} {str(path)!r}"
    lim = limits()
    max_entries, max_total, max_entry, max_ratio = lim["entries"], lim["total"], lim["entry"], lim["ratio"]
    if len(infos) > max_entries:
        raise UserError(f"{head}: {len(infos)} entries (limit {max_entries}, COSIM_ARCHIVE_MAX_ENTRIES).")
    total = 0
    for info in infos:
        why = _unsafe_entry(info)
        if why:
            raise UserError(
                f"{head}: its entry {info.filename!r} is {why}, which could write outside the extraction "
                "folder. Ask the vendor for a clean archive."
            )
        if info.file_size > max_entry:
            raise UserError(
                f"{head}: entry {info.filename!r} unpacks to {info.file_size} bytes "
                f"(limit {max_entry}, COSIM_ARCHIVE_MAX_ENTRY)."
            )
        if info.file_size > (1 << 20) and info.file_size > max_ratio * max(1, info.compress_size):
            raise UserError(
                f"{head}: entry {info.filename!r} is compressed over {max_ratio}:1 "
                f"({info.compress_size} -> {info.file_size} bytes), as zip bombs are "
                "(limit COSIM_ARCHIVE_MAX_RATIO)."
            )
        total += info.file_size
    if total > max_total:
        raise UserError(f"{head}: it unpacks to {total} bytes (limit {max_total}, COSIM_ARCHIVE_MAX_BYTES).")
    packed = sum(i.compress_size for i in infos)
    if total > (1 << 20) and total > max_ratio * max(1, packed):  # many entries just under 1 MiB each
        raise UserError(
            f"{head}: its {len(infos)} entries are compressed over {max_ratio}:1 as a whole "
            f"({packed} -> {total} bytes), as zip bombs are (limit COSIM_ARCHIVE_MAX_RATIO)."
        )
    clash = _file_and_folder(infos)
    if clash:
        raise UserError(f"{head}: {clash!r} is both a file and a folder in it, so it cannot be unpacked. "
                        "Ask the vendor for a clean archive.")


def _file_and_folder(infos: list[zipfile.ZipInfo]) -> str | None:
    """A path that the archive holds both as a file and as a folder (of another entry), if any."""
    files, folders = set(), set()
    for info in infos:
        parts = PurePosixPath(info.filename.replace("\\", "/")).parts
        (folders if info.is_dir() else files).add(parts)
        folders.update(parts[:i] for i in range(1, len(parts)))
    both = files & folders
    return "/".join(min(both)) if both else None


def sha256_of(path: Path) -> str:
    """SHA-256 of a file, read in 1 MiB chunks, as hex.

    Parameters
    ----------
    path : pathlib.Path
        The file.
    """
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def check_fmu_archive(path: str | os.PathLike, where: str = "") -> ArchiveInfo:
    """Check an FMU archive without loading it; raise ``UserError`` if it is unsafe or unusable.

    Parameters
    ----------
    path
        The ``.fmu`` file.
    where
        Prefix naming the scenario file/table that referenced it, for the message.
    """
    path = Path(path)
    pre = f"{where}: " if where else ""
    if path.is_dir():
        raise UserError(
            f"{pre}{str(path)!r} is a folder, not an FMU file; an FMU is one zip archive "
            "(an unpacked FMU cannot be used: pack it, or give the .fmu file)."
        )
    if not path.exists():
        raise UserError(
            f"{pre}FMU file {str(path)!r} does not exist ({path.absolute()}); check the path or build "
            "it first."
        )
    if not path.is_file():  # a FIFO would block the open below until someone writes to it
        raise UserError(
            f"{pre}FMU file {str(path)!r} is not a regular file (a FIFO, socket or device); "
            "give the .fmu file itself."
        )
    try:
        with open(path, "rb") as f:
            f.read(4)
    except OSError as exc:
        raise UserError(f"{pre}FMU file {str(path)!r} cannot be read: {exc.strerror}.") from None
    if not zipfile.is_zipfile(path):
        raise UserError(f"{pre}{str(path)!r} is not an FMU (not a zip archive).")
    try:
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise UserError(f"{pre}{str(path)!r} is a damaged zip archive: {exc}") from None
    check_zip_entries(path, infos, "FMU", pre)
    all_names = [i.filename.replace("\\", "/") for i in infos]
    names = set(all_names)
    dup = sorted({n for n in all_names if all_names.count(n) > 1}) if len(names) < len(all_names) else []
    if dup:
        raise UserError(
            f"{pre}refusing FMU {str(path)!r}: it holds {dup[0]!r} {all_names.count(dup[0])} times; "
            "an archive must name each file once. Ask the vendor for a clean archive."
        )
    if "modelDescription.xml" not in names:
        raise UserError(f"{pre}{str(path)!r} has no modelDescription.xml at its root; it is not a valid FMU.")
    import fmpy  # noqa: PLC0415

    try:
        md = fmpy.read_model_description(str(path), validate=False)
    except Exception as exc:  # fmpy raises plain Exceptions for malformed XML
        raise UserError(f"{pre}cannot read the modelDescription.xml of {str(path)!r}: {exc}") from None
    major = md.fmiVersion.split(".")[0]
    if major not in ("2", "3"):
        raise UserError(f"{pre}{str(path)!r} is an FMI {md.fmiVersion} FMU; cosim runs FMI 2.0 and 3.0 only.")
    if md.coSimulation is None and md.modelExchange is None:
        raise UserError(
            f"{pre}{str(path)!r} declares neither Co-Simulation nor Model-Exchange; "
            "there is nothing cosim can run. Ask the vendor for a Co-Simulation or Model-Exchange build."
        )
    plat = binary_dir()[major]
    import fmpy  # noqa: PLC0415

    ext = fmpy.sharedLibraryExtension
    kinds = []
    wanted = []
    for kind, iface in (("cs", md.coSimulation), ("me", md.modelExchange)):
        if iface is None:
            continue
        lib = f"binaries/{plat}/{iface.modelIdentifier}{ext}"
        if lib not in wanted:  # CS and ME often share one modelIdentifier, so one library
            wanted.append(lib)
        if lib in names:
            kinds.append(kind)
    if not kinds:
        present = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
        raise UserError(
            f"{pre}refusing FMU {str(path)!r}: it has no binary for this platform ({plat}); expected "
            f"{' or '.join(wanted)}, the archive has binaries for {present or 'no platform'}. "
            "Ask the vendor for a build for this platform."
        )
    return ArchiveInfo(path, md, f"{major}.0", tuple(kinds), sha256_of(path))


def extract_checked(info: ArchiveInfo) -> Path:
    """Unpack a checked archive into a fresh temporary folder (entries and declared sizes were vetted).

    Each entry is copied in chunks and counted: one that unpacks to more than
    it declares (a zip bomb lying in its headers) stops the extraction with
    ``UserError``, and the folder is removed, as on any other failure.  The
    folder's name carries this process's PID, so that the folders of a
    process that died are recognised and removed later
    (``cosim.engine.process.isolate.sweep_stale_tmp``).
    """
    target = Path(tempfile.mkdtemp(prefix=f"cosim_fmu_{os.getpid()}_"))
    try:
        with zipfile.ZipFile(info.path) as z:
            for entry in z.infolist():
                _extract_entry(z, entry, target, info.path)
    except zipfile.BadZipFile as exc:
        shutil.rmtree(target, ignore_errors=True)
        raise UserError(f"refusing FMU {str(info.path)!r}: damaged while extracting ({exc}).") from None
    except BaseException:
        shutil.rmtree(target, ignore_errors=True)
        raise
    return target


def _extract_entry(z: zipfile.ZipFile, entry: zipfile.ZipInfo, target: Path, path: Path) -> None:
    dest = target.joinpath(*PurePosixPath(entry.filename.replace("\\", "/")).parts)
    if entry.is_dir():
        dest.mkdir(parents=True, exist_ok=True)
        return
    dest.parent.mkdir(parents=True, exist_ok=True)
    written = 0
    with z.open(entry) as src, open(dest, "wb") as out:
        while chunk := src.read(1 << 20):
            written += len(chunk)
            if written > entry.file_size:
                raise UserError(
                    f"refusing FMU {str(path)!r}: entry {entry.filename!r} unpacks to more than the "
                    f"{entry.file_size} bytes it declares, as zip bombs do; extraction stopped."
                )
            out.write(chunk)
    mode = (entry.external_attr >> 16) & 0o777
    if mode:
        os.chmod(dest, mode)
