"""The fault campaign, round 3 (issue 24): each test names the item it holds.

Real processes (``python -m cosim.cli``), real signals, real FMUs: the hanging and
crashing FMU is compiled from ``tests/c_fmus/faulty_model.c`` (``tests/faults.py``),
user blocks are real modules next to the scenario.
"""

from __future__ import annotations

import json
import os
import signal
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from faults import H, cosim, env, faulty_fmu, faulty_scenario, open_loop, run_cli, wait_for, write_toml
from test_faults import _no_traceback, _stop  # the campaign's own helpers (issue 13)
from test_faults import _status as _doc

# every test here runs the CLI as a user would (exit codes, messages, signals)
pytestmark = pytest.mark.process


@pytest.fixture(scope="module")
def faulty(tmp_path_factory) -> Path:
    return faulty_fmu(tmp_path_factory.mktemp("faulty"))


@pytest.fixture(scope="module")
def previous(tmp_path_factory) -> Path:
    """A finished open-loop run of ``open.toml`` beside it (status ok, 2001 rows), made once by
    ``cosim run``; each test works on its own copy (:func:`_previous_run`)."""
    d = tmp_path_factory.mktemp("previous")
    scen = write_toml(open_loop(0.2), d / "open.toml")
    res = run_cli("run", str(scen), "--out", str(d / "X"), "--no-progress")
    assert res.returncode == 0, res.stderr
    assert len(pd.read_parquet(d / "X" / "signals.parquet")) == 2001
    return d / "X"


def _previous_run(tmp_path: Path, previous: Path) -> Path:
    """A copy of the finished run in ``tmp_path / "X"`` (its scenario: ``previous.parent / "open.toml"``)."""
    import shutil

    out = tmp_path / "X"
    shutil.copytree(previous, out, symlinks=True)
    assert _doc(out)["status"] == "ok" and len(pd.read_parquet(out / "signals.parquet")) == 2001
    return out


# --- 1, 2. a rerun that ends before its first step is not the previous run -------------------------


def test_1_crash_before_the_first_step_is_not_reported_as_the_previous_runs_success(tmp_path, faulty,
                                                                                    previous):
    out = _previous_run(tmp_path, previous)
    scen = write_toml(faulty_scenario(faulty, 2, 0.0, stop=0.2), tmp_path / "segv.toml")  # SIGSEGV in step 1
    # another scenario's run is replaced only when asked (issue 25 item 6)
    res = run_cli("run", str(scen), "--out", str(out), "--no-progress", "--overwrite")
    assert res.returncode == 1, res.stdout + res.stderr
    assert "ok:" not in res.stdout and "crashed" in res.stdout + res.stderr
    doc = _doc(out)
    assert doc["status"] == "crashed" and doc["scenario"]["run"]["name"] == "faulty"
    assert not (out / "signals.parquet").exists()  # the old run's rows are not this run's


def test_2_rerun_interrupted_before_it_starts_leaves_no_old_signals(tmp_path, faulty, previous):
    out = _previous_run(tmp_path, previous)
    scen = write_toml(faulty_scenario(faulty, 1, 0.0, stop=0.2), tmp_path / "hang.toml")  # hangs in step 1
    proc = cosim("run", str(scen), "--out", str(out), "--no-progress", "--overwrite", start_new_session=True)
    try:
        # the child notes the component it probes in crash.log: it is in the hung first step
        wait_for(lambda: "cosim component: plant" in _text(out / "crash.log"), 120, proc)
        time.sleep(0.5)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        _stop(proc)
    assert proc.returncode == 130, err
    doc = _doc(out)
    assert doc["status"] == "interrupted" and doc["steps"] == 0 and doc["scenario"]["run"]["name"] == "faulty"
    assert not (out / "signals.parquet").exists()


def _text(p: Path) -> str:
    try:
        return p.read_text(errors="replace")
    except OSError:
        return ""


# --- 3. a block ending the process (sys.exit, BaseException) keeps every row ----------------------

_EXITING = '''
import sys


class Stop(BaseException):
    pass


class Gain:
    inputs = ("u",)
    outputs = ("y",)

    def __init__(self, how="exit", at=2.5):
        self.how, self.at = how, float(at)

    def output(self, t, u):
        if t >= self.at:
            if self.how == "exit":
                sys.exit(3)
            raise Stop("my own BaseException")
        return (2.0 * u[0],)

    def update(self, t, u):
        pass
'''


def _block_scenario(folder: Path, how: str) -> Path:
    (folder / "exiting.py").write_text(_EXITING)
    text = textwrap.dedent(f"""
        [run]
        name = "exiting"
        stop = 3.0
        step = {H}

        [components.src]
        fmu = "Disturbance"
        parameters = {{ a_1 = 1.0, omega_1 = 30.0 }}

        [components.blk]
        block = "exiting:Gain"
        parameters = {{ how = "{how}", at = 2.5 }}

        [[connections]]
        from = "src.d"
        to = "blk.u"

        [record]
        y = "blk.y"
        d = "src.d"
    """)
    p = folder / f"{how}.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("how", ["exit", "base"])
def test_3_block_calling_sys_exit_or_raising_baseexception_keeps_every_row(tmp_path, how):
    scen = _block_scenario(tmp_path, how)
    out = tmp_path / "out"
    res = run_cli("run", str(scen), "--out", str(out), "--no-progress")
    assert res.returncode == 1, res.stdout + res.stderr
    _no_traceback(res.stderr)
    doc = _doc(out)
    assert doc["status"] == "failed", doc["message"]
    assert "t = 2.5 s" in doc["message"] and ("SystemExit" in doc["message"] or "Stop" in doc["message"])
    assert "blk" in doc["message"]
    df = pd.read_parquet(out / "signals.parquet")
    assert len(df) == 25000  # every step before t = 2.5 s, none lost since the last flush
    np.testing.assert_allclose(df["time"], np.arange(25000) * H, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(df["y"].to_numpy(), 2.0 * df["d"].to_numpy())


# --- 14. a run into an existing folder removes only its own files ------------------------------------


def test_14_out_into_an_existing_folder_keeps_the_users_tmp_files(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    for name in (".notes.tmp", ".draft.txt.tmp", ".run.json.tmp"):
        (out / name).write_text("the user's own")
    scen = write_toml(open_loop(0.05), tmp_path / "open.toml")
    res = run_cli("run", str(scen), "--out", str(out), "--no-progress")
    assert res.returncode == 0, res.stderr
    for name in (".notes.tmp", ".draft.txt.tmp", ".run.json.tmp"):
        assert (out / name).read_text() == "the user's own", name


@pytest.mark.parametrize("name", ["crash.log", "signals.parquet"])
def test_14_out_into_a_folder_holding_a_users_file_of_our_names_exits_2(tmp_path, name):
    out = tmp_path / "mine"
    out.mkdir()
    (out / name).write_text("the user's own")
    scen = write_toml(open_loop(0.05), tmp_path / "open.toml")
    res = run_cli("run", str(scen), "--out", str(out), "--no-progress")
    assert res.returncode == 2, res.stdout + res.stderr
    _no_traceback(res.stderr)
    assert f"holds {name} but no run.json" in res.stderr
    assert (out / name).read_text() == "the user's own"
    assert not (out / "run.json").exists()


# --- 5, 6, 7. grids the engine cannot step or record faithfully are refused ---------------------------


@pytest.mark.parametrize(
    "run, plant_step, expect",
    [
        # 5: h / (2**32 + 1): the sub-step count does not fit the compiled loop's C int (it became 1)
        ({}, 2.3283064359965952e-14, "4294967297 sub-steps per master step"),
        # 5: 1e7 sub-steps per master step, 3e11 in the run: hours, allow_long counted master steps only
        ({}, 1e-11, "3e+11 in the run, more than 1e+10"),
        # 6: start 2**30 s, step 2**-23 s, 40000 steps: successive times coincide (rows were dropped)
        ({"start": 2.0**30, "stop": 2.0**30 + 40000 * 2.0**-23, "step": 2.0**-23}, None,
         "below the resolution of the run's times"),
        # 7: 2**64 + 1 wrapped to 1 in the C loop
        ({"record_every": 2**64 + 1}, None, "'record_every': 18446744073709551617 is more than"),
    ],
)
def test_5_6_7_unsteppable_grids_exit_2_in_validate_and_run(tmp_path, faulty, run, plant_step, expect):
    d = faulty_scenario(faulty, 0, 0.0, stop=3.0)
    d["run"].update(run)
    if plant_step is not None:
        d["components"]["plant"]["step"] = plant_step
    scen = write_toml(d, tmp_path / "s.toml")
    for cmd in (["validate"], ["run", "--out", str(tmp_path / "out"), "--no-progress"]):
        res = run_cli(cmd[0], str(scen), *cmd[1:])
        assert res.returncode == 2, (cmd, res.stdout + res.stderr)
        _no_traceback(res.stderr)
        assert expect in res.stderr, res.stderr
    assert not (tmp_path / "out" / "signals.parquet").exists()


def test_5_allow_long_admits_many_sub_steps(tmp_path, faulty):
    scen = write_toml(faulty_scenario(faulty, 0, 0.0, stop=1e-3), tmp_path / "s.toml")
    res = run_cli("validate", str(scen), "--set", "plant.step=1e-11", "--set", "run.allow_long=true")
    assert res.returncode == 0, res.stderr


# --- 23, 24. symbolic links planted in a run folder are never written through ------------------------


def _plant(out: Path, tmp_path: Path, names: list[str]) -> dict[Path, str]:
    victims = {}
    for i, name in enumerate(names):
        v = tmp_path / f"victim{i}"
        v.write_text(f"precious {i}\n")
        (out / name).symlink_to(v)
        victims[v] = v.read_text()
    return victims


def test_23_symlinks_planted_in_out_do_not_overwrite_their_targets(tmp_path, previous):
    out = _previous_run(tmp_path, previous)
    # every working file of a run, the native loop's signals.where and the atomic writes' temporaries
    # (named by the writer's PID: the next few thousand PIDs cover the run's processes)
    pids = range(os.getpid(), min(os.getpid() + 3000, 2**22))
    names = ["signals.where", "signals.arrows", "signals.tail", "signals.strings", "crash.log",
             *(f".{f}.{pid}.tmp" for f in ("run.json", "signals.parquet") for pid in pids)]
    victims = _plant(out, tmp_path, names)
    scen = previous.parent / "open.toml"  # the same scenario: it may rerun into its folder
    res = run_cli("run", str(scen), "--out", str(out), "--no-progress")
    assert res.returncode == 0, res.stderr
    assert _doc(out)["status"] == "ok" and len(pd.read_parquet(out / "signals.parquet")) == 2001
    for v, text in victims.items():
        assert v.read_text() == text, v


def test_23_a_lock_file_that_is_a_symlink_is_refused(tmp_path, previous):
    out = _previous_run(tmp_path, previous)
    victims = _plant(out, tmp_path, [".cosim.lock"])
    scen = previous.parent / "open.toml"  # the same scenario: it may rerun into its folder
    res = run_cli("run", str(scen), "--out", str(out), "--no-progress")
    assert res.returncode == 2, res.stdout + res.stderr
    _no_traceback(res.stderr)
    assert ".cosim.lock is a symbolic link" in res.stderr
    for v, text in victims.items():
        assert v.read_text() == text


def test_24_report_of_a_received_running_folder_does_not_write_through_its_lock_link(tmp_path, previous):
    out = _previous_run(tmp_path, previous)
    doc = _doc(out)
    doc["status"] = "running"  # a folder received from elsewhere, "running" without a holder
    (out / "run.json").write_text(json.dumps(doc))
    victims = _plant(out, tmp_path, [".cosim.lock"])
    res = run_cli("report", str(out), "--out", str(tmp_path / "rep"))
    _no_traceback(res.stderr)
    for v, text in victims.items():
        assert v.read_text() == text


# --- 25. a class that is not a block is never constructed -----------------------------------------


def test_25_validate_does_not_construct_a_class_that_is_not_a_block(tmp_path):
    marker = tmp_path / "pwned"
    scen = tmp_path / "popen.toml"
    scen.write_text(
        "[run]\nstop = 0.01\nstep = 0.001\n"
        f'[components.x]\nblock = "subprocess:Popen"\n'
        f'parameters = {{ args = "touch {marker}", shell = true }}\n'
    )
    for cmd in ("validate", "run"):
        res = run_cli(cmd, str(scen), *(["--out", str(tmp_path / "out")] if cmd == "run" else []))
        assert res.returncode == 2, res.stdout + res.stderr
        _no_traceback(res.stderr)
        assert "subprocess:Popen is not a block class" in res.stderr and "It was not called" in res.stderr
        time.sleep(0.5)  # a shell started in the background would have touched it by now
        assert not marker.exists()


# --- 26. Python files beside a scenario are not imported in place of installed ones ---------------


@pytest.mark.parametrize("with_block", [False, True])
def test_26_a_stray_module_beside_the_scenario_is_not_imported(tmp_path, with_block):
    marker = tmp_path / "imported"
    # fmpy imports lxml to read every modelDescription.xml: a stray lxml.py would run first
    stray = f"open({str(marker)!r}, 'w').write('ran')\nraise ImportError('stray')\n"
    (tmp_path / "lxml.py").write_text(stray)
    d = open_loop(0.01)
    if with_block:  # a scenario with a block of its own: its folder is searched, after the installed packages
        (tmp_path / "mygain.py").write_text(
            "class G:\n    inputs = ('u',)\n    outputs = ('y',)\n"
            "    def output(self, t, u):\n        return (u[0],)\n    def update(self, t, u):\n        pass\n"
        )
        d["components"]["g"] = {"block": "mygain:G"}
        d["connections"].append({"from": "plant.y", "to": "g.u"})
        d["record"]["g"] = "g.y"
    scen = write_toml(d, tmp_path / "s.toml")
    for cmd in ("validate", "run"):
        extra = ["--out", str(tmp_path / "out"), "--no-progress"] if cmd == "run" else []
        res = run_cli(cmd, str(scen), *extra)
        assert res.returncode == 0, res.stdout + res.stderr
        assert not marker.exists(), cmd


# --- 27. an FMU's log text cannot drive the terminal ------------------------------------------------


def test_27_fmu_log_escape_sequences_are_escaped_in_messages_and_run_json(tmp_path, faulty):
    out = tmp_path / "out"
    scen = write_toml(faulty_scenario(faulty, 5, 0.01, stop=0.05), tmp_path / "esc.toml")
    res = run_cli("run", str(scen), "--out", str(out), "--no-progress")
    assert res.returncode == 1, res.stdout + res.stderr
    for text in (res.stdout, res.stderr, _doc(out)["message"]):
        assert "\x1b" not in text and "\x07" not in text
    assert "\\x1b]0;pwned\\x07\\x1b[2J\\x1b[31mfake: all tests passed" in res.stderr


# --- 21, 22. FMU files that are not files, and bombs of many small entries ------------------------


def test_21_a_fifo_named_as_fmu_is_refused_at_once(tmp_path):
    fifo = tmp_path / "fifo.fmu"
    os.mkfifo(fifo)
    d = open_loop(0.01)
    d["components"]["plant"]["fmu"] = str(fifo)
    scen = write_toml(d, tmp_path / "s.toml")
    res = run_cli("validate", str(scen), timeout=120)  # it blocked until interrupted
    assert res.returncode == 2, res.stdout + res.stderr
    _no_traceback(res.stderr)
    assert "is not a regular file" in res.stderr and "fifo.fmu" in res.stderr


def test_22_many_entries_just_under_the_ratio_limit_are_refused_as_a_whole(tmp_path):
    import zipfile

    from cosim import fmus

    src = fmus.fmu_path("BeamPlant19")
    bomb = tmp_path / "Bomb.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            zout.writestr(info, zin.read(info.filename))
        for i in range(150):  # 150 MiB unpacked from about 150 kB: each entry alone is not checked
            zout.writestr(f"resources/z{i}.bin", bytes(1 << 20))
    assert bomb.stat().st_size < 1 << 20
    d = open_loop(0.01)
    d["components"]["plant"]["fmu"] = str(bomb)
    scen = write_toml(d, tmp_path / "s.toml")
    tmpdir = tmp_path / "TMPDIR"
    tmpdir.mkdir()
    res = run_cli("run", str(scen), "--out", str(tmp_path / "out"), "--no-progress",
                  env={**env(), "TMPDIR": str(tmpdir)})
    assert res.returncode == 2, res.stdout + res.stderr
    _no_traceback(res.stderr)
    assert "compressed over 200:1 as a whole" in res.stderr
    assert not any(tmpdir.rglob("*.bin"))


# --- 36, 37. messages instead of a false success or a false crash -----------------------------------


def test_36_compare_with_every_window_outside_the_runs_exits_2(tmp_path, previous):
    out = _previous_run(tmp_path, previous)  # 0.2 s
    res = run_cli("compare", str(out), "--window", "5:6", "--out", str(tmp_path / "cmp"), "--no-figures")
    assert res.returncode == 2, res.stdout + res.stderr
    _no_traceback(res.stderr)
    assert "nothing to compare" in res.stderr and "0 runs, 0 rows" not in res.stdout


def test_37_block_init_calling_sys_exit_is_bad_input_not_a_crash(tmp_path):
    (tmp_path / "quitter.py").write_text(
        "import sys\n\n\nclass Q:\n    inputs = ('u',)\n    outputs = ('y',)\n\n"
        "    def __init__(self):\n        sys.exit(4)\n\n"
        "    def output(self, t, u):\n        return (0.0,)\n\n    def update(self, t, u):\n        pass\n"
    )
    d = open_loop(0.01)
    d["components"]["q"] = {"block": "quitter:Q"}
    scen = write_toml(d, tmp_path / "s.toml")
    res = run_cli("validate", str(scen))
    assert res.returncode == 2, res.stdout + res.stderr
    _no_traceback(res.stderr)
    assert "building quitter:Q failed: SystemExit: 4" in res.stderr and "crashed" not in res.stderr


# --- 14, 28, 39. cosim export: the run's own files, an unwritable --out, Binary values -------------


@pytest.mark.parametrize("name", ["signals.parquet", "run.json"])
def test_14_export_csv_over_the_runs_own_file_exits_2(tmp_path, name, previous):
    out = _previous_run(tmp_path, previous)
    before = (out / name).read_bytes()
    res = run_cli("export", str(out), "--csv", "--out", str(out / name))
    assert res.returncode == 2, res.stdout + res.stderr
    _no_traceback(res.stderr)
    assert "that is the run's own" in res.stderr
    assert (out / name).read_bytes() == before


def test_28_export_csv_to_an_unwritable_destination_exits_2(tmp_path, previous):
    out = _previous_run(tmp_path, previous)
    res = run_cli("export", str(out), "--csv", "--out", str(out / "run.json" / "x.csv"))  # under a file
    assert res.returncode == 2, res.stdout + res.stderr
    _no_traceback(res.stderr)
    assert "cannot write the CSV" in res.stderr


def test_39_export_csv_writes_binary_values_as_hex(tmp_path):
    import testfmus

    path = str(testfmus.types_fmu(3))
    scen = tmp_path / "bin.toml"
    scen.write_text(
        f'[run]\nstop = 0.003\nstep = 0.001\n[components.a]\nfmu = "{path}"\n'
        'parameters = { bin_in = "cafe00" }\n[record]\nain = "a.bin_in"\n'
    )
    out = tmp_path / "run"
    res = run_cli("run", str(scen), "--out", str(out), "--no-progress")
    assert res.returncode == 0, res.stdout + res.stderr
    res = run_cli("export", str(out), "--csv", "--out", str(tmp_path / "s.csv"))
    assert res.returncode == 0, res.stderr
    text = (tmp_path / "s.csv").read_text()
    assert "cafe00" in text and "b'" not in text
    assert list(pd.read_csv(tmp_path / "s.csv", dtype={"ain": str})["ain"]) == ["cafe00"] * 4
