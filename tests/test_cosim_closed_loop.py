"""The adaptive closed loop through FMUs, against a plain-Python loop, and run-to-run determinism.

Scenario file: BeamPlant19 + Disturbance FMUs, a Sum block (y = G[u] + d, eq. (1)) and the
adaptive controller block (eq. (18)).  Reference: the same controller class in a plain
Python loop, the 19th-order plant stepped exactly (ZOH via the matrix exponential of the
cascade realization of ``fmus.plants``), the sinusoids of d computed from their formula,
the noise v taken from the run (it is a counter-based hash inside the FMU).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from cosim.controller.adaptive import AdaptiveController
from cosim.fmus import plants
from scenario_text import LOOP_CONNECTIONS
from scipy.linalg import expm

from cosim.engine.model.scenario import load_scenario
from cosim.engine.run import run_scenario

ROOT = Path(__file__).resolve().parents[1]
H = 1e-4
STOP = 3.0
T_ON = 0.5
SINES = [(1.0, 37.3, 0.0), (0.6, 75.6, 0.5), (0.4, 111.9, 1.0), (0.3, 303.5, 1.5)]
CTRL = {"N": 20, "delta0": 0.01, "t_on": T_ON}

DIST_PARAMS = ", ".join(
    f"a_{i} = {a}, omega_{i} = {w}, phi_{i} = {p}" for i, (a, w, p) in enumerate(SINES, 1)
)
SCENARIO = f"""
[run]
name = "closed_loop"
stop = {STOP}
step = {H}

[components.plant]
fmu = "BeamPlant19"

[components.dist]
fmu = "Disturbance"
parameters = {{ {DIST_PARAMS}, v0 = 0.05, noise_period = 1e-3, seed = 11 }}

[components.meas]
block = "Sum"
parameters = {{ signs = [1.0, 1.0] }}

[components.ctrl]
block = "AdaptiveController"
parameters = {{ G0 = "NominalPlant3", N = {CTRL["N"]}, delta0 = {CTRL["delta0"]}, t_on = {T_ON} }}

{LOOP_CONNECTIONS}
[record]
y = "meas.out"
u = "ctrl.u"
d = "dist.d"
v = "dist.v"
eps = "ctrl.eps"
"""

WINDOWS = {"before": (0.0, T_ON), "steady": (2.0, STOP)}


def rms(t: np.ndarray, x: np.ndarray, window: tuple[float, float]) -> float:
    m = (t >= window[0]) & (t < window[1])
    return float(np.sqrt(np.mean(x[m] ** 2)))


def python_loop(t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The closed loop in plain Python: same controller, plant stepped exactly, d from its formula."""
    G = plants.G()
    A, B, C, D = (np.asarray(m, float) for m in (G.A, G.B, G.C, G.D))
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A * H, B * H
    E = expm(M)
    Ad, Bd, C, D = E[:n, :n], E[:n, n], C[0], float(D[0, 0])
    ctrl = AdaptiveController(plants.G0(), H, **CTRL)
    ds = sum(a * np.sin(p + w * t) for a, w, p in SINES)
    x = np.zeros(n)
    y = np.empty_like(t)
    for k, tk in enumerate(t):
        u = ctrl.output(tk)
        y[k] = C @ x + D * u + ds[k] + v[k]
        ctrl.update(tk, y[k])
        x = Ad @ x + Bd * u
    return y


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("closed_loop") / "closed_loop.toml"
    p.write_text(SCENARIO)
    return p


@pytest.fixture(scope="module")
def run_dir(scenario_file) -> Path:
    res = run_scenario(load_scenario(scenario_file), out_dir=scenario_file.parent / "run1")
    assert res.status == "ok", res.message
    return res.out_dir


def test_rms_matches_plain_python_loop(run_dir):
    df = pd.read_parquet(run_dir / "signals.parquet")
    t = df.time.values
    ds = sum(a * np.sin(p + w * t) for a, w, p in SINES)
    # the Disturbance FMU agrees with the formula (the noise is the only part taken from the run)
    assert np.abs(df.d.values - df.v.values - ds).max() < 1e-9
    y_ref = python_loop(t, df.v.values)
    for name, w in WINDOWS.items():
        ours, ref = rms(t, df.y.values, w), rms(t, y_ref, w)
        assert abs(ours - ref) <= 0.01 * ref, (name, ours, ref)
    # and the controller really works on the 19th-order plant: the output drops by an order of magnitude
    assert rms(t, df.y.values, WINDOWS["steady"]) < 0.1 * rms(t, df.y.values, WINDOWS["before"])


def test_run_folder_contract(run_dir):
    doc = json.loads((run_dir / "run.json").read_text())
    assert {"scenario", "status", "message", "wall_time", "steps", "fmus", "versions", "started"} <= set(doc)
    assert doc["status"] == "ok" and doc["steps"] == round(STOP / H)
    assert set(doc["fmus"]) == {"plant", "dist"}
    # the BLAS kernels are part of what makes the bits (the controller's ZOH set-up goes through them)
    from threadpoolctl import threadpool_info  # noqa: PLC0415

    blas = [d for d in threadpool_info() if d["user_api"] == "blas"]
    assert blas and doc["versions"]["blas"].split(", ")[0].split() == [
        x for x in (blas[0]["internal_api"], blas[0]["version"], blas[0].get("architecture")) if x]
    for info in doc["fmus"].values():
        assert {"path", "guid", "sha256", "fmi_version"} <= set(info)
        assert hashlib.sha256(Path(info["path"]).read_bytes()).hexdigest() == info["sha256"]
    df = pd.read_parquet(run_dir / "signals.parquet")
    assert list(df.columns) == ["time", "y", "u", "d", "v", "eps"]
    assert len(df) == round(STOP / H) + 1 and all(df.dtypes == np.float64)


@pytest.mark.process
def test_same_scenario_twice_is_bit_identical(scenario_file, run_dir):
    """Second run through the CLI (a fresh process), with a shorter stop to keep it cheap: its rows
    must equal the first rows of the in-process run bit for bit; then a full repeat compares files."""
    out = scenario_file.parent / "run2"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "cosim.cli",
            "run",
            str(scenario_file),
            "--out",
            str(out),
            "--set",
            "run.stop=1.0",
            "--no-progress",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        # this process's environment (OPENBLAS_CORETYPE is set on these machines; the other kernels
        # give the same bits since controller/expm.py uses no BLAS: test_determinism_blas)
        env={**os.environ, "PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )
    assert proc.returncode == 0, proc.stderr
    assert "ok: closed_loop" in proc.stdout and "steps" in proc.stdout
    a = pd.read_parquet(run_dir / "signals.parquet")
    b = pd.read_parquet(out / "signals.parquet")
    assert len(b) == round(1.0 / H) + 1
    for col in a.columns:
        assert a[col].values[: len(b)].view(np.int64).tolist() == b[col].values.view(np.int64).tolist(), col


def test_second_full_run_identical_file_content(scenario_file, run_dir):
    res = run_scenario(load_scenario(scenario_file), out_dir=scenario_file.parent / "run3")
    a = pd.read_parquet(run_dir / "signals.parquet")
    b = pd.read_parquet(res.out_dir / "signals.parquet")
    assert a.equals(b)
    assert np.array_equal(a.to_numpy().view(np.int64), b.to_numpy().view(np.int64))
