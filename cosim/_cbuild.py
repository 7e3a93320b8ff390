"""The one C compile helper of the project: compiler, flags, content-keyed objects, shared libraries.

Used by the controller's law (``controller/c/adaptive_law.c``), by the FMU build
(``cosim.fmus.package``) and by the co-simulation's step executor and native loop.  It sits below
all of them and imports nothing of the project, so the generic engine can compile its C without
loading the controller's mathematics.

Every build product is named by a hash of its inputs (sources, the headers next to them,
compiler, flags), written under a temporary name and moved into place with ``os.replace``,
so concurrent processes never load a half-written file and a changed source never meets a
stale binary.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import threading
from collections.abc import Sequence
from pathlib import Path

# -ffp-contract=off: no fused multiply-add, so every build (FMI 2/3, FMU or in-process, any
# x86-64/ARM level) rounds alike; no -ffast-math anywhere: the order of every sum is the source's
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-fvisibility=hidden", "-ffp-contract=off", "-Wall", "-Wextra")


def build_dir(package_dir: Path, name: str) -> Path:
    """Where a package's build products go: ``<package>/_build`` when that can be written.

    In a checkout or a virtual environment it can; an installation the user
    cannot write to (a system-wide ``pip install``) builds into a per-user
    cache instead: ``$COSIM_CACHE`` (or ``$XDG_CACHE_HOME``/``~/.cache`` +
    ``/cosim``) ``/build/<name>``.  Builds are keyed by content either way.
    """
    local = Path(package_dir) / "_build"
    if os.access(local if local.exists() else package_dir, os.W_OK):
        return local
    cache = os.environ.get("COSIM_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "cosim")
    return Path(cache) / "build" / name


#: default place of objects and libraries built in-process (git-ignored)
BUILD_DIR = build_dir(Path(__file__).resolve().parent, "controller")
OBJ_DIR = BUILD_DIR / "obj"


class BuildError(RuntimeError):
    """The C compiler is missing or failed; the message says what to do."""


def compiler() -> str:
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise BuildError(f"C compiler {cc!r} not found: install a C compiler (e.g. gcc) or set CC")
    return cc


def run(cmd: list[str], what: str) -> None:
    """Run a compiler command; a failure becomes a BuildError with its stderr."""
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise BuildError(f"compiling {what} failed:\n{' '.join(cmd)}\n{res.stderr}")


def _tmp(path: Path) -> Path:
    return path.with_name(path.name + f".tmp{os.getpid()}-{threading.get_ident()}")


def shared_object(src: Path, include_dirs: Sequence[Path], obj_dir: Path = OBJ_DIR) -> Path:
    """Object file of a source that includes no generated file, compiled once per content."""
    h = hashlib.sha256()
    for p in [src, *sorted(p for d in include_dirs for p in Path(d).glob("*.h"))]:
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    h.update(repr((os.environ.get("CC", "cc"), CFLAGS)).encode())
    obj = obj_dir / f"{src.stem}-{h.hexdigest()[:16]}.o"
    if not obj.is_file():
        obj_dir.mkdir(parents=True, exist_ok=True)
        tmp = _tmp(obj)
        includes = [f"-I{d}" for d in include_dirs]
        run([compiler(), *CFLAGS, *includes, "-c", str(src), "-o", str(tmp)], src.name)
        os.replace(tmp, obj)   # atomic: concurrent builders may race to the same object harmlessly
    return obj


def shared_library(name: str, sources: Sequence[Path], include_dirs: Sequence[Path], out_dir: Path) -> Path:
    """``out_dir/<name>-<hash>.so`` linked from the objects of ``sources`` (built if missing)."""
    objs = [shared_object(Path(s), include_dirs) for s in sources]
    key = hashlib.sha256("\0".join(o.name for o in objs).encode()).hexdigest()[:16]
    so = out_dir / f"{name}-{key}.so"
    if not so.is_file():
        out_dir.mkdir(parents=True, exist_ok=True)
        tmp = _tmp(so)
        run([compiler(), "-shared", *map(str, objs), "-o", str(tmp), "-lm"], name)
        os.replace(tmp, so)
    return so
