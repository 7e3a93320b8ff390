"""The fault campaign, round 3 (issue 24, items 9, 13, 16-20): each test names the item it holds.

Real processes (``python -m cosim.cli`` and scripts), real signals, real FMUs built from the
project's C sources (``tests/c_fmus/faulty_model.c`` hangs or segfaults, ``fmus/c/test_bounce.c``
is the bouncing mass, ``fmus/c/test_array_ss.c`` the array FMU).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import ssp_handmade
import testfmus
from faults import (
    ROOT,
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
)
from test_faults import _no_traceback, _stop  # the campaign's own helpers (issue 13)
from test_faults_messages import _one_error  # one error: line, the exit code, no traceback

from cosim.engine.errors import UserError
from cosim.study.metrics import last_window_rms
from cosim.study.sweep.spec import load_sweep

# --- 9. SSP components whose flattened names collide ---------------------------------------------------


@pytest.mark.process
def test_9_ssp_components_whose_flattened_names_collide_exit_2_naming_both(tmp_path):
    # the hand-made SSP's system `sub` holds `plant`; a top-level component `sub.plant` beside it
    twin = (
        '      <ssd:Component name="sub.plant" source="resources/NominalPlant3.fmu">\n'
        '        <ssd:Connectors><ssd:Connector name="u" kind="input"><ssc:Real/></ssd:Connector>'
        "</ssd:Connectors>\n"
        "      </ssd:Component>\n"
        '      <ssd:System name="sub">'
    )
    ssd = ssp_handmade.SSD_TEXT.replace('      <ssd:System name="sub">', twin, 1)
    ssp = ssp_handmade.write_ssp(tmp_path / "clash.ssp", ssd)
    line = ssp_handmade.line_of(ssd, 'name="sub.plant"')
    for cmd in (["validate", str(ssp)], ["run", str(ssp), "--out", str(tmp_path / "run"), "--no-progress"]):
        err = _one_error(run_cli(*cmd))
        assert "component 'plant' of system 'sub' and the component 'sub.plant'" in err, err
        assert f"at line {line}" in err, err
        assert "rename one of them" in err
    assert not (tmp_path / "run" / "signals.parquet").exists()


# --- 17. a structural parameter sizing an array beyond any use ------------------------------------


def _limit_memory(gib: float):
    """preexec_fn: the process may map at most ``gib`` GiB (the old code took 15 GB; fail, not swap)."""
    import resource

    def limit() -> None:
        n = int(gib * (1 << 30))
        resource.setrlimit(resource.RLIMIT_AS, (n, n))
    return limit


@pytest.fixture(scope="module")
def array_scenario(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("arrays")
    scen = d / "arr.toml"
    scen.write_text(f'[run]\nstop = 0.01\nstep = 0.01\n[components.p]\nfmu = "{testfmus.array_ss_fmu()}"\n'
                    '[record]\ny = "p.y"\n')
    return scen


@pytest.mark.process
@pytest.mark.parametrize("key, value, var, shape", [
    ("m", 100000000, "u", "[100000000], 1e+08 elements (m = 100000000)"),  # 15.4 GB and still running
    ("r", 4294967296, "y", "[4294967296], 4.29e+09 elements (r = 4294967296)"),  # MemoryError traceback
    ("n", 5000, "A", "[5000x5000], 2.5e+07 elements (n = 5000)"),  # a parameter matrix, n x n
])
def test_17_structural_parameter_sizing_a_huge_array_exits_2_naming_it(array_scenario, key, value, var,
                                                                        shape):
    for cmd in ("validate", "run"):
        extra = ["--out", str(array_scenario.parent / "run"), "--no-progress"] if cmd == "run" else []
        r = run_cli(cmd, str(array_scenario), "--set", f"p.{key}={value}", *extra, timeout=120,
                    preexec_fn=_limit_memory(3))
        err = _one_error(r)
        assert f"key 'parameters.{key}': array variable {var!r} would have shape {shape}" in err, err
        assert "more than 1000000 (environment COSIM_ARRAY_MAX_ELEMENTS lifts the limit)" in err


@pytest.mark.process
def test_17_the_array_limit_is_an_environment_setting(array_scenario):
    r = run_cli("validate", str(array_scenario), "--set", "p.n=4")
    assert r.returncode == 0, r.stderr
    r = run_cli("validate", str(array_scenario), "--set", "p.n=4",
                env={**env(), "COSIM_ARRAY_MAX_ELEMENTS": "15"})
    err = _one_error(r)
    assert "array variable 'A' would have shape [4x4], 16 elements (n = 4): more than 15" in err, err


# --- 18. a study too large to expand is refused, unless it says so ----------------------------------


def _sweep_file(folder: Path, body: str) -> Path:
    p = folder / "big.toml"
    p.write_text(f'base = "{ROOT / "scenarios" / "paper_fig5.toml"}"\nname = "big"\n{body}')
    return p


@pytest.mark.process
@pytest.mark.parametrize("body, expect", [
    # 9.1 GB in 120 s before any run started
    ('[[random]]\nsamples = 1000000000\nseed = 1\n"dist.v0" = { uniform = [0.0, 0.1] }\n',
     "[random #1] 'samples' = 1000000000: more than max_runs = 10000"),
    ('[seeds]\nkey = "dist.seed"\nrepetitions = 1000000000\n',
     "[seeds] 'repetitions' = 1000000000: more than max_runs = 10000"),
    # each axis is small, their product is not
    ('[grid]\n"ctrl.N" = [' + ", ".join(str(k) for k in range(1, 101)) + ']\n'
     '"dist.seed" = [' + ", ".join(str(k) for k in range(1, 201)) + ']\n',
     "the study would have 2e+04 runs ([grid] 100 x [grid] 200), more than max_runs = 10000"),
])
def test_18_a_sweep_of_more_than_max_runs_exits_2_naming_the_key(tmp_path, body, expect):
    sweep = _sweep_file(tmp_path, body)
    out = tmp_path / "out"
    r = run_cli("sweep", str(sweep), "--workers", "1", "--out", str(out), "--no-progress", timeout=120,
                preexec_fn=_limit_memory(3))
    err = _one_error(r)
    assert expect in err and "set the top-level key max_runs to allow a study this large" in err, err
    assert not out.exists()  # refused before any folder is made


def test_18_max_runs_admits_a_larger_study(tmp_path):
    body = '[[random]]\nsamples = 12000\nseed = 1\n"dist.v0" = { uniform = [0.0, 0.1] }\n'
    with pytest.raises(UserError, match="'samples' = 12000: more than max_runs = 10000"):
        load_sweep(_sweep_file(tmp_path, body))
    sweep = load_sweep(_sweep_file(tmp_path, "max_runs = 12000\n" + body))
    assert len(sweep.points()) == 12000
    with pytest.raises(UserError, match="'max_runs' must be a positive integer"):
        load_sweep(_sweep_file(tmp_path, "max_runs = true\n" + body))


# --- 13. a Zeno model in Model Exchange fails instead of passing as ok ---------------------------------


@pytest.mark.process
@pytest.mark.parametrize("fmi", [2, 3])
def test_13_zeno_bouncing_mass_fails_naming_component_and_time_with_rows_kept(tmp_path, fmi):
    g, e, h0 = 9.81, 0.7, 1.0  # BouncingMass defaults; v_min = 0: it never comes to rest
    scen = tmp_path / "zeno.toml"
    scen.write_text(f'[run]\nname = "zeno"\nstop = 3.0\nstep = 0.01\n[components.ball]\n'
                    f'fmu = "{testfmus.bounce_fmu(fmi)}"\nparameters = {{ v_min = 0.0 }}\n'
                    '[record]\nh = "ball.h"\nn = "ball.bounces"\n')
    out = tmp_path / "out"
    r = run_cli("run", str(scen), "--out", str(out), "--no-progress")
    _no_traceback(r.stderr)
    assert r.returncode == 1, r.stdout + r.stderr  # it exited 0, "ok", the mass 0.96 m below the floor
    doc = json.loads((out / "run.json").read_text())
    assert doc["status"] == "failed"
    msg = doc["message"]
    assert "component 'ball' at t = 2.55 s" in msg and "events accumulate (Zeno behaviour)" in msg, msg
    # the bounces accumulate at t_inf = sqrt(2 h0 / g) (1 + e) / (1 - e) (the geometric series of the
    # flight times 2 e^k sqrt(2 h0 / g)): the message's estimate is within the last gap of it
    t_inf = math.sqrt(2 * h0 / g) * (1 + e) / (1 - e)
    meet = float(msg.split("would meet near t = ")[1].split(" s")[0])
    assert abs(meet - t_inf) < 1e-5, (meet, t_inf)
    df = pd.read_parquet(out / "signals.parquet")  # every row before the failing step, on disk
    np.testing.assert_allclose(df["time"], np.arange(256) * 0.01, rtol=0, atol=1e-12)
    assert (df["h"] >= -1e-9).all() and df["n"].iloc[-1] < 33


# --- 16. the parent of a long run stays small: the summary reads the rows in bounded memory ----------

_PEAK = """
import resource, sys
from cosim.cli import main
rc = main(sys.argv[1:])
print(f"PARENT_PEAK_KB {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}", file=sys.stderr)
sys.exit(rc)
"""


def _parent_peak_kb(tmp_path: Path, scen: Path, stop: float) -> tuple[int, str]:
    """The peak RSS of the ``cosim run`` process itself (its forked child not counted), and its stdout."""


    r = subprocess.run([sys.executable, "-c", _PEAK, "run", str(scen), "--set", f"run.stop={stop}",
                        "--out", str(tmp_path / f"run{stop:g}"), "--no-progress"],
                       cwd=ROOT, env=env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return int(r.stderr.split("PARENT_PEAK_KB ")[1].split()[0]), r.stdout


@pytest.mark.process
@pytest.mark.slow
def test_16_the_parent_of_a_1e7_step_run_reads_its_summary_in_bounded_memory(tmp_path):
    scen = tmp_path / "long.toml"  # one Disturbance FMU: 0.2 us per step in the native loop
    scen.write_text('[run]\nname = "long"\nstop = 10.0\nstep = 1e-6\nallow_long = true\n'
                    '[components.dist]\nfmu = "Disturbance"\nparameters = { a_1 = 1.0, omega_1 = 37.3 }\n'
                    '[record]\ny = "dist.d"\n')
    short, _ = _parent_peak_kb(tmp_path, scen, 0.001)
    long, out = _parent_peak_kb(tmp_path, scen, 10.0)  # 1e7 steps, 1e7 rows
    # reading time and y whole took the parent from 86 MB to 617 MB here (8.7 GB for 1e8 steps)
    assert long - short < 64 * 1024, (short, long)
    assert "10000000 steps" in out and "RMS(y) 0.7071 over steady [1.5, 10) s" in out, out
    # the streamed RMS against the whole column, read here
    table = pq.read_table(tmp_path / "run10" / "signals.parquet")
    t, y = table.column("time").to_numpy(), table.column("y").to_numpy()
    sel = (t >= 1.5) & (t < 10.0)

    alias, name, a, b, value = last_window_rms(tmp_path / "run10")
    assert (alias, name, a, b) == ("y", "steady", 1.5, 10.0)
    assert value == pytest.approx(np.sqrt(np.mean(y[sel] ** 2)), rel=1e-12)


# --- 19. cosim identify runs the plant in the supervised child, as run and validate do -----------------


@pytest.fixture(scope="module")
def faulty(tmp_path_factory) -> Path:
    return faulty_fmu(tmp_path_factory.mktemp("faulty"))


def _identify(fmu: Path, mode: int, out: Path) -> list[str]:
    return ["identify", str(fmu), "--input", "u", "--output", "y", "--param", f"mode={mode}",
            "--param", "at=0.01", "--out", str(out)]


@pytest.mark.process
def test_19_identify_of_a_segfaulting_fmu_exits_1_naming_the_component_and_leaves_no_files(tmp_path, faulty):
    tmp = tmp_path / "TMP"
    tmp.mkdir()
    r = run_cli(*_identify(faulty, 2, tmp_path / "id"), env={**env(), "TMPDIR": str(tmp)}, timeout=120)
    _no_traceback(r.stderr)
    assert r.returncode == 1, (r.returncode, r.stdout, r.stderr)  # it died by SIGSEGV (139), no output
    assert "the identification experiment crashed" in r.stderr, r.stderr
    assert "the FMU of component 'plant' crashed the process (SIGSEGV) at t ≈ 0.01 s" in r.stderr, r.stderr
    assert not any(tmp.iterdir())  # the extracted FMU went with the child's folder


@pytest.mark.process
def test_19_ctrl_c_stops_identify_of_an_fmu_hung_in_native_code(tmp_path, faulty):
    out = tmp_path / "id"
    proc = cosim(*_identify(faulty, 1, out), start_new_session=True)
    try:
        wait_for(lambda: (out / "experiment" / "run.json").exists(), 120, proc)  # the experiment runs
        time.sleep(1.5)  # t = 0.01 s is 100 steps in: the FMU is hung in doStep by now
        kids = descendants(proc.pid)
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C in a terminal: the whole process group
        tic = time.monotonic()
        _, err = proc.communicate(timeout=30)  # three Ctrl-Cs were ignored
        took = time.monotonic() - tic
    finally:
        _stop(proc)
    _no_traceback(err)
    assert proc.returncode == 130, err
    assert "interrupted" in err and took < 10, (took, err)
    time.sleep(0.2)
    assert kids and not [k for k in kids if alive(k)]  # the child that ran the FMU is gone too


# --- 20. cosim.simulate() in a thread: Ctrl-C in the main thread ends the script and its child -----------

_THREADED = """
import sys, threading, time
from pathlib import Path
import cosim

out = Path(sys.argv[2])

def work():
    res = cosim.simulate(cosim.load_scenario(sys.argv[1]), out_dir=out)
    print("RESULT", res.status, flush=True)

t = threading.Thread(target=work)
t.start()
while not (out / "run.json").exists():
    time.sleep(0.05)
time.sleep(1.5)  # t = 0.01 s is 100 steps in: the FMU is hung in doStep by now
print("READY", flush=True)
while t.is_alive():  # not t.join(): Python 3.11 marks a thread whose join() Ctrl-C interrupted as ended
    time.sleep(0.05)
"""


@pytest.mark.process
@pytest.mark.parametrize("group", [False, True])  # SIGINT to the script; Ctrl-C in a terminal (the group)
def test_20_ctrl_c_ends_a_script_running_simulate_in_a_thread_and_its_child(tmp_path, faulty, group):
    scen = write_toml(faulty_scenario(faulty, 1, 0.01, stop=1.0), tmp_path / "hang.toml")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", _THREADED, str(scen), str(out)], cwd=ROOT, env=env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert proc.stdout.readline().strip() == "READY", proc.stderr.read()
        kids = descendants(proc.pid)  # the fork server and the run's child
        if group:
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGINT)
        tic = time.monotonic()
        stdout, _ = proc.communicate(timeout=30)  # it hung at exit, waiting for the thread
        took = time.monotonic() - tic
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert took < 10, took  # the child is asked to stop, and killed 2 s later (isolate.GRACE)
    assert "RESULT interrupted" in stdout
    time.sleep(0.2)
    assert len(kids) >= 2 and not [k for k in kids if alive(k)]
    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"


@pytest.mark.process
def test_20_a_thread_outliving_a_main_thread_that_ended_normally_runs_to_its_end(tmp_path):
    scen = write_toml(open_loop(0.05), tmp_path / "open.toml")
    script = _THREADED.split("t.start()")[0] + "t.start()\n"  # the main thread ends at once
    r = subprocess.run([sys.executable, "-c", script, str(scen), str(tmp_path / "out")], cwd=ROOT, env=env(),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "RESULT ok" in r.stdout, r.stdout + r.stderr
