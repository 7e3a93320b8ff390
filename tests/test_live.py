"""The live view of a run (issue 28 item 5): ``cosim.read_signals`` of a running folder, ``plot --follow``.

Real paced runs of the real FMUs in real processes.  What is checked is what a reader sees, never how
fast this shared machine is: the rows read while the run goes grow, are whole batches and equal the
finished file's first rows; ``plot --follow`` ends with the run and says how it ended; no process is left.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from faults import alive, descendants

import cosim
from cosim.engine.model.scenario import Scenario, load_scenario
from cosim.engine.output import runfolder
from cosim.engine.output.live import StreamFollower, is_live, read_table
from cosim.engine.output.recorder import Recorder
from cosim.engine.run import run_scenario

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "scenarios" / "paper_fig5.toml"
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def cli(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "cosim.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV, **kw)


def paced_run(out: Path, stop: float) -> subprocess.Popen:
    return cli("run", str(FIG5), "--realtime", "--set", f"run.stop={stop}", "--no-progress",
               "--out", str(out))


def wait_until(pred, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def family(procs: list[subprocess.Popen]) -> set[int]:
    """The processes and all their descendants now (to check afterwards that none is left)."""
    return {p.pid for p in procs} | {d for p in procs for d in descendants(p.pid)}


# --- the stream reader ----------------------------------------------------------------------------


def test_follower_of_a_growing_stream_returns_exactly_the_complete_batches(tmp_path: Path) -> None:
    """Bytes of a real recorder stream appended in odd pieces: each poll holds the batches wholly written."""
    rec = Recorder(tmp_path / "signals.parquet", ["y", "k"], capacity=64, types=["Float64", "Int32"])
    ends = []   # stream size after each batch: the independent account of where batches end
    t = 0
    for rows in (10, 64, 3, 64, 40):
        for r in range(rows):
            rec.view[0, r], rec.view[1, r] = (t + r) * 1e-3, np.sin(t + r)
            rec.buf_i64[2 * rec.capacity + r] = t + r
        rec.flush(rows)
        t += rows
        ends.append(((tmp_path / "signals.arrows").stat().st_size, t))
    data = (tmp_path / "signals.arrows").read_bytes()
    rec.close()
    final = pq.read_table(tmp_path / "signals.parquet")
    grow = tmp_path / "growing.arrows"
    grow.write_bytes(b"")
    with StreamFollower(grow) as f:
        written = 0
        for piece in (1, 7, 100, 3, 250, 31, 1000, 17, 2, 5000):
            with open(grow, "ab") as out:
                out.write(data[written:written + piece])
            written = min(len(data), written + piece)
            f.poll()
            want = max([n for size, n in ends if size <= written], default=0)
            assert f.rows == want, (written, f.rows, want)
            if want:
                assert f.table().equals(final.slice(0, want))
        assert written == len(data) and f.rows == t


def test_read_signals_recovers_a_folder_a_dead_run_left_running(tmp_path: Path) -> None:
    """No live holder: the folder is recovered (stream + tail rows), as compare/plot/export do."""
    rec = Recorder(tmp_path / "signals.parquet", ["y"], capacity=16)
    for r in range(16):
        rec.view[0, r], rec.view[1, r] = r * 0.1, r
    rec.flush(16)
    for r in range(5):   # rows after the last flush: in the memory-mapped tail only
        rec.view[0, r], rec.view[1, r] = (16 + r) * 0.1, 16 + r
    runfolder.write_run_json(tmp_path, {"status": "running", "scenario": {"run": {"step": 0.1},
                                                                          "record": {"y": "a.y"}}})
    assert not is_live(tmp_path)
    df = cosim.read_signals(tmp_path)
    assert df["y"].tolist() == list(range(21))
    assert json.loads((tmp_path / "run.json").read_text())["status"] == "crashed"


# --- the paced loop flushes about once a second ---------------------------------------------------


def test_paced_run_with_a_long_step_flushes_while_it_goes(tmp_path: Path) -> None:
    """h = 10 ms, paced: without a wall-time bound on its chunks the loop ran all 250 steps in one call and
    flushed only at the end, so a reader saw nothing until then.  The rows a reader sees never go back:
    reading the stream directly (``live_table``) at the instant the run hands over to signals.parquet
    found no stream and gave 0 rows (a CI run saw ``[..., 125, 125, 0]``)."""
    sc = Scenario.from_dict({
        "run": {"name": "slow_steps", "stop": 2.5, "step": 0.01, "realtime": 1.0},
        "components": {"dist": {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 3.0}}},
        "record": {"d": "dist.d"},
    })
    out = tmp_path / "run"
    seen: list[int] = []
    done = threading.Event()

    def watch() -> None:
        while not done.is_set():
            if is_live(out):   # read as cosim.read_signals does: the stream, or the finished file
                seen.append(read_table(out)[0].num_rows)
            time.sleep(0.1)

    reader = threading.Thread(target=watch)
    reader.start()
    try:
        res = run_scenario(sc, out)
    finally:
        done.set()
        reader.join()
    assert res.status == "ok", res.message
    n = len(pd.read_parquet(out / "signals.parquet"))
    assert n == 251
    assert any(0 < k < n for k in seen), seen   # rows visible before the end
    assert seen == sorted(seen)


# --- a real paced run, read while it goes ---------------------------------------------------------


@pytest.mark.process
@pytest.mark.slow
def test_read_signals_and_plot_follow_during_a_paced_run(tmp_path: Path) -> None:
    out, png = tmp_path / "rt", tmp_path / "live.png"
    run = paced_run(out, 2.5)
    plot = cli("plot", "--follow", str(out), "--signals", "y,u", "--out", str(png))
    procs = [run, plot]
    reads: list[pd.DataFrame] = []
    pids: set[int] = set()
    try:
        while run.poll() is None:
            pids |= family(procs)
            if is_live(out):
                df = cosim.read_signals(out)
                if not reads or len(df) != len(reads[-1]):
                    reads.append(df)
            time.sleep(0.15)
        assert run.wait(timeout=60) == 0, run.stderr.read()
        rc = plot.wait(timeout=60)
        assert rc == 0, plot.stderr.read()
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    assert "run ok" in plot.stdout.read()
    final = cosim.read_signals(out)
    assert len(final) == 25001
    lengths = [len(d) for d in reads]
    assert lengths == sorted(lengths)
    assert any(0 < n < len(final) for n in lengths), lengths    # rows seen while the run went
    for d in reads:   # every live read is the finished file's first rows, value for value
        pd.testing.assert_frame_equal(d, final.iloc[:len(d)])
    assert png.stat().st_size > 0 and not list(tmp_path.glob(".live.*.tmp.png"))
    assert not [p for p in pids if alive(p)]


@pytest.mark.process
@pytest.mark.slow
def test_plot_follow_exits_130_on_ctrl_c_and_1_when_the_run_dies(tmp_path: Path) -> None:
    out = tmp_path / "rt"
    run = cli("run", str(FIG5), "--realtime", "--set", "run.stop=60", "--no-progress", "--out", str(out),
              start_new_session=True)
    a = cli("plot", "--follow", str(out), "--out", str(tmp_path / "a.png"))
    b = cli("plot", "--follow", str(out), "--out", str(tmp_path / "b.png"))
    procs = [run, a, b]
    try:
        wait_until(lambda: is_live(out) and len(cosim.read_signals(out, ["time"])) > 0, 120, "live rows")
        # both followers have drawn, so both are in their loops (b's drawing alone said nothing of a's)
        wait_until(lambda: all((tmp_path / f).exists() for f in ("a.png", "b.png")), 60, "the first drawings")
        pids = family(procs)
        a.send_signal(signal.SIGINT)
        assert a.wait(timeout=30) == 130, a.stderr.read()
        assert "the run goes on" in a.stderr.read()
        assert not list(tmp_path.glob(".a.*.tmp.png"))
        assert b.poll() is None and is_live(out)
        os.killpg(run.pid, signal.SIGKILL)   # the run and its child die: the folder is left "running"
        run.wait(timeout=30)
        assert b.wait(timeout=60) == 1, b.stderr.read()
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    doc = json.loads((out / "run.json").read_text())
    assert doc["status"] == "crashed"          # recovered by the follower's last read
    assert "run crashed" in b.stdout.read()
    t = cosim.read_signals(out, ["time"])["time"].to_numpy()
    assert len(t) > 0 and np.all(np.diff(t) > 0)
    wait_until(lambda: not [p for p in pids if alive(p)], 30, "no process left")


@pytest.mark.process
def test_plot_follow_interrupted_while_it_imports_says_the_run_goes_on(tmp_path: Path) -> None:
    """Ctrl-C before the follower's loop (pandas still importing) is still "stopped following".

    Before, only the loop was covered, and an interrupt during the imports printed the CLI's
    "interrupted; results simulated so far are on disk", which is not true of a reader.
    """
    a = cli("plot", "--follow", str(tmp_path / "rt"), "--out", str(tmp_path / "a.png"))
    try:
        maps = Path(f"/proc/{a.pid}/maps")   # numpy loaded: the CLI is past its parsing, in `plot`
        wait_until(lambda: "numpy" in maps.read_text(), 60, "the follower importing numpy")
        a.send_signal(signal.SIGINT)
        assert a.wait(timeout=30) == 130
        err = a.stderr.read()
        assert "stopped following" in err and "the run goes on" in err, err
    finally:
        if a.poll() is None:
            a.kill()
            a.wait()


def test_a_live_run_still_setting_up_reads_as_no_rows_yet(tmp_path: Path) -> None:
    """Locked and "running" but no stream yet (FMUs loading): no rows, the recorded columns; no error."""
    with runfolder.FolderLock(tmp_path):   # held, as a live run holds it
        assert cosim.read_signals(tmp_path).columns.tolist() == ["time"]   # run.json not written yet
        record = {"y": "p.y", "u": "c.u"}
        runfolder.write_run_json(tmp_path, {"status": "running", "scenario": {"record": record}})
        assert is_live(tmp_path)
        df = cosim.read_signals(tmp_path)
        assert df.columns.tolist() == ["time", "y", "u"] and len(df) == 0
    assert not is_live(tmp_path)


def test_run_json_phases_split_setup_the_paced_loop_and_teardown(tmp_path: Path) -> None:
    stop = 0.05
    res = run_scenario(load_scenario(FIG5).set("run.stop", stop).set("run.realtime", 1.0), tmp_path / "r")
    assert res.status == "ok", res.message
    doc = json.loads((tmp_path / "r" / "run.json").read_text())
    ph = doc["phases"]
    assert set(ph) == {"setup_s", "loop_s", "teardown_s"} and min(ph.values()) > 0
    assert ph["loop_s"] >= stop                       # first to last step: at least the schedule
    assert ph["loop_s"] >= doc["loop_time"] - 1e-9    # the loop phase holds every chunk of steps
    assert sum(ph.values()) >= doc["wall_time"]       # the phases cover the run (set-up from its start)


def test_finished_file_dictionary_encodes_text_and_integers_not_floats(tmp_path: Path) -> None:
    """Floats are stored plain (the dictionary was built and thrown away for every row group: most of a
    run's end); strings and integers keep their dictionary; every value is read back as written."""
    rec = Recorder(tmp_path / "signals.parquet", ["y", "k", "s"], capacity=64,
                   types=["Float64", "Int32", "String"])
    codes = [rec.string_code(b"on"), rec.string_code(b"off")]
    for r in range(64):
        rec.view[0, r], rec.view[1, r] = r * 1e-3, np.sin(r)
        rec.buf_i64[2 * rec.capacity + r] = r % 3
        rec.buf_i64[3 * rec.capacity + r] = codes[r % 2]
    rec.flush(64)
    rec.close()
    f = pq.ParquetFile(tmp_path / "signals.parquet")
    enc = {f.schema_arrow.names[j]: f.metadata.row_group(0).column(j).encodings for j in range(4)}
    assert not any("DICTIONARY" in e for e in enc["time"] + enc["y"]), enc
    assert any("DICTIONARY" in e for e in enc["k"]) and any("DICTIONARY" in e for e in enc["s"]), enc
    df = cosim.read_signals(tmp_path / "signals.parquet")
    assert df["y"].tolist() == [np.sin(r) for r in range(64)]
    assert df["k"].tolist() == [r % 3 for r in range(64)] and df["s"].tolist() == ["on", "off"] * 32
