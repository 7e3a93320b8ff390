"""Bad input gets a one-paragraph answer and exit 2; a failing FMU stops the run with its own message, exit 1.

Every scenario in tests/bad_scenarios/ states what it expects in its header
(``# expect: <text>`` lines, ``# exit: <code>``, default 2) and is run through
the real CLI in a fresh process (``python -m cosim.cli``).  The FMUs they need
are made here: two pythonfmu slaves (``faulty_plant.py``, ``picky_plant.py``)
and doctored copies of our NominalPlant3 archive (no CS/ME interface, a
path-traversal entry, no binary for this platform).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim import fmus
from cosim.engine.errors import UserError
from cosim.engine.fmi.archive import check_fmu_archive
from cosim.engine.model.scenario import Scenario
from cosim.engine.run import run_scenario

ROOT = Path(__file__).resolve().parents[1]
BAD = Path(__file__).resolve().parent / "bad_scenarios"
sys.path.insert(0, str(ROOT / "scenarios" / "thirdparty"))
from build import build_pythonfmu  # noqa: E402


def _copy_fmu(src: Path, dst: Path, drop=lambda name: False, rewrite=None, extra=()) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            if drop(info.filename):
                continue
            data = zin.read(info.filename)
            if rewrite and info.filename == "modelDescription.xml":
                data = rewrite(data.decode()).encode()
            zout.writestr(info, data)
        for name, data in extra:
            zout.writestr(name, data)
    return dst


def make_test_fmus(folder: Path) -> None:
    base = fmus.fmu_path("NominalPlant3")
    build_pythonfmu(BAD / "faulty_plant.py", folder, "faulty")
    build_pythonfmu(BAD / "picky_plant.py", folder, "picky")
    _copy_fmu(
        base,
        folder / "nocs.fmu",
        rewrite=lambda xml: re.sub(
            r"<CoSimulation\b[^>]*/>|<CoSimulation\b.*?</CoSimulation>", "", xml, flags=re.S
        ),
    )
    _copy_fmu(base, folder / "traversal.fmu", extra=[("../evil.txt", b"escaped")])
    so = "binaries/linux64/NominalPlant3.so"
    _copy_fmu(base, folder / "broken.fmu", drop=lambda n: n == so, extra=[(so, b"not an ELF file")])
    _copy_fmu(
        base,
        folder / "nobinary.fmu",
        drop=lambda n: n.startswith("binaries/"),
        extra=[("binaries/win64/NominalPlant3.dll", b"MZ")],
    )


def expectations(path: Path) -> tuple[int, list[str]]:
    code, expect = 2, []
    for line in path.read_text().splitlines():
        if line.startswith("# exit:"):
            code = int(line.split(":", 1)[1])
        elif line.startswith("# expect:"):
            expect.append(line.split(":", 1)[1].strip())
    return code, expect


SCENARIOS = sorted(p.name for p in BAD.glob("*.toml"))
#: also checked through ``cosim run`` (not only ``validate``): the run refuses before starting
ALSO_RUN = ("refused_step.toml",)


@pytest.fixture(scope="module")
def bad_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("bad_scenarios")
    for p in BAD.glob("*.toml"):
        shutil.copy(p, d / p.name)
    make_test_fmus(d)
    return d


def cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "cosim.cli", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.fixture(scope="module")
def results(bad_dir) -> dict[tuple[str, str], subprocess.CompletedProcess]:
    """Every CLI invocation of this module, two at a time (each is a fresh Python process)."""
    jobs = []
    for name in SCENARIOS:
        code, _ = expectations(bad_dir / name)
        if code == 1 or name in ALSO_RUN:
            jobs.append((name, "run"))
        if code == 2:
            jobs.append((name, "validate"))

    def go(job):
        name, cmd = job
        extra = ["--out", str(bad_dir / f"out_{name[:-5]}"), "--no-progress"] if cmd == "run" else []
        return job, cli(cmd, str(bad_dir / name), *extra)

    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(pool.map(go, jobs))


@pytest.mark.process
@pytest.mark.parametrize("name", SCENARIOS)
def test_bad_scenario_message_and_exit_code(bad_dir, results, name):
    code, expect = expectations(bad_dir / name)
    assert expect, f"{name} has no '# expect:' line"
    for (n, cmd), proc in results.items():
        if n != name:
            continue
        assert proc.returncode == code, (cmd, proc.returncode, proc.stderr)
        assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout
        for text in expect:
            assert text in proc.stderr, (cmd, text, proc.stderr)
        if code == 2:
            msg = proc.stderr.strip()
            assert msg.startswith("error: ") and "\n" not in msg, msg  # one paragraph
            if "file" in msg or "[" in msg:
                assert name in msg, msg  # names the file


@pytest.mark.process
@pytest.mark.parametrize("name, last_time", [("faulty_error.toml", 0.02), ("faulty_nan.toml", 0.02)])
def test_failed_run_keeps_results_so_far(bad_dir, results, name, last_time):
    out = bad_dir / f"out_{name[:-5]}"
    doc = json.loads((out / "run.json").read_text())
    assert doc["status"] == "failed"
    assert "plant" in doc["message"]
    df = pd.read_parquet(out / "signals.parquet")
    # one row per communication point up to the last good one, nothing after it
    np.testing.assert_allclose(df.time.values, np.arange(len(df)) * 1e-3, atol=1e-15)
    assert abs(df.time.values[-1] - last_time) < 1e-12
    assert np.isfinite(df.y.values).all()
    # y = 2 u: recorded values are real FMU outputs, not placeholders
    np.testing.assert_allclose(df.y.values[1:], 2 * df.d.values[:-1], rtol=0, atol=1e-15)


def test_algebraic_loop_broken_by_delay(tmp_path):
    """delay = true on the back edge: x_k = 0.5 (x_{k-1} + 1) exactly, x_{-1} = 0."""
    sc = Scenario.from_dict(
        {
            "run": {"stop": 0.002, "step": 1e-4, "output": str(tmp_path)},
            "components": {"g1": {"block": "Gain", "parameters": {"k": 0.5}}, "g2": {"block": "Gain"}},
            "connections": [
                {"from": "g1.out", "to": "g2.in"},
                {"from": "g2.out", "to": "g1.in", "delay": True, "offset": 1.0},
            ],
            "record": {"x": "g1.out"},
        }
    )
    res = run_scenario(sc)
    assert res.status == "ok", res.message
    x = pd.read_parquet(tmp_path / "signals.parquet").x.values
    np.testing.assert_array_equal(x, 1.0 - 0.5 ** np.arange(1, len(x) + 1))


def test_archive_refused_before_extraction(bad_dir, tmp_path, monkeypatch):
    """Nothing is unpacked or loaded from an unsafe archive: no cosim_fmu_* folder appears."""
    # a temporary folder of this test's own: other tests' runs (pytest-xdist) come and go in /tmp
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    assert Path(tempfile.gettempdir()) == tmp
    before = set(tmp.glob("cosim_fmu_*"))
    for name, text in (
        ("traversal.fmu", "'../evil.txt' is a path leaving the archive"),
        ("nobinary.fmu", "no binary for this platform"),
    ):
        with pytest.raises(UserError, match=re.escape(text)):
            check_fmu_archive(bad_dir / name)
        sc = Scenario.from_dict(
            {
                "run": {"stop": 0.01, "step": 1e-4, "output": str(bad_dir / "never")},
                "components": {"p": {"fmu": str(bad_dir / name)}},
            }
        )
        with pytest.raises(UserError, match=re.escape(text)):
            run_scenario(sc)
    assert set(tmp.glob("cosim_fmu_*")) == before
    assert not (bad_dir / "evil.txt").exists() and not (tmp / "evil.txt").exists()


def test_symlink_entry_refused(tmp_path):
    src = fmus.fmu_path("NominalPlant3")
    link = zipfile.ZipInfo("resources/link")
    link.external_attr = 0o120777 << 16
    dst = tmp_path / "symlink.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            zout.writestr(info, zin.read(info.filename))
        zout.writestr(link, "/etc/passwd")
    with pytest.raises(UserError, match="symbolic link"):
        check_fmu_archive(dst)
