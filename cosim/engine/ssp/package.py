"""An SSP's files: a checked .ssp archive (untrusted, like an FMU) or an unpacked folder.

``open_package(path)`` checks an archive before anything is read or unpacked:
every entry must stay inside the package and the archive must not be a zip
bomb (``cosim.engine.fmi.archive.check_zip_entries``, the checks of FMU archives:
no absolute paths, ``..`` or symbolic links; entry count, sizes, compression
ratio), entries are stored or deflated and not encrypted, and
``SystemStructure.ssd`` must be at its root (SSP chapter 3).  FMUs referenced
by the SSD are copied out into a cache folder keyed by the archive's SHA-256,
so runs and the isolated child process find them as ordinary files; an
unpacked folder is used in place, and a path that leaves it (``..``, a
symbolic link pointing out) is refused.
"""

from __future__ import annotations

import os
import tempfile
import urllib.parse
import zipfile
from pathlib import Path, PurePosixPath

from cosim.engine.errors import UserError
from cosim.engine.fmi.archive import check_zip_entries, sha256_of

SSD = "SystemStructure.ssd"


def cache_dir() -> Path:
    """Where FMUs of imported .ssp archives are unpacked: ``$COSIM_CACHE`` (or ``~/.cache/cosim``)/ssp."""
    base = os.environ.get("COSIM_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "cosim"
    )
    return Path(base) / "ssp"


class Package:
    """Read access to the files of one SSP (archive or folder), by their names inside the package."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.is_dir = path.is_dir()
        if self.is_dir:
            self.root = path.resolve()
            if not (self.root / SSD).is_file():
                raise UserError(f"{path}: an unpacked SSP folder needs {SSD} at its top level; none found.")
            self.sha256 = ""
            self.names: set[str] = set()
            return
        if not path.is_file():
            raise UserError(f"SSP file {str(path)!r} does not exist.")
        if not zipfile.is_zipfile(path):
            raise UserError(f"{path}: not an SSP (not a zip archive).")
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
        check_zip_entries(path, infos, "SSP")
        for info in infos:  # SSP chapter 3: no encryption, stored or deflated entries only
            if info.flag_bits & 0x1:
                raise UserError(
                    f"refusing SSP {str(path)!r}: entry {info.filename!r} is encrypted (SSP forbids it)"
                )
            if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
                raise UserError(
                    f"refusing SSP {str(path)!r}: entry {info.filename!r} uses compression method "
                    f"{info.compress_type}; SSP allows only stored (0) and deflated (8)."
                )
        self.infos = {i.filename.replace("\\", "/"): i for i in infos}
        self.names = set(self.infos)
        if SSD not in self.names:
            raise UserError(f"{path}: no {SSD} at the archive's root; it is not a valid SSP (SSP chapter 3).")
        self.sha256 = sha256_of(path)

    def label(self, name: str) -> str:
        """How messages name a file of the package: ``vendor.ssp!resources/x.ssv``."""
        return f"{self.path}!{name}" if not self.is_dir else str(self.path / name)

    def ssd_names(self) -> list[str]:
        """The SSD variants at the package's root (SSP chapter 3), the default first."""
        if self.is_dir:
            found = sorted(p.name for p in self.root.glob("*.ssd") if p.is_file())
        else:
            found = sorted(n for n in self.names if "/" not in n and n.endswith(".ssd"))
        return [SSD] + [n for n in found if n != SSD]

    def resolve(self, uri: str, base: str, where: str) -> str | Path:
        """A package-relative name (``str``) or an absolute file (``Path``) for a ``source`` URI.

        ``base`` is the package-relative name of the referencing file.  Relative
        URIs resolve against it; ``..`` that leaves the package is refused
        (SSP does not require it, and it is how path traversal works); an
        absolute path or ``file:`` URI names a file outside the package.
        """
        parsed = urllib.parse.urlsplit(uri)
        if parsed.scheme and parsed.scheme != "file" and len(parsed.scheme) > 1:
            raise UserError(
                f"{where} source {uri!r}: only relative URIs, absolute paths and file: URIs are supported."
            )
        if parsed.fragment:
            raise UserError(f"{where} source {uri!r}: fragment identifiers (#...) are not supported.")
        if parsed.scheme == "file" or uri.startswith("/") or (len(uri) > 1 and uri[1] == ":"):
            raw = urllib.parse.unquote(parsed.path if parsed.scheme == "file" else uri)
            return Path(raw)
        rel = urllib.parse.unquote(parsed.path)
        parts: list[str] = list(PurePosixPath(base).parent.parts)
        for part in PurePosixPath(rel).parts:
            if part in ("", "."):
                continue
            if part == "..":
                if not parts:
                    raise UserError(f"{where} source {uri!r}: leaves the SSP package ('..'); refused.")
                parts.pop()
            else:
                parts.append(part)
        name = "/".join(parts)
        if self.is_dir:
            target = (self.root / name).resolve()
            if not target.is_relative_to(self.root):
                raise UserError(
                    f"{where} source {uri!r}: resolves outside the SSP folder (a symbolic link?); refused."
                )
        return name

    def exists(self, name: str) -> bool:
        """Whether the package holds a file of this name.

        Parameters
        ----------
        name : str
            A path inside the package.
        """
        return (self.root / name).is_file() if self.is_dir else name in self.names

    def read(self, name: str, limit: int) -> bytes:
        """The bytes of a package file, at most ``limit`` (``UserError`` if larger)."""
        if self.is_dir:
            p = self.root / name
            if p.stat().st_size > limit:
                raise UserError(f"{self.label(name)}: larger than the {limit >> 20} MiB limit.")
            return p.read_bytes()
        info = self.infos[name]
        if info.file_size > limit:
            raise UserError(f"{self.label(name)}: larger than the {limit >> 20} MiB limit.")
        with zipfile.ZipFile(self.path) as z, z.open(info) as f:
            data = f.read(limit + 1)
        if len(data) > limit:
            raise UserError(f"{self.label(name)}: larger than the {limit >> 20} MiB limit.")
        return data

    def file(self, name: str) -> Path:
        """A package file as a real file: in place for a folder, else unpacked into the cache (once)."""
        if self.is_dir:
            return self.root / name
        target = cache_dir() / self.sha256 / name
        if target.suffix.lower() != ".fmu":
            target = target.with_name(target.name + ".fmu")  # the engine recognises FMU files by their suffix
        if target.is_file() and target.stat().st_size == self.infos[name].file_size:
            return target
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".part-")
        try:
            with os.fdopen(fd, "wb") as out, zipfile.ZipFile(self.path) as z, z.open(self.infos[name]) as f:
                while chunk := f.read(1 << 20):
                    out.write(chunk)
            os.replace(tmp, target)  # atomic: concurrent runs may unpack the same FMU harmlessly
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return target


def open_package(path: str | os.PathLike) -> Package:
    """Check and open an SSP archive or unpacked folder (``UserError`` if unsafe or not an SSP)."""
    return Package(Path(path))


__all__ = ["SSD", "Package", "cache_dir", "open_package"]
