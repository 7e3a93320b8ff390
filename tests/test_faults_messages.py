"""The fault campaign, round 3 (issue 24, items 28-39): one short message and the right exit code.

Real processes (``python -m cosim.cli``), real files, real FMUs built from the project's C sources.
Each test names the item of issue 24 it holds.
"""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import pandas as pd
import pytest
import testfmus
from faults import ROOT, H, cosim, faulty_fmu, faulty_scenario, open_loop, run_cli, wait_for, write_toml
from test_faults import _no_traceback, _stop  # the campaign's own helpers (issue 13)

SCEN = ROOT / "scenarios"

# every test here runs the CLI as a user would (exit codes, messages, signals)
pytestmark = pytest.mark.process


def _one_error(r, code: int = 2) -> str:
    """The process exited ``code`` with one ``error:`` line (after any progress lines), no traceback."""
    _no_traceback(r.stderr)
    assert r.returncode == code, (r.returncode, r.stdout, r.stderr)
    if code == 2:
        lines = [ln for ln in r.stderr.splitlines() if not ln.startswith("cosim ")]
        assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    return r.stderr


@pytest.fixture(scope="module")
def faulty(tmp_path_factory) -> Path:
    return faulty_fmu(tmp_path_factory.mktemp("faulty"))


@pytest.fixture(scope="module")
def open_run(tmp_path_factory) -> Path:
    """A finished run of Disturbance into BeamPlant19 (0.2 s, y and d recorded)."""
    d = tmp_path_factory.mktemp("open")
    scen = write_toml(open_loop(0.2), d / "open.toml")
    r = run_cli("run", str(scen), "--out", str(d / "run"), "--no-progress")
    assert r.returncode == 0, r.stderr
    return d / "run"


# --- 38. an archive with a file and a folder of the same name --------------------------------------


@pytest.mark.parametrize("folder_first", [False, True])  # "File exists" / "Is a directory" before
def test_38_archive_with_a_file_and_a_folder_of_one_name_is_refused_by_name(tmp_path, folder_first):
    import zipfile

    from cosim import fmus

    bad = tmp_path / "clash.fmu"
    with zipfile.ZipFile(fmus.fmu_path("NominalPlant3")) as zin, zipfile.ZipFile(bad, "w") as zout:
        for info in zin.infolist():
            zout.writestr(info, zin.read(info.filename))
        entries = [("resources/data", b"a file"), ("resources/data/table.txt", b"and a folder")]
        for name, data in reversed(entries) if folder_first else entries:
            zout.writestr(name, data)
    scen = tmp_path / "clash.toml"
    scen.write_text(f'[run]\nstop = 0.01\nstep = 0.001\n[components.p]\nfmu = "{bad}"\n')
    for cmd in (["validate", str(scen)], ["run", str(scen), "--out", str(tmp_path / "run"), "--no-progress"]):
        err = _one_error(run_cli(*cmd))
        assert "'resources/data' is both a file and a folder" in err and str(bad) in err, err
        assert "Is a directory" not in err and "cannot be initialized" not in err


# --- 35. compare, plot and export recover a dead "running" folder and refuse a live one ---------------


def _reader(cmd: str, run: Path, tmp_path: Path) -> list[str]:
    return {
        "compare": ["compare", str(run), "--out", str(tmp_path / "cmp"), "--no-figures"],
        "plot": ["plot", str(run), "--out", str(tmp_path / "plot.png")],
        "export": ["export", str(run), "--csv", "--out", str(tmp_path / "s.csv")],
    }[cmd]


@pytest.mark.parametrize("cmd", ["compare", "plot", "export"])
def test_35_readers_refuse_a_live_running_folder_and_recover_a_dead_one(tmp_path, faulty, cmd):
    out = tmp_path / "out"
    scen = write_toml(faulty_scenario(faulty, 1, 0.2), tmp_path / "hang.toml")  # hangs at t = 0.2 s
    proc = cosim("run", str(scen), "--out", str(out), "--no-progress", start_new_session=True)
    try:
        wait_for(lambda: out.joinpath("run.json").exists(), 120, proc)
        time.sleep(1.0)
        live = run_cli(*_reader(cmd, out, tmp_path))
        err = _one_error(live)
        assert "still writing this folder" in err and str(out) in err, err
        assert json.loads((out / "run.json").read_text())["status"] == "running"  # left alone
    finally:
        _stop(proc)  # the run and its child die: the folder stays "running"
    assert json.loads((out / "run.json").read_text())["status"] == "running"
    dead = run_cli(*_reader(cmd, out, tmp_path))
    _no_traceback(dead.stderr)
    assert dead.returncode == 0, dead.stderr
    doc = json.loads((out / "run.json").read_text())
    assert doc["status"] == "crashed" and "died" in doc["message"]
    t = pd.read_parquet(out / "signals.parquet")["time"].to_numpy()
    assert len(t) == round(0.2 / H) + 1
    if cmd == "export":
        assert len(pd.read_csv(tmp_path / "s.csv")) == len(t)


# --- 34. Ctrl-C during cosim identify -------------------------------------------------------------


def test_34_ctrl_c_during_identify_exits_130(tmp_path):
    out = tmp_path / "id"
    proc = cosim("identify", "NominalPlant3", "--input", "u", "--output", "y", "--band", "1:3000",
                 "--periods", "100000", "--out", str(out), start_new_session=True)
    try:
        wait_for(lambda: (out / "experiment" / "run.json").exists(), 120, proc)  # the experiment runs
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        _stop(proc)
    _no_traceback(err)
    assert proc.returncode == 130, err
    assert "simulation failed" not in err and "interrupted" in err, err


# --- 33. cosim plot of a String column ------------------------------------------------------------


def test_33_plot_of_a_string_signal_exits_2_naming_it(tmp_path):
    scen = {
        "run": {"name": "typed", "stop": 0.3, "step": 0.1},
        "components": {"a": {"fmu": str(testfmus.types_fmu(3))}},
        "record": {"label": "a.label", "count": "a.count"},
    }
    toml = write_toml(scen, tmp_path / "typed.toml")
    r = run_cli("run", str(toml), "--out", str(tmp_path / "run"), "--no-progress")
    assert r.returncode == 0, r.stderr
    err = _one_error(run_cli("plot", str(tmp_path / "run"), "--signals", "count,label",
                             "--out", str(tmp_path / "p.png")))
    assert "'label' of run run holds text" in err, err
    assert not (tmp_path / "p.png").exists()
    ok = run_cli("plot", str(tmp_path / "run"), "--signals", "count", "--out", str(tmp_path / "p.png"))
    assert ok.returncode == 0 and (tmp_path / "p.png").is_file(), ok.stderr


# --- 32. sweep plant variants that cannot be built ------------------------------------------------


@pytest.mark.parametrize(("variant", "why"), [
    ("mode_scale=0", "cannot be built (float division by zero)"),
    ("mode_scale=nan", "mode_scale must be a finite number"),
    ("mode_scale=1e308", "cannot be built (its state-space matrices are not finite)"),
    ("delay=1e300", "cannot be built (section 'P4_1'"),
])
def test_32_sweep_plant_variant_that_cannot_be_built_exits_2(tmp_path, variant, why):
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'base = "{SCEN / "paper_fig5.toml"}"\nname = "v"\n[fixed]\n"run.stop" = 0.05\n'
                     f'[grid]\n"plant.fmu" = ["BeamPlant19@{variant}"]\n')
    r = run_cli("sweep", str(sweep), "--workers", "1", "--out", str(tmp_path / "out"), "--no-progress",
                "--no-report")
    err = _one_error(r)
    assert f"BeamPlant19@{variant}" in err and why in err, err
    assert not (tmp_path / "out").exists()  # refused before any folder is made


# --- 31. SSP annotation recordEvery that is not a whole number ----------------------------------------


@pytest.fixture(scope="module")
def open_ssp(tmp_path_factory) -> Path:
    """open.toml exported as an SSP by `cosim export-ssp` (FMUs, connections, the cosim:Run annotation)."""
    d = tmp_path_factory.mktemp("ssp")
    scen = write_toml(open_loop(0.2), d / "open.toml")
    r = run_cli("export-ssp", str(scen), str(d / "open.ssp"))
    assert r.returncode == 0, r.stderr
    return d / "open.ssp"


def _edit_ssd(src: Path, dst: Path, edit) -> Path:
    import zipfile

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            if info.filename == "SystemStructure.ssd":
                data = edit(data.decode()).encode()
            zout.writestr(info, data)
    return dst


@pytest.mark.parametrize("value", ["1e400", "nan", "inf", "2.5"])
def test_31_ssp_record_every_not_a_whole_number_exits_2(tmp_path, open_ssp, value):
    import re

    def edit(text: str) -> str:
        new, n = re.subn(r'recordEvery="[^"]*"', f'recordEvery="{value}"', text)
        assert n == 1
        return new

    bad = _edit_ssd(open_ssp, tmp_path / "bad.ssp", edit)
    err = _one_error(run_cli("validate", str(bad)))
    assert f"recordEvery must be a whole number of steps, got '{value}'" in err, err
    ok = _edit_ssd(open_ssp, tmp_path / "ok.ssp", lambda t: re.sub(r'recordEvery="[^"]*"',
                                                                   'recordEvery="1e1"', t))
    r = run_cli("validate", str(ok))
    assert r.returncode == 0, r.stderr


# --- 30. an SSD nested thousands of systems deep ----------------------------------------------------


def _nest(n: int):
    def edit(text: str) -> str:
        chain = "".join(f'<ssd:System name="s{k}"><ssd:Elements>' for k in range(n))
        chain += "".join("</ssd:Elements></ssd:System>" for _ in range(n))
        assert text.count("<ssd:Elements>") == 1
        return text.replace("<ssd:Elements>", "<ssd:Elements>" + chain, 1)
    return edit


@pytest.mark.parametrize("depth", [1200, 5000])
def test_30_ssd_nested_thousands_of_systems_deep_exits_2(tmp_path, open_ssp, depth):
    bad = _edit_ssd(open_ssp, tmp_path / "deep.ssp", _nest(depth))
    for cmd in (["validate", str(bad)], ["run", str(bad), "--out", str(tmp_path / "run"), "--no-progress"]):
        err = _one_error(run_cli(*cmd))
        assert "SystemStructure.ssd" in err and "nested over 200 deep" in err, err


def test_30_ssd_nested_within_the_limit_is_read(tmp_path, open_ssp):
    ok = _edit_ssd(open_ssp, tmp_path / "nested.ssp", _nest(90))  # 2 * 90 + a few levels: under 200
    r = run_cli("validate", str(ok))
    _no_traceback(r.stderr)
    assert r.returncode == 0, r.stderr


# --- 29. a run.json with wrong types ------------------------------------------------------------------


@pytest.mark.parametrize(("edit", "key"), [
    (lambda d: d.update(scenario=5), '"scenario" must be an object'),
    (lambda d: d["scenario"].update(report={"windows": {"steady": "6.5:15"}}), '"scenario.report.windows"'),
    (lambda d: d["scenario"]["components"].update(plant="BeamPlant19"), '"scenario.components.plant"'),
    (lambda d: d["scenario"].update(events={"time": 1}), '"scenario.events" must be a list'),
], ids=["scenario5", "string-window", "component-string", "events-object"])
def test_29_run_json_with_wrong_types_exits_2_in_every_reader(tmp_path, open_run, edit, key):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(open_run, run)
    doc = json.loads((run / "run.json").read_text())
    edit(doc)
    (run / "run.json").write_text(json.dumps(doc))
    for cmd in (["compare", str(run), "--out", str(tmp_path / "cmp"), "--no-figures"],
                ["plot", str(run), "--out", str(tmp_path / "p.png")],
                ["export", str(run), "--csv", "--out", str(tmp_path / "s.csv")],
                ["report", str(run), "--out", str(tmp_path / "rep"), "--no-figures", "--no-robustness"]):
        err = _one_error(run_cli(*cmd))
        assert f"{run / 'run.json'}: {key}" in err, (cmd, err)


# --- 28. a read-only destination ------------------------------------------------------------------------


@pytest.fixture
def read_only(tmp_path):
    """A read-only tmpfs (root only; CI runs as root on this kind of machine): EROFS for every write."""
    import subprocess

    d = tmp_path / "ro"
    d.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(d)],
                         capture_output=True, text=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {res.stderr.strip()}")
    yield d
    subprocess.run(["umount", "-l", str(d)], capture_output=True)


def test_28_read_only_destination_exits_2_naming_it(tmp_path, open_run, read_only):
    scen = write_toml(open_loop(0.2), tmp_path / "open.toml")
    for cmd, dest in (
        (["compare", str(open_run), "--no-figures", "--out"], read_only / "cmp"),
        (["plot", str(open_run), "--out"], read_only / "p.png"),
        (["export", str(open_run), "--csv", "--out"], read_only / "s.csv"),
        (["report", str(open_run), "--no-figures", "--no-robustness", "--out"], read_only / "rep"),
        (["export-ssp", str(scen)], read_only / "o.ssp"),
        (["examples"], read_only / "ex"),
    ):
        err = _one_error(run_cli(*cmd, str(dest)))
        assert str(dest) in err and "Read-only file system" in err, (cmd, err)
