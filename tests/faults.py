"""Helpers of the fault campaign (issue 13): misbehaving FMUs built from our own C sources, real processes.

``faulty_fmu(folder)`` compiles ``tests/c_fmus/faulty_model.c`` with the shared
FMU core and wrappers (``fmus.package``) into ``Faulty.fmu``: ``y`` = ``u``
one step late until ``t >= at``, then by ``mode``: 1 doStep never returns,
2 a NULL dereference (SIGSEGV), 3 ``y = inf``, 4 a SIGINT aborts the process, 5 doStep fails
logging terminal escape sequences.  ``zip_bomb`` makes the
archive that is small on disk and huge unpacked.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path

from cosim.fmus import package
from cosim.fmus.modeldesc import Structure, Variable

ROOT = Path(__file__).resolve().parents[1]
FMU_SRC = Path(__file__).resolve().parent / "c_fmus"
H = 1e-4


def faulty_fmu(folder: Path, fmi_version: int = 2) -> Path:
    if FMU_SRC not in package.EXTRA_SOURCE_DIRS:
        package.EXTRA_SOURCE_DIRS.append(FMU_SRC)
    spec = package.FmuSpec(
        name="Faulty",
        fmi_version=fmi_version,
        kind="cs",
        description="misbehaves on purpose: hangs, crashes or explodes in doStep from t >= at",
        model_sources=("faulty_model.c",),
        model_headers=(),
        variables=[
            Variable("u", 1, "input", "continuous", start=0.0),
            Variable("y", 2, "output", "continuous"),
            Variable("mode", 3, "parameter", "tunable", type="Int32", start=0, min=0, max=5),
            Variable("at", 4, "parameter", "tunable", start=0.0),
        ],
        structure=Structure(outputs=[(2, [])], initial_unknowns=[(2, [])]),
    )
    out = Path(folder) / "Faulty.fmu"
    package.build(spec, out)
    return out


def zip_bomb(src: Path, dst: Path, gib: float = 10.0, lie: bool = False) -> Path:
    """``src`` plus an entry of ``gib`` GiB of zeros (about 1/1000 of that on disk).

    With ``lie``, the central directory declares the entry 1 kB (a bomb that
    passes a check of declared sizes and must be stopped while extracting).
    """
    n = int(gib * (1 << 30))
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            zout.writestr(info, zin.read(info.filename))
        info = zipfile.ZipInfo("resources/zeros.bin")
        info.compress_type = zipfile.ZIP_DEFLATED
        with zout.open(info, "w", force_zip64=True) as f:
            block = bytes(1 << 24)
            for _ in range(n // len(block)):
                f.write(block)
    if lie:
        _shrink_declared(dst, "resources/zeros.bin", 1000)
    return dst


def _shrink_declared(path: Path, name: str, size: int) -> None:
    """Rewrite the uncompressed size the central directory (and local header) declare for ``name``."""
    import struct

    data = bytearray(path.read_bytes())
    enc = name.encode()
    # central directory file header: signature PK\x01\x02, uncompressed size at offset 24
    i = data.find(b"PK\x01\x02" + b"\x00" * 0, 0)
    while i != -1:
        nlen = struct.unpack_from("<H", data, i + 28)[0]
        if data[i + 46 : i + 46 + nlen] == enc:
            struct.pack_into("<I", data, i + 24, size)
            xlen = struct.unpack_from("<H", data, i + 30)[0]
            extra = i + 46 + nlen
            j = extra
            while j < extra + xlen:  # the zip64 extra field holds the real sizes: lie there too
                hid, hlen = struct.unpack_from("<HH", data, j)
                if hid == 1:
                    struct.pack_into("<Q", data, j + 4, size)
                j += 4 + hlen
        i = data.find(b"PK\x01\x02", i + 4)
    path.write_bytes(bytes(data))


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), e.get("PYTHONPATH", "")) if p)
    return e


def cosim(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "cosim.cli", *args],
        cwd=kw.pop("cwd", ROOT),
        env=kw.pop("env", env()),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def run_cli(*args: str, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "cosim.cli", *args],
        cwd=kw.pop("cwd", ROOT),
        env=kw.pop("env", env()),
        capture_output=True,
        text=True,
        timeout=timeout,
        **kw,
    )


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return repr(v)


def write_toml(d: dict, path: Path) -> Path:
    lines = ["[run]", *(f"{k} = {toml_value(v)}" for k, v in d["run"].items())]
    for name, c in d["components"].items():
        lines += [f"[components.{name}]", *(f"{k} = {toml_value(v)}" for k, v in c.items())]
    for con in d.get("connections", []):
        lines += ["[[connections]]", *(f"{k} = {toml_value(v)}" for k, v in con.items())]
    for ev in d.get("events", []):
        lines += ["[[events]]", *(f"{k} = {toml_value(v)}" for k, v in ev.items())]
    lines += ["[record]", *(f"{k} = {toml_value(v)}" for k, v in d.get("record", {}).items())]
    path.write_text("\n".join(lines) + "\n")
    return path


def faulty_scenario(fmu: Path, mode: int, at: float, stop: float = 10.0, step: float = H) -> dict:
    """Disturbance -> Faulty; records y and d."""
    return {
        "run": {"name": "faulty", "stop": stop, "step": step},
        "components": {
            "src": {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 30.0}},
            "plant": {"fmu": str(fmu), "parameters": {"mode": mode, "at": at}},
        },
        "connections": [{"from": "src.d", "to": "plant.u"}],
        "record": {"y": "plant.y", "d": "src.d"},
    }


def open_loop(stop: float, step: float = H) -> dict:
    return {
        "run": {"name": "open_loop", "stop": stop, "step": step},
        "components": {
            "plant": {"fmu": "BeamPlant19"},
            "dist": {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 37.3, "v0": 0.05}},
        },
        "connections": [{"from": "dist.d", "to": "plant.u"}],
        "record": {"y": "plant.y", "d": "dist.d"},
    }


def wait_for(pred, timeout: float = 60.0, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"process ended early (rc {proc.returncode}): {proc.stderr.read()}")
        if time.monotonic() > deadline:
            raise AssertionError("timed out waiting")
        time.sleep(0.05)


def descendants(pid: int) -> list[int]:
    """PIDs of all live descendants of ``pid`` (from /proc)."""
    children: dict[int, list[int]] = {}
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            stat = (p / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(p.name))
    out, todo = [], [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"
