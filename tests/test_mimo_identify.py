"""Identification of the 2 x 2 plant (issue 17, item 6): per-channel fits and the measured coupling.

``cosim identify`` with two --input and two --output names excites each input in turn through the
real FMU; the coupling |G_xy / G_xx| must recover BeamPlant2x2's c within 5 %, and the coupled
controller built on the identified 2 x 2 G0 must meet the coupled scenario's figures.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cosim.controller.mimo_identify import coupling_table
from cosim.fmus.plants import freqresp2x2

from cosim.study.two_axis import axis_table

ROOT = Path(__file__).resolve().parent.parent
IDENT = ["identify", "BeamPlant2x2", "--input", "u_x", "--input", "u_y", "--output", "y_x", "--output", "y_y",
         "--band", "10:600", "--periods", "2"]


def _cosim(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=900)


def test_coupling_of_the_analytic_response_is_c():
    w = np.logspace(0, 3, 50)
    t = coupling_table(w, freqresp2x2(w, 0.07), inputs=["u_x", "u_y"], outputs=["y_x", "y_y"])
    np.testing.assert_allclose(t["coupling"], 0.07, rtol=1e-12)
    np.testing.assert_allclose(t["max"] - t["min"], 0.0, atol=1e-12)
    assert list(t["input"]) == ["u_y", "u_x"]


@pytest.fixture(scope="module")
def identified(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ident")
    proc = _cosim(*IDENT, "--param", "c=0.15", "--noise-rms", "1e-6", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "coupling u_y -> y_x" in proc.stdout
    return out


@pytest.mark.process
def test_identify_recovers_the_coupling_within_5_percent(identified):
    doc = json.loads((identified / "model2x2.json").read_text())
    assert doc["inputs"] == ["u_x", "u_y"] and doc["outputs"] == ["y_x", "y_y"]
    for c in doc["coupling"]:
        assert abs(c["coupling"] / 0.15 - 1) < 0.05, c
    for row in doc["entries"]:
        for e in row:
            assert e["order"] == 3 and e["fit_error"] < 0.03   # measured 1.6 % with the 1e-6 noise


@pytest.mark.process
def test_coupled_controller_on_the_identified_G0_meets_the_figures(identified, tmp_path):
    text = (ROOT / "scenarios" / "two_axis_coupled.toml").read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith("coupling = ")]
    lines = [f'G0 = "{identified / "model2x2.json"}"' if ln.startswith("G0 = ") else ln for ln in lines]
    scen = tmp_path / "two_axis_identified.toml"
    scen.write_text("\n".join(lines) + "\n")
    out = tmp_path / "run"
    proc = _cosim("run", str(scen), "--out", str(out), "--no-progress", "--set", "run.stop=24.0")
    assert proc.returncode == 0, proc.stderr
    table = axis_table([out])
    for _, r in table.iterrows():
        assert r["RMS(y)/noise steady"] <= 1.02 and r["RMS(y)/noise after"] <= 1.2, r.to_dict()
        assert r["back to 1.2 x noise after change (s)"] <= 2.0, r.to_dict()


@pytest.mark.process
def test_a_2x2_model_with_an_extra_coupling_is_refused(identified, tmp_path):
    proc = _cosim("validate", "scenarios/two_axis_coupled.toml", "--set",
                  f'ctrl.G0="{identified / "model2x2.json"}"')
    assert proc.returncode == 2 and "remove 'coupling'" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.process
def test_without_coupling_the_cross_channels_are_zero_entries(tmp_path):
    proc = _cosim(*IDENT, "--param", "c=0.0", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "model2x2.json").read_text())
    assert doc["entries"][0][1] is None and doc["entries"][1][0] is None
    assert doc["entries"][0][0]["fit_error"] < 0.01
    assert "u_y -> y_x: no measurable response" in proc.stdout
