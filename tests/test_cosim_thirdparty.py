"""Swapping the plant: a third-party FMU (pythonfmu, not our C) with its own variable names.

The vendor FMU (scenarios/thirdparty/vendor_plant.py: input ``cmd``, output
``los_x``) is built here with pythonfmu, loaded by fmpy, and replaces
BeamPlant19 in the adaptive scenario purely through the scenario's
``inputs = {u = "cmd"}`` / ``outputs = {y = "los_x"}`` mapping.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.linalg import expm

from cosim.engine.model.scenario import Scenario
from cosim.engine.run import run_scenario

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scenarios" / "thirdparty"))
import vendor_plant  # noqa: E402
from build import build_vendor_fmu  # noqa: E402

H = 1e-4


@pytest.fixture(scope="module")
def vendor_fmu(tmp_path_factory) -> Path:
    return build_vendor_fmu(tmp_path_factory.mktemp("vendor"))


def adaptive_scenario(plant: dict, out: Path, stop: float = 2.0) -> Scenario:
    return Scenario.from_dict(
        {
            "run": {"name": "vendor", "stop": stop, "step": H, "output": str(out)},
            "components": {
                "plant": plant,
                "dist": {
                    "fmu": "Disturbance",
                    "parameters": {
                        "a_1": 1.0,
                        "omega_1": 37.3,
                        "a_2": 0.5,
                        "omega_2": 111.9,
                        "a_3": 0.3,
                        "omega_3": 303.5,
                        "v0": 0.02,
                        "seed": 5,
                    },
                },
                "meas": {"block": "Sum"},
                "ctrl": {
                    "block": "AdaptiveController",
                    "parameters": {"G0": "NominalPlant3", "N": 20, "t_on": 0.3},
                },
            },
            "connections": [
                {"from": "ctrl.u", "to": "plant.u"},
                {"from": "plant.y", "to": "meas.in1"},
                {"from": "dist.d", "to": "meas.in2"},
                {"from": "meas.out", "to": "ctrl.y"},
            ],
            "record": {"y": "meas.out", "u": "ctrl.u", "yp": "plant.y"},
        }
    )


def test_vendor_fmu_is_exact_zoh_of_its_model(vendor_fmu, tmp_path):
    """Independent check of the vendor FMU: our own exact ZOH of its realization, same input."""
    sc = Scenario.from_dict(
        {
            "run": {"stop": 0.05, "step": H, "output": str(tmp_path)},
            "components": {
                "src": {"fmu": "Disturbance", "parameters": {"a_1": 50.0, "omega_1": 900.0, "v0": 20.0}},
                "plant": {"fmu": str(vendor_fmu)},
            },
            "connections": [{"from": "src.d", "to": "plant.cmd"}],
            "record": {"u": "src.d", "y": "plant.los_x"},
        }
    )
    res = run_scenario(sc)
    assert res.status == "ok", res.message
    df = pd.read_parquet(tmp_path / "signals.parquet")
    A, B, C, D = vendor_plant.realization()
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A * H, B * H
    E = expm(M)
    x = np.zeros(n)
    y = []
    for u in df.u.values:
        y.append(C[0] @ x + D * u)
        x = E[:n, :n] @ x + E[:n, n] * u
    assert np.abs(df.y.values).max() > 0.01
    np.testing.assert_allclose(df.y.values, y, rtol=0, atol=1e-12 * np.abs(y).max())


@pytest.mark.slow
def test_adaptive_scenario_with_vendor_plant(vendor_fmu, tmp_path):
    plant = {"fmu": str(vendor_fmu), "inputs": {"u": "cmd"}, "outputs": {"y": "los_x"}}
    res = run_scenario(adaptive_scenario(plant, tmp_path / "vendor"))
    assert res.status == "ok", res.message
    df = pd.read_parquet(tmp_path / "vendor" / "signals.parquet")
    t, y = df.time.values, df.y.values
    before = np.sqrt(np.mean(y[t < 0.3] ** 2))
    after = np.sqrt(np.mean(y[t >= 1.5] ** 2))
    assert np.abs(df.u.values).max() > 0  # the controller acted through the vendor's 'cmd'
    assert after < 0.1 * before, (before, after)


def test_alias_and_variable_name_are_one_port(vendor_fmu, tmp_path):
    """plant.y and plant.los_x name the same variable: exchanged once per step, recordable by both names."""
    from cosim.engine.run import validate_scenario

    plant = {"fmu": str(vendor_fmu), "inputs": {"u": "cmd"}, "outputs": {"y": "los_x"}}
    sc = adaptive_scenario(plant, tmp_path, stop=0.01)
    sc.data["record"]["los"] = "plant.los_x"
    system = validate_scenario(Scenario.from_dict(sc.to_dict()))
    assert [p for c, p in system.order if c == "plant"] == ["y"]
    assert ("los", "plant", "y") in system.records


def test_unknown_vendor_variable_suggests(vendor_fmu, tmp_path):
    from cosim.engine.errors import UserError

    plant = {"fmu": str(vendor_fmu), "inputs": {"u": "cmnd"}, "outputs": {"y": "los_x"}}
    with pytest.raises(
        UserError, match=r"key 'inputs.u': the FMU has no input variable 'cmnd'; did you mean 'cmd'"
    ):
        run_scenario(adaptive_scenario(plant, tmp_path / "x"))
