"""Native code that kills the process loses nothing that was simulated, and never the caller.

A real pythonfmu plant (``bad_scenarios/crashing_plant.py``) segfaults or
aborts inside ``fmi2DoStep`` at a chosen time; ``cosim run`` runs in a fresh
process (``python -m cosim.cli``) and its simulation in a child of that.  The
recorder's working files are checked on their own too: a stream cut in the
middle of a batch, a final file independent of how the rows were flushed.
"""

from __future__ import annotations

import hashlib
import json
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

from cosim.engine.model.scenario import Scenario
from cosim.engine.output.recorder import Recorder, recover_signals
from cosim.engine.process.isolate import run_scenario_isolated
from cosim.engine.run import recover_run, run_scenario

ROOT = Path(__file__).resolve().parents[1]
BAD = Path(__file__).resolve().parent / "bad_scenarios"
sys.path.insert(0, str(ROOT / "scenarios" / "thirdparty"))
from build import build_pythonfmu  # noqa: E402

H = 1e-4
WORKING = ("signals.arrows", "signals.tail", "crash.log")


@pytest.fixture(scope="module")
def crash_fmu(tmp_path_factory) -> Path:
    return build_pythonfmu(BAD / "crashing_plant.py", tmp_path_factory.mktemp("crash_fmu"), "crashing")


def crash_scenario(fmu: Path, mode: int, crash_at: float, stop: float = 10.0) -> dict:
    return {
        "run": {"name": "crash", "stop": stop, "step": H},
        "components": {
            "src": {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 30.0}},
            "plant": {"fmu": str(fmu), "parameters": {"mode": mode, "crash_at": crash_at}},
        },
        "connections": [{"from": "src.d", "to": "plant.u"}],
        "record": {"y": "plant.y", "d": "src.d"},
    }


def open_loop(stop: float) -> dict:
    return {
        "run": {"name": "open_loop", "stop": stop, "step": H},
        "components": {
            "plant": {"fmu": "BeamPlant19"},
            "dist": {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 37.3, "v0": 0.05}},
        },
        "connections": [{"from": "dist.d", "to": "plant.u"}],
        "record": {"y": "plant.y", "d": "dist.d"},
    }


def write_toml(d: dict, path: Path) -> Path:
    def val(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + " }"
        return repr(v)

    lines = ["[run]", *(f"{k} = {val(v)}" for k, v in d["run"].items())]
    for name, c in d["components"].items():
        lines += [f"[components.{name}]", *(f"{k} = {val(v)}" for k, v in c.items())]
    for con in d["connections"]:
        lines += ["[[connections]]", *(f"{k} = {val(v)}" for k, v in con.items())]
    lines += ["[record]", *(f"{k} = {val(v)}" for k, v in d["record"].items())]
    path.write_text("\n".join(lines) + "\n")
    return path


def cosim(*args: str, **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "cosim.cli", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.process
@pytest.mark.parametrize(
    "mode, crash_at, signame",
    [(1, 2.0, "SIGSEGV"), (2, 0.05, "SIGABRT")],  # past one full batch; within the first (tail only)
)
def test_crashing_fmu_keeps_results_up_to_the_crash(tmp_path, crash_fmu, mode, crash_at, signame):
    scen = write_toml(crash_scenario(crash_fmu, mode, crash_at), tmp_path / "crash.toml")
    out = tmp_path / "out"
    proc = cosim("run", str(scen), "--out", str(out), "--no-progress")
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert "Traceback" not in err and "Fatal Python error" not in err
    assert f"the FMU of component 'plant' crashed the process ({signame}) at t ≈ {crash_at:g} s" in err
    assert f"results up to t = {crash_at:g} s kept in {out / 'signals.parquet'}" in err
    doc = json.loads((out / "run.json").read_text())
    assert doc["status"] == "crashed" and signame in doc["message"]
    assert doc["steps"] == round(crash_at / H)
    # every row up to the doStep that crashed (recorded before it), nothing after
    df = pd.read_parquet(out / "signals.parquet")
    n = round(crash_at / H) + 1
    assert len(df) == n
    np.testing.assert_allclose(df.time.values, np.arange(n) * H, rtol=0, atol=1e-12)
    # real FMU outputs: y = 2 u one step late, d = the disturbance's sinusoid
    np.testing.assert_array_equal(df.y.values[1:], 2 * df.d.values[:-1])
    np.testing.assert_allclose(df.d.values, np.sin(30.0 * df.time.values), rtol=0, atol=1e-12)
    assert not (out / "signals.arrows").exists() and not (out / "signals.tail").exists()
    assert "do_step" in (out / "crash.log").read_text()  # the native traceback is kept for the vendor
    assert recover_run(out) is None  # recovered once: nothing left to do


@pytest.mark.process
def test_normal_run_isolated_equals_in_process(tmp_path):
    """Through the CLI (child process) and in process: same bytes, no working files left."""
    d = open_loop(2.0)  # 20,001 rows: a full batch and a partial one
    a = run_scenario(Scenario.from_dict(d), out_dir=tmp_path / "a")
    scen = write_toml(d, tmp_path / "ol.toml")
    proc = cosim("run", str(scen), "--out", str(tmp_path / "b"), "--no-progress")
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "ok: open_loop, 20000 steps" in out
    c = run_scenario_isolated(Scenario.from_dict(d), out_dir=tmp_path / "c")
    assert a.status == c.status == "ok" and a.steps == c.steps == 20000
    for x in "abc":
        assert sorted(p.name for p in (tmp_path / x).iterdir()) == ["run.json", "signals.parquet"]
        assert json.loads((tmp_path / x / "run.json").read_text())["status"] == "ok"
    assert sha(tmp_path / "a" / "signals.parquet") == sha(tmp_path / "b" / "signals.parquet")
    assert sha(tmp_path / "a" / "signals.parquet") == sha(tmp_path / "c" / "signals.parquet")
    f = pq.ParquetFile(tmp_path / "a" / "signals.parquet")
    assert f.metadata.num_rows == 20001 and f.num_row_groups == 2
    assert recover_run(tmp_path / "a") is None  # a finished folder is left alone


@pytest.mark.process
def test_isolated_run_raises_bad_input_like_in_process(tmp_path):
    from cosim.engine.errors import UserError

    d = open_loop(0.01)
    d["record"]["x"] = "plant.no_such_output"
    with pytest.raises(UserError, match="no_such_output"):
        run_scenario_isolated(Scenario.from_dict(d), out_dir=tmp_path / "bad")


@pytest.mark.process
@pytest.mark.parametrize("to", ["parent", "group"])
def test_sigint_keeps_results_status_interrupted(tmp_path, to):
    """SIGINT to `cosim run` alone (forwarded) or to its process group (Ctrl-C in a terminal)."""
    out = tmp_path / "out"
    scen = write_toml(open_loop(300.0), tmp_path / "long.toml")
    proc = cosim("run", str(scen), "--out", str(out), "--no-progress", start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        # wait until the loop runs: a first batch is in the stream (the schema alone is < 1 kB)
        while not ((out / "signals.arrows").exists() and (out / "signals.arrows").stat().st_size > 100_000):
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.05)
        if to == "parent":
            proc.send_signal(signal.SIGINT)
        else:
            os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "simulation interrupted: interrupted at t = " in err
    doc = json.loads((out / "run.json").read_text())
    assert doc["status"] == "interrupted"
    df = pd.read_parquet(out / "signals.parquet")
    # step n is recorded, or not, depending on where in it the interrupt lands
    # (>=: an interrupt that lands inside the first flush is held until the batch is on record)
    assert len(df) in (doc["steps"], doc["steps"] + 1) and len(df) >= 16384
    np.testing.assert_allclose(df.time.values, np.arange(len(df)) * H, rtol=0, atol=1e-9)
    assert sorted(p.name for p in out.iterdir()) == ["run.json", "signals.parquet"]


def _fill(rec: Recorder, rows: np.ndarray, flush_at: list[int]) -> None:
    """Write ``rows`` (n x ncols) the way the master does, flushing at the given row counts too."""
    r = 0
    for i, row in enumerate(rows):
        rec.view[:, r] = row
        r += 1
        if r == rec.capacity or i + 1 in flush_at:
            rec.flush(r)
            r = 0
    rec.flush(r)


def test_parquet_bytes_do_not_depend_on_flush_timing(tmp_path):
    rng = np.random.default_rng(0)
    rows = np.column_stack([np.arange(2500) * H, rng.standard_normal((2500, 2))])
    files = []
    for i, flush_at in enumerate(([], [1, 7, 300, 999, 1000, 1777], list(range(3, 2500, 97)))):
        rec = Recorder(tmp_path / f"s{i}.parquet", ["a", "b"], capacity=1000)
        _fill(rec, rows, flush_at)
        rec.close()
        files.append(tmp_path / f"s{i}.parquet")
        assert not rec.stream_path.exists() and not rec.tail_path.exists()
    assert len({sha(f) for f in files}) == 1
    f = pq.ParquetFile(files[0])
    assert [f.metadata.row_group(i).num_rows for i in range(f.num_row_groups)] == [1000, 1000, 500]
    np.testing.assert_array_equal(f.read().to_pandas().to_numpy(), rows)


def test_torn_stream_is_read_up_to_its_last_whole_batch(tmp_path):
    """A writer killed in the middle of writing a batch: the complete batches, then the tail's rows."""
    rng = np.random.default_rng(1)
    rows = np.column_stack([np.arange(2000) * H, rng.standard_normal((2000, 1))])
    rec = Recorder(tmp_path / "signals.parquet", ["a"], capacity=1000)
    rec.view[:, :] = rows[:1000].T
    rec.flush(1000)
    size = rec.stream_path.stat().st_size
    rec.view[:, :] = rows[1000:].T
    rec.flush(1000)
    # cut the second batch short, as if the process died while writing it (its rows are still in the tail)
    with open(rec.stream_path, "r+b") as fh:
        fh.truncate(size + 3000)
    stale = tmp_path / ".signals.parquet.999.tmp"  # and it had begun converting
    stale.write_bytes(b"PAR1")
    assert recover_signals(tmp_path / "signals.parquet") == 2000
    np.testing.assert_array_equal(pd.read_parquet(tmp_path / "signals.parquet").to_numpy(), rows)
    assert not rec.stream_path.exists() and not rec.tail_path.exists() and not stale.exists()
    # nothing flushed yet and no schema on disk: the tail alone, with the schema from run.json
    rec = Recorder(tmp_path / "s2.parquet", ["a"], capacity=1000)
    rec.view[:, :300] = rows[:300].T
    rec.stream_path.write_bytes(b"")
    assert recover_signals(tmp_path / "s2.parquet", rec.schema) == 300
    np.testing.assert_array_equal(pd.read_parquet(tmp_path / "s2.parquet").to_numpy(), rows[:300])


@pytest.mark.process
def test_killed_in_process_run_is_recovered(tmp_path):
    """A library user's process (run_scenario in process) SIGKILLed mid-run: recover_run afterwards."""
    out = tmp_path / "out"
    code = (
        "import sys, json; from cosim.engine.run import run_scenario; "
        "from cosim.engine.model.scenario import Scenario; "
        "run_scenario(Scenario.from_dict(json.loads(sys.argv[1])), out_dir=sys.argv[2])"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", code, json.dumps(open_loop(300.0)), str(out)], env=env)
    try:
        deadline = time.monotonic() + 60
        while not ((out / "signals.arrows").exists() and (out / "signals.arrows").stat().st_size > 100_000):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        proc.kill()
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert json.loads((out / "run.json").read_text())["status"] == "running"
    res = recover_run(out, signal.SIGKILL)
    assert res is not None and res.status == "crashed"
    assert res.message.startswith("the run process was killed by SIGKILL at t ≈ ")
    df = pd.read_parquet(out / "signals.parquet")
    # everything recorded before the kill: the stream's batches and the tail's rows after them
    assert len(df) > 16384 and len(df) - 1 == res.steps
    np.testing.assert_allclose(df.time.values, np.arange(len(df)) * H, rtol=0, atol=1e-9)
    assert f"results up to t = {df.time.values[-1]:.9g} s kept" in res.message
    doc = json.loads((out / "run.json").read_text())
    assert doc["status"] == "crashed" and doc["steps"] == res.steps
    assert sorted(p.name for p in out.iterdir()) == ["run.json", "signals.parquet"]


@pytest.mark.process
def test_paper_run_that_crashes_is_recovered_and_the_others_complete(tmp_path, crash_fmu):
    from cosim.study.paper import run_paper

    sdir = tmp_path / "scenarios"
    sdir.mkdir()
    write_toml(crash_scenario(crash_fmu, 1, 0.02, stop=0.05), sdir / "crashes.toml")
    write_toml(open_loop(0.05), sdir / "fine.toml")
    runs, html = run_paper(tmp_path / "out", workers=2, names=["crashes", "fine"], scenario_dir=sdir)
    by = {r.name: r for r in runs}
    assert by["fine"].status == "ok"
    assert by["crashes"].status == "crashed"
    assert "the FMU of component 'plant' crashed the process (SIGSEGV) at t ≈ 0.02 s" in by["crashes"].message
    df = pd.read_parquet(tmp_path / "out" / "runs" / "crashes" / "signals.parquet")
    assert len(df) == round(0.02 / H) + 1
    assert "crashes" in html.read_text()


def test_an_interrupt_landing_after_a_chunk_keeps_steps_and_rows_together(tmp_path, monkeypatch):
    """Ctrl-C landing right after a chunk of steps returned (before the loop counted its steps).

    Seen under load in test_sigint_keeps_results_status_interrupted[group]: run.json said 16384
    steps over 32384 recorded rows, because the chunk's rows and its steps were two attributes and
    the interrupt fell between them.  Here the interrupt is raised at that exact point (the clock
    read that follows every chunk), in a real run of real FMUs; the C loop and the recorder are real.
    """
    from cosim.engine import run as engine_run

    real_time = time
    state = {"chunks": 0, "armed": False}
    real_make_plan = engine_run.make_plan

    def make_plan(system, recorder):
        plan, note = real_make_plan(system, recorder)
        bind = plan.bind

        def bind_and_count():
            bind()
            steps = plan.run_steps

            def run_steps(n0, n1, r):
                r = steps(n0, n1, r)
                state["chunks"] += 1
                state["armed"] = state["chunks"] == 6   # after the first flush: rows 16000, steps 16384
                return r

            plan.run_steps = run_steps

        plan.bind = bind_and_count
        return plan, note

    class Clock:
        def perf_counter(self):
            if state["armed"]:
                state["armed"] = False
                raise KeyboardInterrupt
            return real_time.perf_counter()

        def __getattr__(self, name):
            return getattr(real_time, name)

    monkeypatch.setattr(engine_run, "make_plan", make_plan)
    monkeypatch.setattr(engine_run, "time", Clock())
    res = engine_run.run_scenario(Scenario.from_dict(open_loop(5.0)), out_dir=tmp_path / "out")
    assert state["chunks"] == 6 and res.status == "interrupted", (state, res.message)
    doc = json.loads((tmp_path / "out" / "run.json").read_text())
    df = pd.read_parquet(tmp_path / "out" / "signals.parquet")
    assert len(df) > 16384   # the interrupted chunk's rows are kept
    assert len(df) in (doc["steps"], doc["steps"] + 1), (len(df), doc["steps"])
    np.testing.assert_allclose(df.time.values, np.arange(len(df)) * H, rtol=0, atol=1e-9)
