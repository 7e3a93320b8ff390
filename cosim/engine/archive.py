"""FMU archives are untrusted input: check one before anything is extracted or loaded.

An FMU is a zip file from a vendor.  Before we unpack it or ``dlopen`` its
binary we refuse entries that would land outside the extraction folder
(``../x``, absolute paths, symbolic links) and archives that carry no binary
for this platform, with a message that says what is wrong and what to do.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import fmpy
from fmpy.model_description import ModelDescription

from cosim.engine.errors import UserError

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
MAX_ENTRIES = 10_000
MAX_TOTAL_BYTES = 4 << 30
MAX_ENTRY_BYTES = 2 << 30
MAX_RATIO = 200  # uncompressed / compressed, checked for entries over 1 MiB


def check_zip_entries(path: Path, infos: list[zipfile.ZipInfo], what: str = "FMU", pre: str = "") -> None:
    """Refuse an archive whose entries could escape the extraction folder or that is a zip bomb.

    ``what`` names the kind of archive in the message (``"FMU"``, ``"SSP"``); ``pre`` prefixes it.
    The sizes are the ones the archive declares; extraction reads no more than that.
    """
    head = f"{pre}refusing {what} {str(path)!r}"
    if len(infos) > MAX_ENTRIES:
        raise UserError(f"{head}: {len(infos)} entries (limit {MAX_ENTRIES}).")
    total = 0
    for info in infos:
        why = _unsafe_entry(info)
        if why:
            raise UserError(
                f"{head}: its entry {info.filename!r} is {why}, which could write outside the extraction "
                "folder. Ask the vendor for a clean archive."
            )
        if info.file_size > MAX_ENTRY_BYTES:
            raise UserError(
                f"{head}: entry {info.filename!r} unpacks to {info.file_size} bytes "
                f"(limit {MAX_ENTRY_BYTES})."
            )
        if info.file_size > (1 << 20) and info.file_size > MAX_RATIO * max(1, info.compress_size):
            raise UserError(
                f"{head}: entry {info.filename!r} is compressed over {MAX_RATIO}:1 "
                f"({info.compress_size} -> {info.file_size} bytes), as zip bombs are."
            )
        total += info.file_size
    if total > MAX_TOTAL_BYTES:
        raise UserError(f"{head}: it unpacks to {total} bytes (limit {MAX_TOTAL_BYTES}).")


def sha256_of(path: Path) -> str:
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
    if not path.is_file():
        raise UserError(
            f"{pre}FMU file {str(path)!r} does not exist; check the path (relative paths are "
            "resolved against the scenario file's folder) or build it first."
        )
    if not zipfile.is_zipfile(path):
        raise UserError(f"{pre}{str(path)!r} is not an FMU (not a zip archive).")
    with zipfile.ZipFile(path) as z:
        infos = z.infolist()
        check_zip_entries(path, infos, "FMU", pre)
        names = {i.filename.replace("\\", "/") for i in infos}
    if "modelDescription.xml" not in names:
        raise UserError(f"{pre}{str(path)!r} has no modelDescription.xml at its root; it is not a valid FMU.")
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
    ext = fmpy.sharedLibraryExtension
    kinds = []
    wanted = []
    for kind, iface in (("cs", md.coSimulation), ("me", md.modelExchange)):
        if iface is None:
            continue
        lib = f"binaries/{plat}/{iface.modelIdentifier}{ext}"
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
    """Unpack a checked archive into a fresh temporary folder (entries were vetted)."""
    target = Path(tempfile.mkdtemp(prefix="cosim_fmu_"))
    try:
        with zipfile.ZipFile(info.path) as z:
            z.extractall(target)
    except Exception:
        shutil.rmtree(target, ignore_errors=True)
        raise
    return target
