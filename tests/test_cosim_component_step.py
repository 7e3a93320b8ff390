"""A step per component (issue 12, item 3) on the project's StepSizes / FixedStep test FMUs.

fmus/c/test_steps.c integrates y' = u with Euler in internal steps; FixedStep (FMI 3) declares
fixedInternalStepSize = 0.1 s, StepSizes with ``max_step`` refuses longer steps (a stiff vendor
model).  Each run is compared with ``fmpy.simulate_fmu`` of the FMU alone at its own step, sample for
sample at the FMU's communication points, and held (zero-order) in between.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import testfmus
from fmpy import simulate_fmu

from cosim.engine.errors import UserError
from cosim.engine.model.scenario import Scenario
from cosim.engine.run import run_scenario, validate_scenario

ROOT = Path(__file__).resolve().parents[1]


def scenario(out: Path, plant: dict, h: float, stop: float) -> Scenario:
    return Scenario.from_dict({
        "run": {"name": "steps", "stop": stop, "step": h, "output": str(out)},
        "components": {"p": plant},
        "record": {"y": "p.y", "steps": "p.steps"},
    })


def run(sc: Scenario) -> pd.DataFrame:
    res = run_scenario(sc)
    assert res.status == "ok", res.message
    return pd.read_parquet(res.out_dir / "signals.parquet")


def test_fixed_internal_step_coarser_than_the_master_is_the_default(tmp_path, capfd):
    """FMI 3 fixedInternalStepSize = 0.1 s in a 0.01 s loop: stepped every 10th step, held in between."""
    path = str(testfmus.steps_fmu(3, 0.1))
    plant = {"fmu": path, "parameters": {"u": 2.0}}
    df = run(scenario(tmp_path, plant, 0.01, 1.0))
    assert "stepped every 0.1 s, the FMU's fixedInternalStepSize" in capfd.readouterr().err
    ref = simulate_fmu(path, stop_time=1.0, output_interval=0.1, start_values={"u": 2.0},
                       output=["y", "steps"])
    t = df["time"].to_numpy()
    assert len(t) == 101 and t[0] == 0.0
    at = np.arange(0, 101, 10)  # the FMU's communication points
    np.testing.assert_allclose(t[at], ref["time"], rtol=0, atol=1e-12)  # no one-step shift
    np.testing.assert_array_equal(df["y"].to_numpy()[at], ref["y"])
    np.testing.assert_array_equal(df["steps"].to_numpy()[at], ref["steps"])
    # held in between: the value of the FMU's last communication point
    np.testing.assert_array_equal(df["y"].to_numpy(), np.repeat(ref["y"], 10)[:101])


def test_explicit_coarse_step_for_an_fmi2_fmu_without_the_attribute(tmp_path):
    """FMI 2 cannot declare its internal step: step = 0.1 on the component says it."""
    path = str(testfmus.steps_fmu(2, 0.1))
    plant = {"fmu": path, "parameters": {"u": 2.0}, "step": 0.1}
    df = run(scenario(tmp_path, plant, 0.01, 1.0))
    ref = simulate_fmu(path, stop_time=1.0, output_interval=0.1, start_values={"u": 2.0}, output=["y"])
    np.testing.assert_array_equal(df["y"].to_numpy()[::10], ref["y"])
    # without it, validate (a throw-away twin's first step) and the run refuse the 0.01 s step alike
    plant.pop("step")
    with pytest.raises(UserError, match="refuses the communication step"):
        validate_scenario(scenario(tmp_path / "v", plant, 0.01, 1.0))


def test_finer_step_is_sub_stepped_with_inputs_held(tmp_path):
    """An FMU refusing steps above 1e-5 s runs in a 1e-4 s loop with step = 1e-5 (10 sub-steps)."""
    path = str(testfmus.steps_fmu(2))
    # internal_step = max_step: the FMU integrates in exact 1e-5 s steps whatever rounding the
    # master's step has (fmpy's steps are differences of its time grid), so the two match exactly
    params = {"u": 3.0, "max_step": 1e-5, "internal_step": 1e-5}
    sc = scenario(tmp_path / "no", {"fmu": path, "parameters": params}, 1e-4, 0.01)
    with pytest.raises(UserError, match=r"refuses the communication step \[run\] step = 0.0001 s"):
        validate_scenario(sc)
    df = run(scenario(tmp_path, {"fmu": path, "parameters": params, "step": 1e-5}, 1e-4, 0.01))
    ref = simulate_fmu(path, stop_time=0.01, output_interval=1e-5, start_values=params, output=["y", "steps"])
    np.testing.assert_array_equal(df["time"].to_numpy(), np.arange(101) * 1e-4)
    np.testing.assert_allclose(ref["time"][::10], df["time"], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(df["steps"].to_numpy(), ref["steps"][::10])
    np.testing.assert_array_equal(df["y"].to_numpy(), ref["y"][::10])


@pytest.mark.parametrize(
    ("fixed", "h", "step", "match"),
    [
        (None, 0.01, 0.025, r"key 'step': the component's step 0.025 s is neither a whole multiple nor a "
                            r"whole divisor of the master step \[run\] step = 0.01 s"),
        (0.1, 0.03, None, r"fixedInternalStepSize \(its default step\) 0.1 s is neither a whole multiple "
                          r"nor a whole divisor of the master step \[run\] step = 0.03 s"),
        (0.1, 0.01, 0.05, r"fixed internal step of 0.1 s, so its communication step \(0.05 s"),
    ],
)
def test_unresolvable_step_mismatch_names_both_steps(tmp_path, fixed, h, step, match):
    plant = {"fmu": str(testfmus.steps_fmu(3, fixed))}
    if step is not None:
        plant["step"] = step
    with pytest.raises(UserError, match=match):
        validate_scenario(scenario(tmp_path, plant, h, 0.3 if h == 0.03 else 1.0))


@pytest.mark.process
def test_mismatch_is_exit_2_from_the_cli(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text(
        f'[run]\nstop = 1.0\nstep = 0.01\noutput = "{tmp_path / "out"}"\n'
        f'[components.p]\nfmu = "{testfmus.steps_fmu(2)}"\nstep = 0.025\n[record]\ny = "p.y"\n'
    )
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "validate", str(toml)], capture_output=True,
                       text=True, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    assert "0.025 s" in r.stderr and "0.01 s" in r.stderr and "Traceback" not in r.stderr


def test_model_exchange_coarse_step_equals_its_own_master_step(tmp_path):
    """An ME FMU with step = 2 h takes the same CVode steps as in a master of step 2 h: equal samples."""
    me = {"fmu": "NominalPlant3", "kind": "me", "parameters": {"u": 1.0}}

    def y(h, stop, extra, out):
        sc = Scenario.from_dict({"run": {"stop": stop, "step": h, "output": str(out)},
                                 "components": {"p": {**me, **extra}}, "record": {"y": "p.y"}})
        return run(sc)["y"].to_numpy()

    fine = y(1e-4, 0.01, {"step": 2e-4}, tmp_path / "a")
    coarse = y(2e-4, 0.01, {}, tmp_path / "b")
    np.testing.assert_array_equal(fine[::2], coarse)
    np.testing.assert_array_equal(fine[1::2], coarse[:-1])  # held between its steps
    with pytest.raises(UserError, match="Model-Exchange FMU is integrated by CVode"):
        y(1e-4, 0.01, {"step": 5e-5}, tmp_path / "c")
