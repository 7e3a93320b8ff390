"""Compile our C sources with the user's C compiler and package them as an FMU.

One :class:`FmuSpec` describes a build: the model's C file, generated headers
(e.g. the LTI matrices), the variables and the ModelStructure.  Its content
hash (sources, generated data, FMI headers, compiler, flags) decides whether a
build is stale, and also becomes the GUID/instantiationToken, so a binary and
its modelDescription.xml always belong together.  Archives are reproducible:
fixed generation date (``SOURCE_DATE_EPOCH`` if set) and fixed zip timestamps.

Sources that include no generated file (the FMI wrappers, the common core,
expm.c) are compiled once into ``fmus/_build/obj/`` (keyed by content) and
linked into every FMU; only the model file and ``fmu_config.c`` are compiled
per FMU.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import tempfile
import time
import zipfile
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from cosim._cbuild import CFLAGS, BuildError, build_dir, compiler, shared_object
from cosim._cbuild import run as _run

from . import modeldesc
from .modeldesc import ModelInfo, Structure, Variable

C_DIR = Path(__file__).resolve().parent / "c"
#: the controller's law (controller/c/) is compiled into the AdaptiveController FMU: one implementation
LAW_DIR = Path(__file__).resolve().parent.parent / "controller" / "c"
COMMON_SOURCES = ("fmu_common.c",)
COMMON_HEADERS = ("fmu_common.h",)
#: fmus/_build, or a per-user cache when the installation is read-only (cosim._cbuild.build_dir)
BUILD_ROOT = build_dir(Path(__file__).resolve().parent, "fmus")
OBJ_DIR = BUILD_ROOT / "obj"
CONFIG_SOURCE = "fmu_config.c"
FMI_HEADERS = {
    2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
    3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"),
}
_FIXED_DATE = "2026-01-01T00:00:00Z"


@dataclass
class FmuSpec:
    """Everything that determines one FMU archive."""

    name: str                       # modelIdentifier and modelName
    fmi_version: int                # 2 or 3
    kind: str                       # "cs" or "me"
    description: str
    model_sources: tuple[str, ...]  # our C files in fmus/c/ beyond the common layer
    model_headers: tuple[str, ...]
    variables: list[Variable]
    structure: Structure
    generated: dict[str, str] = field(default_factory=dict)  # generated header name -> text
    stop_time: float = 1.0
    step_size: float = 1e-4
    tolerance: float | None = None  # DefaultExperiment tolerance (test FMUs)
    fixed_internal_step: float | None = None  # FMI 3 CS fixedInternalStepSize (test FMUs)
    step_events: bool = False  # ME: completedIntegratorStep may ask for event mode (test FMUs)


def fmi_header_dir() -> Path:
    """fmpy ships the standard FMI headers; we compile against them (never commit copies)."""
    import fmpy

    d = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (d / "fmi2Functions.h").is_file():
        raise BuildError(f"FMI headers not found in {d}: reinstall fmpy (pip install --force-reinstall fmpy)")
    return d


def _sources(spec: FmuSpec) -> list[str]:
    """Our C sources of the FMU (without the generated fmu_config.c)."""
    return [f"fmi{spec.fmi_version}_wrapper.c", *COMMON_SOURCES, *spec.model_sources]


def _headers(spec: FmuSpec) -> list[str]:
    fmi3 = ("fmi3_arrays.h",) if spec.fmi_version == 3 else ()  # the FMI 3 wrapper's array hooks
    return [*COMMON_HEADERS, *fmi3, *spec.model_headers]


#: further folders of model sources, searched after fmus/c/ (the test suite's deliberately faulty FMUs)
EXTRA_SOURCE_DIRS: list[Path] = []


def source_file(name: str) -> Path:
    """Where one of our C files lives: fmus/c/, an extra source folder, or controller/c/ for the law."""
    for d in (C_DIR, *EXTRA_SOURCE_DIRS):
        if (d / name).is_file():
            return d / name
    return LAW_DIR / name


def generation_date() -> str:
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch:
        return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(int(epoch)))
    return _FIXED_DATE


def spec_key(spec: FmuSpec) -> str:
    """Content hash of everything that goes into the archive."""
    h = hashlib.sha256()

    def add(label: str, data: bytes | str) -> None:
        b = data.encode() if isinstance(data, str) else data
        h.update(f"{label}:{len(b)}:".encode())
        h.update(b)

    add("tool", modeldesc.GENERATION_TOOL)
    add("spec", repr((spec.name, spec.fmi_version, spec.kind, spec.description, spec.stop_time,
                      spec.step_size, spec.variables, spec.structure)))
    if spec.fixed_internal_step is not None:
        add("fixed_internal_step", repr(spec.fixed_internal_step))
    if spec.step_events:
        add("step_events", "1")
    for f in _sources(spec) + _headers(spec):
        add(f, source_file(f).read_bytes())
    for name in sorted(spec.generated):
        add(name, spec.generated[name])
    hdr = fmi_header_dir()
    for f in FMI_HEADERS[spec.fmi_version]:
        add(f, (hdr / f).read_bytes())
    add("cc", repr((os.environ.get("CC", "cc"), CFLAGS, generation_date())))
    add("package", Path(__file__).read_bytes())
    add("modeldesc", Path(modeldesc.__file__).read_bytes())
    return h.hexdigest()


def guid_of(key: str) -> str:
    k = key[:32]
    return "{" + f"{k[:8]}-{k[8:12]}-{k[12:16]}-{k[16:20]}-{k[20:32]}" + "}"


def _platform(fmi_version: int) -> tuple[str, str]:
    import fmpy

    folder = fmpy.platform if fmi_version == 2 else fmpy.platform_tuple
    return folder, fmpy.sharedLibraryExtension


def model_description(spec: FmuSpec, guid: str) -> str:
    sources = _sources(spec) + [CONFIG_SOURCE]
    info = ModelInfo(name=spec.name, description=spec.description, guid=guid, kind=spec.kind,
                     source_files=sources, generation_date=generation_date(),
                     stop_time=spec.stop_time, step_size=spec.step_size, tolerance=spec.tolerance,
                     fixed_internal_step=spec.fixed_internal_step, step_events=spec.step_events)
    writer = modeldesc.fmi2_xml if spec.fmi_version == 2 else modeldesc.fmi3_xml
    return writer(info, spec.variables, spec.structure)


def _config_source(spec: FmuSpec, guid: str) -> str:
    return ('/* generated by fmus.package: do not edit */\n#include "fmu_common.h"\n\n'
            f'const char fmu_guid[] = "{guid}";\nconst char fmu_identifier[] = "{spec.name}";\n'
            f"const int fmu_is_me = {1 if spec.kind == 'me' else 0};\n")


def _shared_object(src: Path, include_dirs: list[Path]) -> Path:
    """Object file of a source that includes no generated file, compiled once per content."""
    return shared_object(src, include_dirs, OBJ_DIR)


def _write_zip(src_dir: Path, out: Path) -> None:
    tmp = out.with_name(out.name + f".tmp{os.getpid()}")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for p in sorted(src_dir.rglob("*")):
            if p.is_file():
                info = zipfile.ZipInfo(p.relative_to(src_dir).as_posix(), date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = (0o755 if p.suffix in (".so", ".dylib", ".dll") else 0o644) << 16
                z.writestr(info, p.read_bytes())
    os.replace(tmp, out)


def stamp_path(out: Path) -> Path:
    return out.with_name(out.name + ".key")


def is_current(spec: FmuSpec, out: Path, key: str | None = None) -> bool:
    key = key or spec_key(spec)
    st = stamp_path(out)
    return out.is_file() and st.is_file() and st.read_text().strip() == key


@contextmanager
def _locked(out: Path):
    """Serialize builds of one archive across processes (tests and CLI may build at once)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out.with_name(out.name + ".lock"), "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def build(spec: FmuSpec, out: Path, force: bool = False) -> bool:
    """Build ``spec`` into ``out`` unless it is current.  Returns True if it compiled."""
    out = Path(out)
    key = spec_key(spec)
    if not force and is_current(spec, out, key):
        return False
    with _locked(out):
        if not force and is_current(spec, out, key):   # another process built it meanwhile
            return False
        guid = guid_of(key)
        hdr = fmi_header_dir()
        with tempfile.TemporaryDirectory(prefix=f"fmu_{spec.name}_") as tmp:
            root = Path(tmp) / "fmu"
            src = root / "sources"
            src.mkdir(parents=True)
            for f in _sources(spec) + _headers(spec):
                shutil.copy2(source_file(f), src / f)
            for f in FMI_HEADERS[spec.fmi_version]:
                shutil.copy2(hdr / f, src / f)
            generated = {**spec.generated, CONFIG_SOURCE: _config_source(spec, guid)}
            for name, text in generated.items():
                (src / name).write_text(text)
            all_sources = _sources(spec) + [CONFIG_SOURCE]
            if spec.fmi_version == 3:
                (src / "buildDescription.xml").write_text(
                    modeldesc.build_description_xml(spec.name, all_sources))
            (root / "modelDescription.xml").write_text(model_description(spec, guid))
            folder, ext = _platform(spec.fmi_version)
            binary = root / "binaries" / folder / (spec.name + ext)
            binary.parent.mkdir(parents=True)
            objects, per_fmu = [], []
            for f in all_sources:
                text = (src / f).read_text()
                if f in generated or any(f'#include "{g}"' in text for g in generated):
                    per_fmu.append(str(src / f))
                else:
                    objects.append(str(_shared_object(source_file(f), [C_DIR, LAW_DIR, hdr])))
            what = f"{spec.name} (FMI {spec.fmi_version}, {spec.kind})"
            _run([compiler(), *CFLAGS, "-shared", f"-I{src}", *per_fmu, *objects, "-o", str(binary), "-lm"],
                 what)
            _write_zip(root, out)
        stamp_path(out).write_text(key + "\n")
    return True
