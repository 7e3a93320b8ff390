"""The AdaptiveController2x2 FMU (issue 27): the coupled C law of controller.mimo as an FMI 2/3 CS FMU.

Real FMUs through fmpy and the engine: fmpy's validator, FMI 2 against FMI 3, the 40 s two-axis
loop with the FMU against the same loop with the Python block, and the loop exported as SSP and
run back.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.ssp.ssd import read_ssd
from fmpy.validation import validate_fmu

from cosim import fmus
from cosim.cli import main
from cosim.engine.model.scenario import load_scenario
from cosim.engine.run import run_scenario

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios"


@pytest.mark.parametrize("version", [2, 3])
def test_controller2x2_fmu_validates(version):
    assert validate_fmu(str(fmus.fmu_path("AdaptiveController2x2", version))) == []


#: the control starts here in the short runs (the scenario's 5 s of open loop show nothing more)
T_ON = 0.3


def _short(text: str, stop: float) -> str:
    """The two-axis scenario's text with control from ``T_ON`` and the run ending at ``stop``."""
    assert "stop = 40.0" in text and "t_on = 5.0" in text
    return text.replace("stop = 40.0", f"stop = {stop}").replace("t_on = 5.0", f"t_on = {T_ON}")


def test_fmi2_and_fmi3_controllers_agree_bit_for_bit(tmp_path):
    frames = []
    for v in (2, 3):
        d = tmp_path / f"v{v}"
        d.mkdir()
        text = _short((SCEN / "two_axis_coupled_fmu.toml").read_text(), stop=0.8)
        old = ('fmu = "AdaptiveController2x2"   # the coupled law as an FMI 2.0 Co-Simulation FMU\n'
               "fmi_version = 2")
        assert old in text
        text = text.replace(old, f'fmu = "AdaptiveController2x2"\nfmi_version = {v}')
        toml = d / "s.toml"
        toml.write_text(text)
        res = run_scenario(load_scenario(toml), d / "run")
        assert res.status == "ok", res.message
        frames.append(pd.read_parquet(d / "run" / "signals.parquet"))
    assert frames[0]["u_x"].abs().max() > 1.0          # control is on from T_ON
    pd.testing.assert_frame_equal(frames[0], frames[1], check_exact=True)


def test_bad_coupling_is_refused_at_initialization_with_a_message(tmp_path, capfd):
    path = fmus.fmu_path("AdaptiveController2x2", 2)
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), str(tmp_path / "x")),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c2")
    fmu.instantiate(loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setInteger([vr["G0_sections"], vr["G0_order_1"]], [1, 1])
    fmu.setReal([vr[n] for n in ("G0_num_1_0", "G0_num_1_1", "G0_den_1_0", "G0_den_1_1", "coupling")],
                [0.0, 1.0, 1.0, 5.0, 1.5])
    with pytest.raises(FMICallException):
        fmu.exitInitializationMode()
    assert "coupling c = 1.5 must satisfy |c| < 1" in capfd.readouterr().out
    fmu.freeInstance()


@pytest.mark.slow
def test_controller2x2_fmu_in_the_two_axis_loop_matches_the_python_block(tmp_path):
    """two_axis_coupled.toml (the Python block over the same C law) against two_axis_coupled_fmu.toml
    (the FMU) over the 40 s: u agrees to rounding (the G0 realization and the matrix exponentials of
    the set-up come from scipy in Python, from C in the FMU), far inside the 1e-9 of issue 27."""
    py = run_scenario(load_scenario(SCEN / "two_axis_coupled.toml"), tmp_path / "py")
    fm = run_scenario(load_scenario(SCEN / "two_axis_coupled_fmu.toml"), tmp_path / "fmu")
    assert py.status == "ok" and fm.status == "ok", (py.message, fm.message)
    a = pd.read_parquet(tmp_path / "py" / "signals.parquet")
    b = pd.read_parquet(tmp_path / "fmu" / "signals.parquet")
    assert np.array_equal(a.time, b.time) and a.time.iloc[-1] == 40.0
    for u in ("u_x", "u_y"):
        du, umax = np.abs(a[u] - b[u]).max(), a[u].abs().max()
        print(f"\n{u}: max |du| over the 40 s run {du:.3g}, max |u| {umax:.5g}")
        assert umax > 100.0 and du <= 1e-9 * umax      # measured: 2e-14 relative
    # the FMU's signals are those of the step that ended at each point: one sample later
    for s in ("theta_norm_x", "theta_norm_y", "eps_x"):
        assert np.allclose(a[s].values[:-1], b[s].values[1:], rtol=1e-9, atol=1e-12), s


def test_two_axis_fmu_loop_exports_to_ssp_and_runs_back_bit_for_bit(tmp_path, capsys):
    toml = tmp_path / "loop.toml"
    toml.write_text(_short((SCEN / "two_axis_coupled_fmu.toml").read_text(), stop=0.6))
    assert main(["export-ssp", str(toml), str(tmp_path / "loop.ssp")]) == 0
    out = capsys.readouterr()
    assert "left out" not in out.err, out.err
    ssd = read_ssd(str(tmp_path / "loop.ssp"), validate=True)
    names = sorted(e.name for e in ssd.system.elements)
    assert names == ["ctrl", "dist_x", "dist_y", "meas_x", "meas_y", "plant"]
    ref = run_scenario(load_scenario(toml), tmp_path / "ref")
    back = run_scenario(load_scenario(tmp_path / "loop.ssp"), tmp_path / "back")
    assert ref.status == back.status == "ok", (ref.message, back.message)
    a = pd.read_parquet(tmp_path / "ref" / "signals.parquet")
    b = pd.read_parquet(tmp_path / "back" / "signals.parquet")
    common = [c for c in a.columns if c in b.columns]
    assert {"u_x", "u_y", "y_x", "y_y"} <= set(common)
    pd.testing.assert_frame_equal(b[common], a[common], check_exact=True)
    assert a["u_x"].abs().max() > 1.0


def test_fmu_state_snapshot_restores_an_adapted_2x2_controller(tmp_path):
    """getFMUstate / setFMUstate / serialize round trips of an adapted controller: the whole law
    (both covariance blocks, every filter state) is plain data in the model state."""
    from cosim.fmus import plants
    from cosim.fmus.controller_fmu import g0_parameters

    path = fmus.fmu_path("AdaptiveController2x2", 2)
    md = read_model_description(str(path))
    var = {v.name: v for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), str(tmp_path / "x")),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c2")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    for k, val in {"N": 10, "coupling": 0.15, **g0_parameters(plants.nominal_sections())}.items():
        setter = fmu.setInteger if var[k].type == "Integer" else fmu.setReal
        setter([var[k].valueReference], [val])
    fmu.exitInitializationMode()
    h = 1e-4
    u_vr = [var["u_x"].valueReference, var["u_y"].valueReference]
    y_vr = [var["y_x"].valueReference, var["y_y"].valueReference]

    def steps(k0: int, n: int) -> np.ndarray:
        us = []
        for k in range(k0, k0 + n):
            t = k * h
            u = fmu.getReal(u_vr)
            us.append(u)
            fmu.setReal(y_vr, [np.sin(300.0 * t) + 1e-3 * u[0], 0.5 * np.sin(53.0 * t) + 1e-3 * u[1]])
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        return np.array(us)

    steps(0, 2000)
    assert fmu.getReal([var["theta_norm"].valueReference])[0] > 0.1      # adapted
    state = fmu.getFMUstate()
    a = steps(2000, 500)
    fmu.setFMUstate(state)
    blob = fmu.serializeFMUstate(state)
    fmu.freeFMUstate(state)
    b = steps(2000, 500)
    fmu.setFMUstate(fmu.deSerializeFMUstate(blob))
    c = steps(2000, 500)
    assert np.abs(a).max() > 0 and np.array_equal(a, b) and np.array_equal(a, c)
    fmu.terminate()
    fmu.freeInstance()
