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
from faults import H, cosim, faulty_fmu, faulty_scenario, open_loop, run_cli, wait_for, write_toml


@pytest.fixture(scope="module")
def faulty(tmp_path_factory) -> Path:
    return faulty_fmu(tmp_path_factory.mktemp("faulty"))


def _doc(out: Path) -> dict:
    return json.loads((out / "run.json").read_text())


def _no_traceback(err: str) -> None:
    assert "Traceback" not in err and "Fatal Python error" not in err, err


def _stop(proc) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()


def _previous_run(tmp_path: Path) -> Path:
    """A finished open-loop run in ``X`` (status ok, 2001 rows)."""
    out = tmp_path / "X"
    scen = write_toml(open_loop(0.2), tmp_path / "open.toml")
    res = run_cli("run", str(scen), "--out", str(out), "--no-progress")
    assert res.returncode == 0, res.stderr
    assert len(pd.read_parquet(out / "signals.parquet")) == 2001
    return out


# --- 1, 2. a rerun that ends before its first step is not the previous run -------------------------


def test_1_crash_before_the_first_step_is_not_reported_as_the_previous_runs_success(tmp_path, faulty):
    out = _previous_run(tmp_path)
    scen = write_toml(faulty_scenario(faulty, 2, 0.0, stop=0.2), tmp_path / "segv.toml")  # SIGSEGV in step 1
    res = run_cli("run", str(scen), "--out", str(out), "--no-progress")
    assert res.returncode == 1, res.stdout + res.stderr
    assert "ok:" not in res.stdout and "crashed" in res.stdout + res.stderr
    doc = _doc(out)
    assert doc["status"] == "crashed" and doc["scenario"]["run"]["name"] == "faulty"
    assert not (out / "signals.parquet").exists()  # the old run's rows are not this run's


def test_2_rerun_interrupted_before_it_starts_leaves_no_old_signals(tmp_path, faulty):
    out = _previous_run(tmp_path)
    scen = write_toml(faulty_scenario(faulty, 1, 0.0, stop=0.2), tmp_path / "hang.toml")  # hangs in step 1
    proc = cosim("run", str(scen), "--out", str(out), "--no-progress", start_new_session=True)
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
