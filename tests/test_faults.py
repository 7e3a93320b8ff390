"""The fault campaign (issue 13): nothing lost, nothing hung, nothing misreported.

Real processes (``python -m cosim.cli``), real signals, real FMUs: the
hanging, crashing and exploding FMU is compiled here from
``tests/c_fmus/faulty_model.c`` with the project's FMU core
(``tests/faults.py``).  Each test names the item of issue 13 it holds.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from faults import (
    ROOT,
    H,
    alive,
    cosim,
    descendants,
    env,
    faulty_fmu,
    faulty_scenario,
    open_loop,
    run_cli,
    wait_for,
    write_toml,
    zip_bomb,
)

from cosim import fmus

SCEN = ROOT / "scenarios"


@pytest.fixture(scope="module")
def faulty(tmp_path_factory) -> Path:
    return faulty_fmu(tmp_path_factory.mktemp("faulty"))


def _status(out: Path) -> dict:
    return json.loads((out / "run.json").read_text())


def _no_traceback(err: str) -> None:
    assert "Traceback" not in err and "Fatal Python error" not in err, err


def _times(out: Path) -> np.ndarray:
    return pd.read_parquet(out / "signals.parquet")["time"].to_numpy()


def _fresh_tmp(tmp_path: Path) -> dict[str, str]:
    t = tmp_path / "TMPDIR"
    t.mkdir()
    return {**env(), "TMPDIR": str(t)}


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()


# --- 1. a lock on the run folder ----------------------------------------------------------------


@pytest.mark.process
def test_1_second_run_into_one_folder_exits_2_naming_folder_and_holder(tmp_path, faulty):
    out = tmp_path / "X"
    # the first run records one full batch (16384 rows), then hangs at t = 2 s until stopped
    scen = write_toml(faulty_scenario(faulty, 1, 2.0), tmp_path / "long.toml")
    first = cosim("run", str(scen), "--out", str(out), "--no-progress", start_new_session=True)
    try:
        wait_for(lambda: (out / "signals.arrows").exists(), 240, first)
        second = run_cli("run", str(scen), "--out", str(out), "--no-progress", "--set", "plant.mode=0")
        assert second.returncode == 2, second.stderr
        _no_traceback(second.stderr)
        assert str(out) in second.stderr and f"process {first.pid}" in second.stderr
        assert first.poll() is None  # the first run goes on, its files untouched
        first.send_signal(signal.SIGINT)
        _, err = first.communicate(timeout=60)
    finally:
        _stop(first)
    assert first.returncode == 130, err
    t = _times(out)
    assert len(t) == round(2.0 / H) + 1 and np.all(np.diff(t) > 0)
    assert _status(out)["status"] == "interrupted"


@pytest.mark.process
def test_1_second_sweep_into_one_out_exits_2(tmp_path):
    out = tmp_path / "study"
    sweep = SCEN / "sweep_small.toml"
    first = cosim("sweep", str(sweep), "--workers", "1", "--out", str(out), "--no-progress",
                  start_new_session=True)
    try:
        wait_for(lambda: (out / ".cosim.lock").exists(), 120, first)
        second = run_cli("sweep", str(sweep), "--workers", "1", "--out", str(out), "--no-progress")
        assert second.returncode == 2, second.stderr
        _no_traceback(second.stderr)
        assert str(out) in second.stderr and f"process {first.pid}" in second.stderr
    finally:
        _stop(first)


# --- 2. an interrupt inside a recorder flush --------------------------------------------------------

_FLUSH_PROBE = r"""
import json, os, signal, sys
from cosim.engine.output import recorder
from cosim.engine import run
from cosim.engine.model.scenario import Scenario

class SignalAfterWrite:
    # the real stream writer; SIGINT arrives right after the second batch is written
    def __init__(self, w):
        self.w, self.n = w, 0
    def write_batch(self, b):
        self.w.write_batch(b)
        self.n += 1
        if self.n == 2:
            os.kill(os.getpid(), signal.SIGINT)
    def close(self):
        self.w.close()

class Probe(recorder.Recorder):
    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.writer = SignalAfterWrite(self.writer)

run.Recorder = Probe
res = run.run_scenario(Scenario.from_dict(json.loads(sys.argv[1])), out_dir=sys.argv[2])
print(res.status)
"""


@pytest.mark.process
def test_2_signal_inside_a_flush_duplicates_no_row(tmp_path):
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-c", _FLUSH_PROBE, json.dumps(open_loop(5.0)), str(out)],
                         env=env(), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "interrupted"
    t = _times(out)
    assert len(t) >= 2 * 16384 and np.all(np.diff(t) > 0)  # no row twice, time never jumps back
    np.testing.assert_allclose(t, np.arange(len(t)) * H, rtol=0, atol=1e-9)


# --- 4. values outside a variable's range ----------------------------------------------------------


@pytest.mark.process
@pytest.mark.parametrize(
    "setting, expect",
    [
        ("dist.seed=99999999999999999999", "outside the range of Integer variable 'seed'"),
        ("dist.v0=-0.5", "below its declared min 0.0"),
    ],
)
def test_4_out_of_range_value_exits_2(setting, expect):
    res = run_cli("validate", str(SCEN / "paper_fig5.toml"), "--set", setting)
    assert res.returncode == 2, res.stderr
    _no_traceback(res.stderr)
    assert expect in res.stderr


@pytest.mark.process
def test_4_declared_max_of_a_test_fmu(tmp_path, faulty):
    scen = write_toml(faulty_scenario(faulty, 0, 0.0, stop=0.01), tmp_path / "s.toml")
    res = run_cli("validate", str(scen), "--set", "plant.mode=7")
    assert res.returncode == 2, res.stderr
    assert "'parameters.mode': 7 is above its declared max 5" in res.stderr


# --- 5. supervision: Ctrl-C, orphans, timeouts, dead folders -------------------------------------


@pytest.mark.process
def test_5_ctrl_c_stops_an_fmu_hung_in_native_code(tmp_path, faulty):
    out = tmp_path / "out"
    scen = write_toml(faulty_scenario(faulty, 1, 0.2), tmp_path / "hang.toml")
    proc = cosim("run", str(scen), "--out", str(out), "--no-progress", start_new_session=True)
    try:
        wait_for(lambda: out.joinpath("run.json").exists(), 120, proc)
        time.sleep(1.5)  # the child is in the endless doStep by now
        kids = descendants(proc.pid)
        assert kids
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C in a terminal
        _, err = proc.communicate(timeout=30)
        took = time.monotonic() - t0
    finally:
        _stop(proc)
    assert proc.returncode == 130, err
    _no_traceback(err)
    assert took < 10  # asked, 2 s of grace, killed
    doc = _status(out)
    assert doc["status"] == "interrupted"
    t = _times(out)
    assert len(t) == round(0.2 / H) + 1 and t[-1] == pytest.approx(0.2)
    assert not any(alive(k) for k in kids)


@pytest.mark.process
def test_5_child_dies_with_its_parent_and_the_folder_is_recovered_by_report(tmp_path, faulty):
    out = tmp_path / "out"
    scen = write_toml(faulty_scenario(faulty, 1, 0.2), tmp_path / "hang.toml")
    proc = cosim("run", str(scen), "--out", str(out), "--no-progress", start_new_session=True)
    try:
        wait_for(lambda: out.joinpath("run.json").exists(), 120, proc)
        time.sleep(1.0)
        kids = descendants(proc.pid)
        assert kids
        proc.send_signal(signal.SIGKILL)  # cosim itself, not its group
        proc.wait(timeout=30)
        wait_for(lambda: not any(alive(k) for k in kids), 10)  # no orphan
    finally:
        _stop(proc)
    assert _status(out)["status"] == "running"  # what the dead left
    rep = run_cli("report", str(out), "--out", str(tmp_path / "report"))
    _no_traceback(rep.stderr)
    doc = _status(out)
    assert doc["status"] == "crashed" and "died" in doc["message"]
    t = _times(out)
    assert len(t) == round(0.2 / H) + 1
    assert sorted(p.name for p in out.iterdir()) == ["run.json", "signals.parquet"]


@pytest.mark.process
def test_5_timeout_ends_a_hung_run_with_its_rows(tmp_path, faulty):
    out = tmp_path / "out"
    scen = write_toml(faulty_scenario(faulty, 1, 0.3), tmp_path / "hang.toml")
    # the timeout counts the child's start too: the child is forked warm (issue 22) and reaches the
    # hang at t = 0.3 s within about 3 s at load 4 here; 10 s leaves 3x that (it was 90 s, all waited)
    res = run_cli("run", str(scen), "--out", str(out), "--no-progress", "--timeout", "10")
    assert res.returncode == 1, res.stderr
    _no_traceback(res.stderr)
    assert "simulation timed out: timed out after 10 s at t ≈ 0.3 s" in res.stderr
    doc = _status(out)
    assert doc["status"] == "timed out"
    assert len(_times(out)) == round(0.3 / H) + 1


@pytest.mark.process
def test_5_validate_on_an_fmu_hung_in_its_first_step_stops_on_ctrl_c(tmp_path, faulty):
    scen = write_toml(faulty_scenario(faulty, 1, 0.0, stop=1.0), tmp_path / "hang0.toml")
    e = _fresh_tmp(tmp_path)
    proc = cosim("validate", str(scen), start_new_session=True, env=e)

    def probing() -> bool:  # the child notes the component it probes in its crash log
        return any("cosim component: plant" in p.read_text() for p in Path(e["TMPDIR"]).glob("*/crash.log"))

    try:
        wait_for(probing, 180, proc)
        time.sleep(1.0)  # in the probe's first doStep, which never returns
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        _stop(proc)
    assert proc.returncode == 130, err
    _no_traceback(err)


# --- 5, 7 and inheritance: the sweep and cosim paper ---------------------------------------------


@pytest.mark.process
def test_sweep_hanging_and_crashing_runs_fail_only_themselves(tmp_path, faulty):
    from cosim.engine.errors import UserError
    from cosim.study.sweep import Sweep, run_sweep

    base = faulty_scenario(faulty, 0, 0.05, stop=0.2)
    write_toml(base, tmp_path / "base.toml")
    # the runs are forked from a warm server: the hang is reached within 3 s even at load 4 (10 s: 3x)
    d = {"base": "base.toml", "name": "faults", "timeout": 10, "grid": {"plant.mode": [0, 1, 2]}}
    sweep = Sweep.from_dict(d, source=str(tmp_path / "faults.toml"), root=tmp_path)
    table = run_sweep(sweep, tmp_path / "out", workers=2, progress=False, report=False)
    assert list(table["status"]) == ["ok", "failed", "failed"], table[["status", "message"]]
    assert "timed out after 10 s" in table.loc[1, "message"]
    assert "SIGSEGV" in table.loc[2, "message"] and "'plant'" in table.loc[2, "message"]
    run = tmp_path / "out" / table.loc[1, "run_dir"]
    assert _status(run)["status"] == "timed out"
    assert len(_times(run)) == round(0.05 / H) + 1  # rows up to the hang kept
    crashed = tmp_path / "out" / table.loc[2, "run_dir"]
    assert _status(crashed)["status"] == "crashed" and len(_times(crashed)) == round(0.05 / H) + 1
    # an exploding archive among the sweep's FMUs is refused before any run, naming the axis value
    bomb = zip_bomb(faulty, tmp_path / "bomb.fmu", gib=0.05)
    d = {"base": "base.toml", "name": "bomb", "grid": {"plant.fmu": [str(faulty), str(bomb)]}}
    with pytest.raises(UserError, match="compressed over 200:1"):
        run_sweep(Sweep.from_dict(d, source=str(tmp_path / "bomb.toml"), root=tmp_path), tmp_path / "b",
                  workers=1, progress=False, report=False)
    assert not (tmp_path / "b").exists()


@pytest.mark.process
def test_paper_hanging_and_crashing_runs_fail_only_themselves(tmp_path, faulty):
    from cosim.study.paper import run_paper

    sdir = tmp_path / "scenarios"
    sdir.mkdir()
    hang = faulty_scenario(faulty, 1, 0.05, stop=0.2)
    hang["run"]["timeout"] = 10  # counts the child's start (forked warm: within 3 s even at load 4)
    write_toml(hang, sdir / "hangs.toml")
    write_toml(faulty_scenario(faulty, 2, 0.05, stop=0.2), sdir / "crashes.toml")
    write_toml(open_loop(0.05), sdir / "fine.toml")
    runs, _ = run_paper(tmp_path / "out", workers=2, names=["hangs", "crashes", "fine"], scenario_dir=sdir)
    by = {r.name: r for r in runs}
    assert by["fine"].status == "ok"
    assert by["hangs"].status == "timed out" and "timed out after 10 s" in by["hangs"].message
    assert by["crashes"].status == "crashed" and "SIGSEGV" in by["crashes"].message
    assert len(_times(tmp_path / "out" / "runs" / "hangs")) == round(0.05 / H) + 1


# --- 6. Ctrl-C on a pythonfmu FMU ------------------------------------------------------------------

SLEEPY = '''
import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class Sleepy(Fmi2Slave):
    """y = u, one millisecond of sleep per step (a slow vendor model in Python)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        time.sleep(0.001)
        self.y = self.u
        return True
'''


@pytest.fixture(scope="module")
def sleepy(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("sleepy")
    src = folder / "Sleepy.py"
    src.write_text(SLEEPY)
    subprocess.run([Path(sys.executable).with_name("pythonfmu"), "build", "-f", str(src), "-d", str(folder)],
                   check=True, capture_output=True)
    return folder / "Sleepy.fmu"


@pytest.mark.process
@pytest.mark.parametrize("attempt", range(3))
def test_6_ctrl_c_on_a_pythonfmu_plant_is_an_interrupt(tmp_path, sleepy, attempt):
    out = tmp_path / "out"
    d = {
        "run": {"name": "sleepy", "stop": 100.0, "step": 1e-3},
        "components": {
            "src": {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 3.0}},
            "plant": {"fmu": str(sleepy)},
        },
        "connections": [{"from": "src.d", "to": "plant.u"}],
        "record": {"y": "plant.y"},
    }
    scen = write_toml(d, tmp_path / "sleepy.toml")
    proc = cosim("run", str(scen), "--out", str(out), "--no-progress", start_new_session=True)
    try:
        wait_for(lambda: out.joinpath("run.json").exists(), 120, proc)
        time.sleep(1.0 + 0.3 * attempt)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        _stop(proc)
    assert proc.returncode == 130, err
    _no_traceback(err)
    assert "crashed" not in err and "Fatal" not in err
    assert _status(out)["status"] == "interrupted"
    assert len(_times(out)) > 10


@pytest.mark.process
def test_6_an_fmu_dying_at_once_on_ctrl_c_is_still_an_interrupt(tmp_path, faulty):
    """Ctrl-C reaches the child's process group too; a child that dies of it at once is interrupted.

    The supervisor saw the child's end before it looked at its own Ctrl-C flag and reported a crash
    (exit 1): a race that a pythonfmu plant crashing while it shut down hit now and then.
    """
    out = tmp_path / "out"
    scen = write_toml(faulty_scenario(faulty, 4, 0.0, stop=1000.0), tmp_path / "dies.toml")
    proc = cosim("run", str(scen), "--out", str(out), "--no-progress", start_new_session=True)
    try:
        wait_for(lambda: out.joinpath("run.json").exists(), 120, proc)
        time.sleep(1.0)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        _stop(proc)
    assert proc.returncode == 130, err
    _no_traceback(err)
    assert _status(out)["status"] == "interrupted"
    assert len(_times(out)) > 10


# --- 7. zip bombs and leftovers in TMPDIR ----------------------------------------------------------


@pytest.mark.process
def test_7_zip_bomb_is_refused_before_extracting_and_leaves_nothing(tmp_path, faulty):
    bomb = zip_bomb(faulty, tmp_path / "bomb.fmu", gib=0.05)
    assert bomb.stat().st_size < 2_000_000
    scen = write_toml(faulty_scenario(bomb, 0, 0.0, stop=0.01), tmp_path / "b.toml")
    e = _fresh_tmp(tmp_path)
    for cmd in ("validate", "run"):
        res = run_cli(cmd, str(scen), "--out", str(tmp_path / "o"), env=e) if cmd == "run" else \
            run_cli(cmd, str(scen), env=e)
        assert res.returncode == 2, res.stderr
        _no_traceback(res.stderr)
        assert "resources/zeros.bin' is compressed over 200:1" in res.stderr
        assert list(Path(e["TMPDIR"]).iterdir()) == []
    # the limit is settable: with a higher one the same archive runs
    ok = run_cli("validate", str(scen), env={**e, "COSIM_ARCHIVE_MAX_RATIO": "100000"})
    assert ok.returncode == 0, ok.stderr
    assert list(Path(e["TMPDIR"]).iterdir()) == []


@pytest.mark.process
def test_7_zip_bomb_lying_about_its_size_is_stopped_while_extracting(tmp_path, faulty):
    bomb = zip_bomb(faulty, tmp_path / "liar.fmu", gib=0.05, lie=True)
    with zipfile.ZipFile(bomb) as z:
        assert z.getinfo("resources/zeros.bin").file_size == 1000  # passes the declared-size checks
    scen = write_toml(faulty_scenario(bomb, 0, 0.0, stop=0.01), tmp_path / "b.toml")
    e = _fresh_tmp(tmp_path)
    res = run_cli("validate", str(scen), env=e)
    assert res.returncode == 2, res.stderr
    _no_traceback(res.stderr)
    assert "refusing FMU" in res.stderr and "zeros.bin" in res.stderr
    assert list(Path(e["TMPDIR"]).iterdir()) == []


@pytest.mark.process
def test_7_crashed_killed_and_timed_out_runs_leave_no_extracted_fmus(tmp_path, faulty):
    e = _fresh_tmp(tmp_path)
    tmp = Path(e["TMPDIR"])
    stale = tmp / "cosim_fmu_999999_stale"  # a dead process's folder (PID 999999 does not exist)
    stale.mkdir()
    crash = write_toml(faulty_scenario(faulty, 2, 0.05, stop=1.0), tmp_path / "crash.toml")
    res = run_cli("run", str(crash), "--out", str(tmp_path / "c"), "--no-progress", env=e)
    assert res.returncode == 1 and "SIGSEGV" in res.stderr, res.stderr
    hang = write_toml(faulty_scenario(faulty, 1, 0.05, stop=1.0), tmp_path / "hang.toml")
    res = run_cli("run", str(hang), "--out", str(tmp_path / "h"), "--no-progress", "--timeout", "10", env=e)
    assert res.returncode == 1 and "timed out" in res.stderr, res.stderr
    assert list(tmp.iterdir()) == []


# --- 8. validate runs no FMU or block code in its own process -------------------------------------


@pytest.mark.process
def test_8_validate_reports_a_crash_in_the_first_step_like_a_run(tmp_path, faulty):
    scen = write_toml(faulty_scenario(faulty, 2, 0.0, stop=1.0), tmp_path / "crash0.toml")
    res = run_cli("validate", str(scen))
    assert res.returncode == 1, (res.returncode, res.stderr)
    _no_traceback(res.stderr)
    assert "the FMU of component 'plant' crashed the process (SIGSEGV) while validating" in res.stderr


@pytest.mark.process
def test_8_validate_does_not_call_a_function_given_as_block(tmp_path):
    marker = tmp_path / "pwned"
    scen = tmp_path / "sys.toml"
    scen.write_text(
        "[run]\nstop = 0.01\nstep = 0.001\n"
        f'[components.x]\nblock = "os:system"\nparameters = {{ command = "touch {marker}" }}\n'
    )
    res = run_cli("validate", str(scen))
    assert res.returncode == 2, res.stderr
    assert "not a class" in res.stderr and not marker.exists()


# --- 9. a full disk --------------------------------------------------------------------------------


@pytest.fixture
def small_disk(tmp_path):
    """A tmpfs of a given size (root only; CI runs as root on this kind of machine)."""
    mounted = []

    def mount(size: str) -> Path:
        d = tmp_path / f"disk{len(mounted)}"
        d.mkdir()
        res = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(d)],
                             capture_output=True, text=True)
        if res.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here (needs root): {res.stderr.strip()}")
        mounted.append(d)
        return d

    yield mount
    for d in mounted:
        subprocess.run(["umount", "-l", str(d)], capture_output=True)


@pytest.mark.process
@pytest.mark.parametrize("size", ["2m", "300k"])
def test_9_full_disk_fails_the_run_with_one_message_and_readable_rows(tmp_path, small_disk, size):
    disk = small_disk(size)
    out = disk / "run"
    scen = write_toml(open_loop(200.0), tmp_path / "long.toml")
    res = run_cli("run", str(scen), "--out", str(out), "--no-progress")
    assert res.returncode == 1, res.stderr
    _no_traceback(res.stderr)
    assert "SIGBUS" not in res.stderr and "crashed" not in res.stderr
    lines = [ln for ln in res.stderr.splitlines() if "no space left on device while writing" in ln]
    assert len(lines) == 1, res.stderr
    doc = _status(out)
    assert doc["status"] == "failed" and "no space left on device while writing" in doc["message"]
    names = sorted(p.name for p in out.iterdir())
    if size == "2m":  # rows reached the disk: they are readable
        t = _times(out)
        assert len(t) > 16384 and np.all(np.diff(t) > 0)
        assert names == ["run.json", "signals.parquet"]
    assert not [n for n in names if n.endswith(".tmp")]


@pytest.mark.process
def test_9_recovery_on_a_full_disk_does_not_crash(tmp_path, small_disk):
    from cosim.engine.output.runfolder import recover_run

    disk = small_disk("3m")
    out = disk / "run"
    # made before the run: on a loaded machine the run can fill the disk before it is killed, and a
    # new file could then not even be created (ENOSPC on open)
    filler = disk / "filler"
    filler.touch()
    code = ("import sys, json; from cosim.engine.run import run_scenario; "
            "from cosim.engine.model.scenario import Scenario; "
            "run_scenario(Scenario.from_dict(json.loads(sys.argv[1])), out_dir=sys.argv[2])")
    # paced at 2x: 20,000 rows (~0.5 MB) a second, so the kill lands seconds before the 3 MB disk is
    # full (at full speed a poll delayed by a loaded machine let the run fill it and end "failed" first)
    scen = open_loop(300.0)
    scen["run"]["realtime"] = 2.0
    args = [sys.executable, "-c", code, json.dumps(scen), str(out)]
    proc = subprocess.Popen(args, env=env())
    try:
        arrows = out / "signals.arrows"
        wait_for(lambda: arrows.exists() and arrows.stat().st_size > 900_000, 120, None)
        proc.kill()
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    try:
        with open(filler, "r+b") as f:  # the disk is full now
            while True:
                f.write(bytes(1 << 16))
    except OSError:  # ENOSPC
        pass
    res = recover_run(out, signal.SIGKILL)  # converts through memory when it can, says so when not
    assert res is not None and res.status == "crashed"
    filler.unlink(missing_ok=True)  # room again: the next reader converts what is there
    from cosim.engine.output.runfolder import recover_if_dead

    recover_if_dead(out)
    assert len(_times(out)) > 16384


# --- 10. bad input exits 2 with a message ----------------------------------------------------------


def _bad(tmp_path: Path, name: str, text: str | bytes) -> Path:
    p = tmp_path / name
    (p.write_bytes if isinstance(text, bytes) else p.write_text)(text)
    return p


FIG5 = str(SCEN / "paper_fig5.toml")


def _cases(tmp_path: Path, faulty: Path) -> list[tuple[list[str], str]]:
    ok = "[run]\nstop = 1.0\nstep = 0.001\n[components.g]\nblock = \"Gain\"\n"
    _bad(tmp_path, "boom_blk.py", "class Boom:\n    inputs = ('u',)\n    outputs = ('y',)\n"
                                        "    def __init__(self, h):\n        raise KeyError('gain')\n"
                                        "    def output(self, t, u):\n        return (0.0,)\n"
                                        "    def update(self, t, u):\n        pass\n")
    folder_fmu = tmp_path / "x.fmu"
    folder_fmu.mkdir()
    (tmp_path / "afile").write_text("x")
    unreadable = tmp_path / "unreadable.fmu"
    unreadable.symlink_to("/proc/self/mem")  # a file even root cannot read (EIO)
    dup = tmp_path / "dup.fmu"
    with zipfile.ZipFile(fmus.fmu_path("NominalPlant3")) as zin, zipfile.ZipFile(dup, "w") as zout:
        for info in zin.infolist():
            zout.writestr(info, zin.read(info.filename))
        zout.writestr("modelDescription.xml", zin.read("modelDescription.xml"))

    def fmu_scen(name: str, fmu: str) -> str:
        return str(_bad(tmp_path, name, f'[run]\nstop = 0.01\nstep = 0.001\n[components.p]\nfmu = "{fmu}"\n'))

    ev = _bad(tmp_path, "ev.toml", "[run]\nstop = 0.01\nstep = 0.001\n[components.dist]\n"
                                   'fmu = "Disturbance"\n[[events]]\ntime = 0.005\naction = "set"\n'
                                   'target = "dist.seed"\nvalue = 1.5\n')
    return [
        (["run", str(_bad(tmp_path, "bin.toml", bytes(range(256))))], "not a text file"),
        (["run", str(_bad(tmp_path, "latin1.toml", "[run]\nname = \"caf\xe9\"\n".encode("latin-1")))],
         "not a text file"),
        (["run", "/proc/self/mem"], "cannot be read"),
        (["validate", str(_bad(tmp_path, "deep.toml", "a = " + "[" * 20000 + "]" * 20000 + "\n"))],
         "nested too deeply"),
        (["validate", str(_bad(tmp_path, "stopinf.toml", ok.replace("stop = 1.0", "stop = inf")))],
         "'stop': must be a finite number"),
        (["validate", str(_bad(tmp_path, "stepnan.toml", ok.replace("step = 0.001", "step = nan")))],
         "'step': must be a finite number"),
        (["validate", FIG5, "--set", "run.start=-inf"], "'start': must be a finite number"),
        (["validate", FIG5, "--set", "run.step=nan"], "'step': must be a finite number"),
        (["validate", FIG5, "--set", "ctrl.N=1e400"], "cannot set 'ctrl.N'"),  # Scenario.set checks it
        (["validate", FIG5, "--set", "run.name=" + "n" * 300], "too long for a folder name"),
        (["validate", FIG5, "--set", "run.name=a/b"], "must be a plain name"),
        (["validate", FIG5, "--set", "run.name=.."], "must be a plain name"),
        (["validate", FIG5, "--set", "run.step=1e-300"], "allow_long = true"),
        (["run", FIG5, "--out", str(tmp_path / "afile")], "is a file, not a folder"),
        (["run", FIG5, "--out", str(tmp_path / "afile" / "sub")], "is a file, not a folder"),
        (["validate", str(_bad(tmp_path, "boom.toml", "[run]\nstop = 0.01\nstep = 0.001\n"
                                                       "[components.b]\nblock = \"boom_blk:Boom\"\n"))],
         "building boom_blk:Boom failed: KeyError"),
        (["validate", str(_bad(tmp_path, "in5.toml", ok + "inputs = 5\n"))], "'inputs': must be a table"),
        (["validate", fmu_scen("dirfmu.toml", str(folder_fmu))], "is a folder, not an FMU file"),
        (["validate", fmu_scen("memfmu.toml", str(unreadable))], "cannot be read"),
        (["validate", fmu_scen("dupfmu.toml", str(dup))], "holds 'modelDescription.xml' 2 times"),
        (["validate", str(ev)], "[[events]] #1"),
        (["sweep", str(_bad(tmp_path, "bin_sweep.toml", b"\xff\xfe\x00binary"))], "not a text file"),
    ]


@pytest.mark.process
def test_10_bad_input_exits_2_with_a_message(tmp_path, faulty):
    failures = []
    for args, expect in _cases(tmp_path, faulty):
        res = run_cli(*args, cwd=tmp_path)
        if res.returncode != 2 or "Traceback" in res.stderr or expect not in res.stderr:
            failures.append((args[-1][-60:], res.returncode, res.stderr[-400:]))
    assert not failures, "\n".join(map(str, failures))


@pytest.mark.process
def test_10_read_only_out_exits_2(tmp_path, small_disk):
    disk = small_disk("1m")
    subprocess.run(["mount", "-o", "remount,ro", str(disk)], check=True)
    res = run_cli("run", FIG5, "--out", str(disk / "run"), "--no-progress")
    assert res.returncode == 2, res.stderr
    _no_traceback(res.stderr)
    assert f"--out {disk / 'run'}" in res.stderr
