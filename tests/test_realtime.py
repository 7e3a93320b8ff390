"""Real-time pacing (``[run] realtime``, ``overrun``, ``rt_priority``; ``cosim.engine.step.pacing``).

Real runs of the real FMUs, paced by the real clock.  Nothing here fails on how fast this shared
machine is: wall times are checked only from below (a paced run cannot be faster than its schedule),
overruns only where a block stalls on purpose for far longer than a step.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.engine.errors import UserError
from cosim.engine.model.scenario import load_scenario
from cosim.engine.run import run_scenario
from cosim.engine.step import pacing
from cosim.engine.step.instructions import Pace

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "scenarios" / "paper_fig5.toml"


def fig5(stop: float, **run: object):
    s = load_scenario(FIG5).set("run.stop", stop)
    for k, v in run.items():
        s = s.set(f"run.{k}", v)
    return s


def signals(folder: Path) -> pd.DataFrame:
    return pd.read_parquet(folder / "signals.parquet")


def run_json(folder: Path) -> dict:
    return json.loads((folder / "run.json").read_text())


@pytest.mark.process
def test_cli_paced_run_records_timing_and_keeps_the_signals_bit_for_bit(tmp_path: Path) -> None:
    stop, factor = 0.4, 2.0
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(FIG5), "--set", f"run.stop={stop}",
                        "--realtime", str(factor), "--no-progress", "--out", str(tmp_path / "rt")],
                       capture_output=True, text=True, timeout=300, env=env)
    assert p.returncode == 0, p.stderr
    assert "paced at 2x" in p.stdout
    doc = run_json(tmp_path / "rt")
    assert doc["scenario"]["run"]["realtime"] == factor
    t = doc["timing"]
    n = int(round(stop / 1e-4))
    assert t["paced_steps"] == n + 1   # every step and the final point
    assert t["overrun_policy"] == "catch-up" and t["slipped_s"] == 0.0
    for key in ("lateness_us", "compute_us"):
        q = t[key]
        assert 0 <= q["p50"] <= q["p90"] <= q["p99"] <= q["p99.9"] <= q["max"] * 1.0001
    assert sum(c for _, c in t["lateness_hist"]) == n + 1
    # lower bounds only: the schedule cannot be beaten, whatever the load
    assert doc["wall_time"] >= stop / factor
    assert t["achieved_factor"] <= factor * (1 + 1e-6)   # first to last step start >= stop / factor

    plain = run_scenario(fig5(stop), tmp_path / "plain")
    assert plain.status == "ok"
    assert "timing" not in run_json(tmp_path / "plain")
    a, b = signals(tmp_path / "rt"), signals(tmp_path / "plain")
    assert list(a.columns) == list(b.columns)
    assert np.array_equal(a.to_numpy(), b.to_numpy())


@pytest.mark.parametrize("engine", ["native", "python"])
def test_both_backends_pace_and_compute_the_same_signals(tmp_path: Path, engine: str) -> None:
    stop, factor = 0.1, 4.0
    res = run_scenario(fig5(stop, realtime=factor, engine=engine), tmp_path / "rt")
    assert res.status == "ok", res.message
    doc = run_json(tmp_path / "rt")
    assert doc["engine"] == engine
    assert doc["timing"]["paced_steps"] == 1001
    assert doc["wall_time"] >= stop / factor
    plain = run_scenario(fig5(stop), tmp_path / "plain")
    assert np.array_equal(signals(tmp_path / "rt").to_numpy(), signals(plain.out_dir).to_numpy())


def test_unpaced_plan_has_no_pace_instruction_and_paced_plan_starts_with_one() -> None:
    import tempfile

    from cosim.engine.model.system import build_system
    from cosim.engine.output.recorder import Recorder
    from cosim.engine.step.plan import Plan

    for realtime, want in ((False, 0), (1.0, 1)):
        s = fig5(0.01, realtime=realtime)
        system = build_system(s)
        try:
            with tempfile.TemporaryDirectory() as d:
                rec = Recorder(Path(d) / "signals.parquet", [a for a, _, _ in system.records])
                plan = Plan(system, rec)
                body = plan.program.body
                paces = [x for part in plan.program.parts() for x in part if isinstance(x, Pace)]
                assert len(paces) == want
                assert (plan.pacer is None) == (want == 0)
                if want:
                    assert isinstance(body[0], Pace)
                rec.close()
        finally:
            system.free()


STALL = '''
import time

class Stall:
    """y = 0; its update sleeps once, at t >= t_stall, for `seconds` (far longer than a step)."""
    inputs = ()
    outputs = ("y",)

    def __init__(self, t_stall=0.1, seconds=0.2):
        self.t_stall, self.seconds, self.done = float(t_stall), float(seconds), False

    def output(self, t, u):
        return (0.0,)

    def update(self, t, u):
        if not self.done and t >= self.t_stall:
            self.done = True
            time.sleep(self.seconds)
'''


def stall_scenario(folder: Path, policy: str) -> Path:
    (folder / "stall_block.py").write_text(STALL)
    p = folder / f"stall_{policy}.toml"
    p.write_text(textwrap.dedent(f"""
        [run]
        name = "stall_{policy}"
        stop = 0.5
        step = 0.005
        realtime = 1.0
        overrun = "{policy}"

        [components.stall]
        block = "stall_block:Stall"
        parameters = {{ t_stall = 0.1, seconds = 0.2 }}

        [record]
        y = "stall.y"
    """))
    return p


def test_a_stalling_block_overruns_counted_and_the_policy_applied(tmp_path: Path) -> None:
    h, stall, stop = 0.005, 0.2, 0.5
    got = {}
    for policy in ("catch-up", "slip"):
        res = run_scenario(stall_scenario(tmp_path, policy), tmp_path / policy)
        assert res.status == "ok", res.message
        doc = run_json(tmp_path / policy)
        got[policy] = doc
        assert len(signals(tmp_path / policy)) == 101   # late steps are run, never skipped
    cu, sl = got["catch-up"]["timing"], got["slip"]["timing"]
    # catch-up: the schedule stays; the step after the stall arrives >= 0.2 s after its predecessor's
    # deadline, so the next stall / h - 1 steps all start after their own deadlines
    assert cu["overrun_policy"] == "catch-up" and cu["slipped_s"] == 0.0
    assert cu["overruns"] >= round(stall / h) - 1
    assert cu["lateness_us"]["max"] >= (stall - h) * 1e6
    assert got["catch-up"]["wall_time"] >= stop
    # slip: the schedule moved by the stall (at least), and the run took at least that much longer
    assert sl["overrun_policy"] == "slip" and sl["overruns"] >= 1
    assert sl["slipped_s"] >= stall - h
    assert got["slip"]["wall_time"] >= stop + sl["slipped_s"] * (1 - 1e-6)


def test_bad_realtime_settings_are_user_errors() -> None:
    with pytest.raises(UserError, match=r"\[run\] key 'realtime': must be a positive factor"):
        fig5(0.1, realtime=-1.0)
    with pytest.raises(UserError, match=r"\[run\] key 'overrun'.*catch-up"):
        fig5(0.1, overrun="catchup")
    with pytest.raises(UserError, match=r"rt_priority"):
        fig5(0.1, rt_priority="yes")


@pytest.mark.process
def test_cli_realtime_factor_must_be_positive(tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(FIG5), "--realtime", "0",
                        "--out", str(tmp_path / "x")], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert "--realtime 0.0: must be a positive factor" in p.stderr
    assert "Traceback" not in p.stderr


def test_rt_priority_outside_a_child_warns_once_and_the_run_goes_on(tmp_path: Path, capfd) -> None:
    res = run_scenario(fig5(0.01, realtime=4.0, rt_priority=True), tmp_path / "rt")
    assert res.status == "ok"
    err = capfd.readouterr().err
    assert err.count("warning: [run] rt_priority") == 1
    assert run_json(tmp_path / "rt")["rt_priority"].startswith("refused: not asked")


@pytest.mark.process
def test_priority_request_refused_without_privileges_says_what() -> None:
    # as an unprivileged user both requests are refused; the function says so and raises nothing
    drop = "os.setgid(65534); os.setuid(65534)\n" if os.geteuid() == 0 else ""   # root: become nobody
    code = ("import os, json\nfrom cosim.engine.process import priority\n"
            f"{drop}print(json.dumps(priority.request()))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    refused = json.loads(p.stdout)
    assert any(r.startswith("SCHED_FIFO") for r in refused)


def test_histogram_bins_bracket_their_values_within_1_6_percent() -> None:
    lib = pacing.library()
    lo = pacing._bin_edges()
    rng = np.random.default_rng(5)
    values = np.concatenate([np.arange(0, 300), rng.integers(0, 10**12, 2000), [2**40 - 1, 2**40]])
    for v in values:
        b = lib.cosim_pace_bin(int(v))
        assert lo[b] <= v < (lo[b + 1] if b + 1 < len(lo) else np.inf)
        assert v - lo[b] <= max(0.0, v / 64)


def test_percentiles_of_a_histogram_against_numpy() -> None:
    lo = np.arange(1000, dtype=np.float64) * 1000.0   # 1 us wide bins, exact for integer-us values
    rng = np.random.default_rng(1)
    x = rng.integers(0, 1000, 10001)
    counts = np.bincount(x, minlength=1000)
    got = pacing._percentiles(counts, lo)
    for p in pacing.PERCENTILES:
        assert got[f"p{p:g}"] == pytest.approx(np.percentile(x, p, method="inverted_cdf"), abs=1e-9)


@pytest.mark.slow  # the report (pandas, matplotlib figures) is in the slow tier, as in test_report.py
def test_report_of_a_paced_run_has_the_timing_table_and_histogram(tmp_path: Path) -> None:
    from cosim.study.report import write_report

    assert run_scenario(fig5(0.05, realtime=4.0), tmp_path / "rt").status == "ok"
    assert run_scenario(fig5(0.05), tmp_path / "plain").status == "ok"
    html_path = write_report([tmp_path / "rt", tmp_path / "plain"], tmp_path / "report", robustness=False)
    md = (tmp_path / "report" / "summary.md").read_text()
    assert "## Real-time timing (paced runs)" in md
    table = md.split("## Real-time timing (paced runs)")[1].split("##")[0]
    assert "| rt " in table and "plain" not in table   # only the paced run has a row
    assert (tmp_path / "report" / "figures" / "timing_rt.png").stat().st_size > 1000
    assert not (tmp_path / "report" / "figures" / "timing_plain.png").exists()
    assert "lateness of each step" in html_path.read_text()


@pytest.mark.process
@pytest.mark.parametrize("engine", ["native", "python"])
def test_a_paced_run_sets_its_threads_timer_slack_to_1_ns(tmp_path: Path, engine: str) -> None:
    """Linux wakes a normal thread up to its timer slack (50 us by default) after a deadline: half of
    a 10 kHz step on every step.  The pacer sets the running thread's slack to 1 ns (quiet machine,
    bench_realtime: lateness p50 55 us -> 6.6 us native, 56 us -> 6.3 us Python loop).  Checked as the
    value the kernel reports for the thread that ran the loop, in a process of its own."""
    code = textwrap.dedent(f"""
        import ctypes, sys
        from cosim.engine.model.scenario import load_scenario
        from cosim.engine.run import run_scenario
        libc = ctypes.CDLL(None, use_errno=True)
        PR_GET_TIMERSLACK = 30
        before = libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)
        s = load_scenario({str(FIG5)!r}).set("run.stop", 0.01).set("run.realtime", 1.0)
        s = s.set("run.engine", {engine!r})
        run_scenario(s, out_dir=sys.argv[1])
        print(before, libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0))
    """)
    res = subprocess.run([sys.executable, "-c", code, str(tmp_path / "run")], cwd=ROOT, capture_output=True,
                         text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert res.returncode == 0, res.stderr
    before, after = map(int, res.stdout.split()[-2:])   # before: 50000 ns, Linux's default
    assert after == 1, res.stdout
