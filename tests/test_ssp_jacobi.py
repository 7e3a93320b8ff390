"""``[run] schedule = "jacobi"``: our master with fmpy's ``simulate_ssp`` schedule, and the 1e-9 agreement.

Jacobi (cosim.engine.step.plan): at t_n every component's outputs are read from the inputs it held over
the previous step, then all connections exchange at once, so each input over [t_n, t_n + h] is
its source's output at t_n; before the first exchange (over the first step) every source's value
is 0.0, as fmpy's connectors start at 0.0.  This is *not* ``delay = true`` on every connection:
that would feed an input its source's output at t_{n-1}, one step later than Jacobi.

Remaining conventions of fmpy (stated, aligned here): it accumulates t += h (the dyadic step
2^-13 s makes both times exact), and it labels the outputs after the step t_n -> t_n + h with t_n
(its row n is our row n + 1, at t_{n+1}); it has no row for the outputs at t0.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssv

from cosim.cli import main
from cosim.engine.errors import UserError
from cosim.engine.model.scenario import load_scenario
from cosim.engine.run import run_scenario

ROOT = Path(__file__).resolve().parent.parent
FIG5_FMU = ROOT / "scenarios" / "paper_fig5_fmu.toml"
FIG5 = ROOT / "scenarios" / "paper_fig5.toml"
H = 2.0**-13  # dyadic: fmpy's accumulated time t += h is exact, the same times as our t0 + n h
T_ON = 5.0


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("COSIM_CACHE", str(tmp_path / "cache"))


def _cosim_run(ssp: Path, out: Path, *sets: str) -> pd.DataFrame:
    """``cosim run`` of the .ssp as a real process; its signals."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    cmd = [sys.executable, "-m", "cosim.cli", "run", str(ssp), "--out", str(out), "--no-progress", *sets]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return pd.read_parquet(out / "signals.parquet")


@pytest.mark.process
def test_jacobi_cosim_run_of_fig5_ssp_matches_simulate_ssp(tmp_path):
    """8 s (controller on at 5 s, adapting): max |y_cosim - y_fmpy| <= 1e-9 (measured: 0, bit for bit)."""
    stop = 8.0
    n = round(stop / H)
    ssp = tmp_path / "fig5.ssp"
    sets = ["--set", f"run.step={H!r}", "--set", f"ctrl.h={H!r}", "--set", f"run.stop={stop!r}"]
    assert main(["export-ssp", str(FIG5_FMU), str(ssp), *sets]) == 0
    ours = _cosim_run(ssp, tmp_path / "jacobi", "--set", "run.schedule=jacobi")
    assert json.loads((tmp_path / "jacobi" / "run.json").read_text())["engine"] == "native"  # no fallback
    pset = read_ssv(str(ssp), resource="resources/parameters.ssv")  # fmpy ignores the SSD's binding
    fm = simulate_ssp(str(ssp), stop_time=stop, step_size=H, parameter_set=pset)
    assert len(fm) == n and len(ours) == n + 1
    # labels: fmpy's row n (time t_n) holds the outputs at t_{n+1}, our row n + 1
    np.testing.assert_array_equal(fm["time"] + H, ours["time"].to_numpy()[1:])
    y_ours, y_fmpy = ours["y"].to_numpy()[1:], fm["meas.out"]
    dy = np.abs(y_ours - y_fmpy)
    assert dy.max() <= 1e-9, dy.max()
    np.testing.assert_array_equal(y_ours, y_fmpy)  # measured: bit for bit
    np.testing.assert_array_equal(ours["u"].to_numpy()[1:], fm["ctrl.u"])
    on = ours["time"].to_numpy()[1:] > T_ON
    assert np.abs(y_ours[on]).max() > 0.01 and np.abs(ours["u"].to_numpy()[1:][on]).max() > 0.01  # adapting
    assert ours["theta_norm"].iloc[-1] > 0
    # the default schedule (Gauss-Seidel) differs after t_on: the option is what aligns the two
    gs = _cosim_run(ssp, tmp_path / "gs")
    assert np.abs(gs["y"].to_numpy()[1:] - y_fmpy)[on].max() > 1e-3


def _fig5(stop: float, **run) -> dict:
    """paper_fig5 (Python-side Sum and controller blocks) as a dict, with plant y recorded."""
    sc = load_scenario(FIG5).set("run.stop", stop)
    for k, v in run.items():
        sc = sc.set(f"run.{k}", v)
    d = sc.to_dict()
    d["record"]["yp"] = "plant.y"
    return d


def _run_dict(d: dict, out: Path) -> tuple[pd.DataFrame, dict]:
    from cosim.engine.model.scenario import Scenario

    run_scenario(Scenario(d, str(FIG5)), out_dir=out)
    return pd.read_parquet(out / "signals.parquet"), json.loads((out / "run.json").read_text())


def test_jacobi_exchange_convention_and_native_equals_python(tmp_path):
    """The Sum's output at t_{n+1} is plant y + d at t_n (one exchange), 0.0 at t_1 (sources 0.0
    before the first exchange); Gauss-Seidel sums them at t_n; the native loop runs Jacobi too,
    bit-identical to the Python plan."""
    stop = 0.3
    nat, info = _run_dict(_fig5(stop, schedule="jacobi"), tmp_path / "nat")
    assert info["engine"] == "native" and "engine_note" not in info
    py, info_py = _run_dict(_fig5(stop, schedule="jacobi", engine="python"), tmp_path / "py")
    assert info_py["engine"] == "python"
    pd.testing.assert_frame_equal(nat, py, check_exact=True)
    y, yp, d = nat["y"].to_numpy(), nat["yp"].to_numpy(), nat["d"].to_numpy()
    assert y[0] == 0.0 and y[1] == 0.0 and d[0] != 0.0
    np.testing.assert_array_equal(y[2:], (0.0 + yp[1:-1]) + d[1:-1])  # the Sum block's own arithmetic
    gs, _ = _run_dict(_fig5(stop), tmp_path / "gs")
    np.testing.assert_array_equal(gs["y"].to_numpy(), (0.0 + gs["yp"].to_numpy()) + gs["d"].to_numpy())
    # a one-step delay on every connection is another schedule: it adds a step per hop
    dl = _fig5(stop)
    for con in dl["connections"]:
        con["delay"] = True
    dly, _ = _run_dict(dl, tmp_path / "delay")
    assert not np.array_equal(dly["y"].to_numpy(), y)


def test_schedule_bad_input_exit_2(tmp_path, capsys):
    with pytest.raises(UserError, match=r"\[run\] key 'schedule'.*'jacobi'"):
        load_scenario(FIG5).set("run.schedule", "jacobbi")
    assert main(["run", str(FIG5), "--set", "run.schedule=jacobbi", "--out", str(tmp_path / "x")]) == 2
    assert "schedule" in capsys.readouterr().err
    # delay = true has no meaning of its own under Jacobi: refused, naming the connection
    dl = _fig5(0.1, schedule="jacobi")
    dl["connections"][0]["delay"] = True
    with pytest.raises(UserError, match=r"\[\[connections\]\] #1: with \[run\] schedule = \"jacobi\".*delay"):
        _run_dict(dl, tmp_path / "dl")
