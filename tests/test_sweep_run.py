"""Sweeps run for real: Dask worker processes, one subprocess per scenario, real FMUs.

Every sweep here is made of short runs (0.5 s of simulated time, 5000
communication steps) of the Fig. 5 system, so the file takes well under a
minute.  The reference table is computed once (2 local workers) and every
other way of running the same sweep must give the same table, wall times
aside.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from cosim.engine.errors import UserError
from cosim.study.sweep import MARKER, Sweep, load_sweep, run_sweep

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"
SMALL = SCEN / "sweep_small.toml"
PY = sys.executable


def _comparable(t: pd.DataFrame) -> pd.DataFrame:
    """The table without what honestly differs between executions (wall times)."""
    return t[[c for c in t.columns if "wall_time" not in c]].reset_index(drop=True)


def assert_same_table(a: pd.DataFrame, b: pd.DataFrame) -> None:
    """Same runs, parameters, statuses, messages, steps and keys exactly; same metrics to 1e-9.

    The simulations are bit-identical (see ``assert_same_signals``); the report's least-squares
    fits (attenuation) go through LAPACK, whose last bits depend on memory alignment, so the
    metrics are compared to a relative 1e-9, far below any difference a parameter makes.
    """
    a, b = _comparable(a), _comparable(b)
    assert list(a.columns) == list(b.columns)
    metrics = [c for c in a.columns if "@" in c]
    exact = [c for c in a.columns if c not in metrics]
    pd.testing.assert_frame_equal(a[exact], b[exact], check_exact=True)
    pd.testing.assert_frame_equal(a[metrics], b[metrics], check_exact=False, rtol=1e-9, atol=0.0)


def assert_same_signals(out_a: Path, out_b: Path, table: pd.DataFrame) -> None:
    """Every run's recorded signals are bit-identical in the two study folders."""
    for run_dir in table["run_dir"]:
        sa, sb = (
            pd.read_parquet(out_a / run_dir / "signals.parquet"),
            pd.read_parquet(out_b / run_dir / "signals.parquet"),
        )
        pd.testing.assert_frame_equal(sa, sb, check_exact=True)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    return env


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[pd.DataFrame, Path]:
    out = tmp_path_factory.mktemp("sweep_ref")
    table = run_sweep(SMALL, out, workers=2, progress=False)
    return table, out


@pytest.mark.process
def test_sweep_table_one_row_per_run_with_metrics(reference):
    table, out = reference
    sw = load_sweep(SMALL)
    assert list(table["run"]) == list(range(8))
    assert (table["status"] == "ok").all(), table[["status", "message"]]
    assert [
        dict(zip(sw.parameters, r, strict=True)) for r in table[sw.parameters].itertuples(index=False)
    ] == [{k: v for k, v in p.items()} for p in sw.points()]
    assert (table["steps"] == 5000).all()
    assert table["key"].is_unique
    # each figure once: run facts are columns, not also metrics (no wall_time@run, steps@run)
    assert not [c for c in table.columns if c.partition("@")[0] in ("wall_time", "steps") and "@" in c]
    # the metrics are those cosim.study.report computes from each run's own folder
    from cosim.study.report import run_metrics

    tidy = run_metrics(out / table.loc[3, "run_dir"])
    row = tidy[(tidy["window"] == "before") & (tidy["metric"] == "y_rms")]
    assert table.loc[3, "y_rms@before"] == float(row["value"].iloc[0])
    # different noise seeds give different runs; the table as saved is the table returned
    assert table.loc[0, "y_rms@before"] != table.loc[1, "y_rms@before"]
    assert_same_table(pd.read_parquet(out / "results.parquet"), table)
    assert len(pd.read_csv(out / "results.csv")) == 8
    assert (out / "report.html").is_file() and list((out / "figures").glob("*.svg"))


@pytest.mark.process
def test_one_worker_gives_the_same_table(reference, tmp_path):
    table = run_sweep(SMALL, tmp_path, workers=1, progress=False)
    assert table.attrs["executed"] == 8
    assert_same_table(table, reference[0])
    assert_same_signals(tmp_path, reference[1], table)


@pytest.mark.process
def test_rerun_of_a_finished_sweep_runs_nothing(reference):
    table, out = reference
    stamps = {p: p.stat().st_mtime_ns for p in out.glob(f"runs/*/{MARKER}")}
    again = run_sweep(SMALL, out, workers=2, progress=False, report=False)
    assert again.attrs == {"executed": 0, "reused": 8}
    assert_same_table(again, table)
    assert {p: p.stat().st_mtime_ns for p in out.glob(f"runs/*/{MARKER}")} == stamps


@pytest.mark.process
def test_killed_sweep_resumes_only_what_was_missing(reference, tmp_path):
    """Kill a real `cosim sweep` (and its Dask workers and run processes) partway, then re-run."""
    out = tmp_path / "study"
    proc = subprocess.Popen(
        [PY, "-m", "cosim.cli", "sweep", str(SMALL), "--workers", "1", "--out", str(out), "--no-progress"],
        env=_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        while len(list(out.glob(f"runs/*/{MARKER}"))) < 3 and time.monotonic() < deadline:
            assert proc.poll() is None, "the sweep ended before it could be interrupted"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    done = {p: p.stat().st_mtime_ns for p in out.glob(f"runs/*/{MARKER}")}
    assert 3 <= len(done) < 8
    assert not (out / "results.parquet").exists()
    table = run_sweep(SMALL, out, workers=2, progress=False, report=False)
    assert table.attrs == {"executed": 8 - len(done), "reused": len(done)}
    assert {p: p.stat().st_mtime_ns for p in done} == done  # finished runs were not touched
    assert_same_table(table, reference[0])
    assert_same_signals(out, reference[1], table)


@pytest.mark.process
def test_fmu_error_and_segfault_fail_only_their_runs(tmp_path):
    """One run's plant FMU (pythonfmu) dereferences NULL at t = 0.05 s and kills its run process: it is
    reported failed with its message; the others finish, among them one on a plant variant built for
    the sweep.  A value outside an FMU's declared range (Disturbance v0 < 0) is bad input now, refused
    for the whole study before any run starts (issue 25 item 4: values are checked when set)."""
    src = tmp_path / "CrashPlant.py"
    src.write_text(CRASH_PLANT)
    subprocess.run(
        [Path(PY).with_name("pythonfmu"), "build", "-f", str(src), "-d", str(tmp_path)],
        check=True,
        capture_output=True,
    )
    fmu = str(tmp_path / "CrashPlant.fmu")
    plants = ["BeamPlant19", "BeamPlant19", fmu, "NominalPlant3", "BeamPlant19@mode_scale=0.8"]
    d = {
        "base": "paper_fig5.toml",
        "name": "failures",
        "fixed": {"run.stop": 0.2, "ctrl.t_on": 0.1},
        "zip": [{"plant.fmu": plants, "dist.v0": [0.05, -0.1, 0.05, 0.02, 0.05]}],
    }
    with pytest.raises(UserError, match=r"dist\.v0.*below its declared min"):
        run_sweep(Sweep.from_dict(d, source="failures.toml", root=SCEN), tmp_path / "refused",
                  workers=2, progress=False)
    assert not (tmp_path / "refused").exists()
    d["zip"][0]["dist.v0"][1] = 0.03
    sweep = Sweep.from_dict(d, source="failures.toml", root=SCEN)
    table = run_sweep(sweep, tmp_path / "out", workers=2, progress=False)
    assert list(table["status"]) == ["ok", "ok", "failed", "ok", "ok"], table[["status", "message"]]
    assert "SIGSEGV" in table.loc[2, "message"]
    assert table.loc[0, "y_rms@before"] > 0 and table.loc[3, "y_rms@before"] > 0
    for i in (2,):
        marker = json.loads((tmp_path / "out" / table.loc[i, "run_dir"] / MARKER).read_text())
        assert marker["status"] == "failed" and marker["message"] == table.loc[i, "message"]
    # the crashed run's folder keeps what it simulated before the segfault (cosim.engine.run.recover_run)
    crashed = tmp_path / "out" / table.loc[2, "run_dir"]
    assert json.loads((crashed / "run.json").read_text())["status"] == "crashed"
    t = pd.read_parquet(crashed / "signals.parquet")["time"]
    assert 0.0 < t.iloc[-1] <= 0.05 + 1e-9
    # the plant variant: BeamPlant19 with its modes at 0.8 x their frequencies, built into the study folder
    variant = next((tmp_path / "out" / "fmus").glob("BeamPlant19_mode_scale0p8*.fmu"))
    info = json.loads((tmp_path / "out" / table.loc[4, "run_dir"] / "run.json").read_text())
    assert Path(info["fmus"]["plant"]["path"]).resolve() == variant.resolve()
    assert table.loc[4, "plant.fmu"] == "BeamPlant19@mode_scale=0.8"
    y0 = pd.read_parquet(tmp_path / "out" / table.loc[0, "run_dir"] / "signals.parquet")["y"]
    y4 = pd.read_parquet(tmp_path / "out" / table.loc[4, "run_dir"] / "signals.parquet")["y"]
    assert 0 < (y4 - y0).abs().max() < y0.abs().max()  # another plant, the same study


CRASH_PLANT = '''
import ctypes

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class CrashPlant(Fmi2Slave):
    """y = u until t >= t_crash, then a segmentation fault (NULL dereference) in native code."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.t_crash = 0.05
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(Real("t_crash", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))

    def do_step(self, current_time, step_size):
        if current_time >= self.t_crash:
            ctypes.string_at(0)
        self.y = self.u
        return True
'''


@pytest.mark.process
def test_external_scheduler_and_worker_processes(reference, tmp_path):
    """`dask scheduler` and `dask worker` as separate processes on loopback; --scheduler points there."""
    dask = str(Path(PY).with_name("dask"))
    sched_file = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(
            subprocess.Popen(
                [
                    dask,
                    "scheduler",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    "0",
                    "--no-dashboard",
                    "--scheduler-file",
                    str(sched_file),
                ],
                env=_env(),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
            )
        )
        deadline = time.monotonic() + 60
        while not sched_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(
            subprocess.Popen(
                [
                    dask,
                    "worker",
                    address,
                    "--host",
                    "127.0.0.1",
                    "--nworkers",
                    "2",
                    "--nthreads",
                    "1",
                    "--no-dashboard",
                ],
                env=_env(),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
            )
        )
        from dask.distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
        out = tmp_path / "study"
        res = subprocess.run(
            [
                PY,
                "-m",
                "cosim.cli",
                "sweep",
                str(SMALL),
                "--scheduler",
                address,
                "--out",
                str(out),
                "--no-progress",
                "--no-report",
            ],
            env=_env(),
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert res.returncode == 0, res.stderr
        assert "8 ok" in res.stdout and "ran 8" in res.stdout
        assert_same_table(pd.read_parquet(out / "results.parquet"), reference[0])
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()


@pytest.mark.process
def test_cli_bad_sweep_file_exits_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(f'base = "{SCEN / "paper_fig5.toml"}"\n[grid]\n"ctrl.N" = 10\n')
    res = subprocess.run(
        [PY, "-m", "cosim.cli", "sweep", str(bad)], env=_env(), capture_output=True, text=True
    )
    assert res.returncode == 2
    assert "[grid] 'ctrl.N': need a non-empty list" in res.stderr and "Traceback" not in res.stderr


@pytest.mark.process
def test_robustness_figures_join_the_table_once_per_run(tmp_path):
    """[report] robustness = true: condition (19)'s left side per run, as cosim.study.report computes it."""
    from cosim.study.report import load_run, robustness_metrics, robustness_of

    d = {
        "base": "paper_fig5.toml",
        "name": "robust",
        "fixed": {"run.stop": 0.2, "ctrl.t_on": 0.1, "ctrl.N": 10},
        "seeds": {"key": "dist.seed", "values": [1, 2]},
        "report": {"robustness": True},
    }
    sweep = Sweep.from_dict(d, source="robust.toml", root=SCEN)
    table = run_sweep(sweep, tmp_path, workers=1, progress=False, report=False)
    col = "cond19_lhs@run"
    assert col in table.columns
    direct = robustness_metrics(robustness_of(load_run(tmp_path / table.loc[0, "run_dir"])))
    assert table[col].tolist() == [direct[col.removesuffix("@run")]] * 2  # same design, both seeds
    again = run_sweep(sweep, tmp_path, workers=1, progress=False, report=False)
    assert again.attrs["executed"] == 0
    assert_same_table(again, table)
