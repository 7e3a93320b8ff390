"""The two-axis scenarios through the real CLI, judged per axis from the recorded signals (issue 17).

Targets (issue 17): decentralized (one AdaptiveController per axis) at c = 0.04: steady RMS(y) <=
1.15 x noise per axis; the coupled law at c = 0.15: steady <= 1.02 x noise, and after new sinusoids
on both axes at 20 s back to <= 1.2 x noise within 2 s.  The coupled run is shortened from 40 s to
24 s (the [22, 24] s window is the hard part of [22, 40]; the full run is in the README table).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.study.two_axis import axis_table

ROOT = Path(__file__).resolve().parent.parent


def _cosim(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=900)


def _row(table: pd.DataFrame, axis: str) -> pd.Series:
    return table[table["axis"] == axis].iloc[0]


@pytest.mark.process
def test_decentralized_at_c_004_stays_within_115_percent_of_the_noise(tmp_path):
    out = tmp_path / "dec"
    proc = _cosim("run", "scenarios/two_axis_decentralized.toml", "--out", str(out), "--no-progress")
    assert proc.returncode == 0, proc.stderr
    cols = pd.read_parquet(out / "signals.parquet").columns
    assert {"y_x", "y_y", "v_x", "v_y"} <= set(cols)
    table = axis_table([out])
    for axis in ("x", "y"):
        r = _row(table, axis)["RMS(y)/noise steady"]
        assert 1.0 < r <= 1.15, f"axis {axis}: steady RMS(y)/noise = {r:.4f}"   # measured 1.114 / 1.114


@pytest.mark.process
def test_coupled_law_at_c_015_rejects_and_reconverges(tmp_path):
    out = tmp_path / "cpl"
    proc = _cosim("run", "scenarios/two_axis_coupled.toml", "--out", str(out), "--no-progress",
                  "--set", "run.stop=24.0")
    assert proc.returncode == 0, proc.stderr
    table = axis_table([out])
    for axis in ("x", "y"):
        r = _row(table, axis)
        assert r["RMS(y)/noise steady"] <= 1.02, (axis, r.to_dict())          # measured 1.003 / 1.005
        assert r["RMS(y)/noise after"] <= 1.2, (axis, r.to_dict())            # [22, 24] s
        assert r["back to 1.2 x noise after change (s)"] <= 2.0, (axis, r.to_dict())


@pytest.mark.process
def test_coupled_block_rejects_a_bad_coupling_with_exit_2(tmp_path):
    proc = _cosim("validate", "scenarios/two_axis_coupled.toml", "--set", 'ctrl.coupling="strong"')
    assert proc.returncode == 2
    assert "coupling" in proc.stderr and "Traceback" not in proc.stderr
    proc = _cosim("validate", "scenarios/two_axis_coupled.toml", "--set", "ctrl.Nn=3")
    assert proc.returncode == 2 and "Nn" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("key", ["y_x", "v_y"])
def test_per_axis_metrics_name_a_missing_column(tmp_path, key):
    from cosim.engine.errors import UserError
    from cosim.study.two_axis import axis_metrics

    d = tmp_path / "r"
    d.mkdir()
    cols = {"time": [0.0, 1e-4], "y_x": [0.0, 0.0], "y_y": [0.0, 0.0], "v_x": [0.0, 0.0], "v_y": [0.0, 0.0]}
    del cols[key]
    pd.DataFrame(cols).to_parquet(d / "signals.parquet")
    if key.startswith("y"):
        with pytest.raises(UserError, match=key):
            axis_metrics(d)
    else:
        m = axis_metrics(d)   # without v_y the noise-relative figures of y are left out, not invented
        assert not ((m["axis"] == "y") & (m["metric"] == "y_rms_over_noise")).any()


def test_block_forwards_events_and_steps_the_controller(tmp_path):
    from cosim.study.mimo_block import make_coupled_controller

    params = {"coupling": 0.15, "N": 5, "t_on": 0.0}
    block = make_coupled_controller(params, 1e-4, tmp_path, "[components.ctrl]", {})
    assert block.inputs == ("y_x", "y_y") and block.outputs == ("u_x", "u_y") and block.feedthrough == {}
    for k in range(20):
        block.output(k * 1e-4, [0.0, 0.0])
        block.update(k * 1e-4, [1.0, -0.5])
    assert block.signal_values[block.signal_names.index("y_y")] == -0.5
    block.freeze()
    assert block.ctrl.frozen and not hasattr(block, "set")
    # the 2 x 2 G0 it built is diag(G0, G0) [[1, c], [c, 1]]: entry (0, 1) is 0.15 x entry (0, 0)
    e = block.ctrl.entries
    g = [C @ np.linalg.solve(300j * np.eye(3) - A, B) + D for A, B, C, D in e[0]]
    assert abs(g[1] / g[0] - 0.15) < 1e-9
