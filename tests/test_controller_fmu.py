"""The AdaptiveController FMU (issue 15 item 3): valid FMI 2.0/3.0, FMU state snapshots of an adapted
controller, clear errors for bad parameters, and the paper_fig5 loop against the Python controller."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from cosim.fmus import plants
from cosim.fmus.controller_fmu import g0_parameters
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from cosim import fmus
from cosim.engine.model.scenario import load_scenario
from cosim.engine.run import run_scenario

REPO = Path(__file__).resolve().parent.parent
H = 1e-4


def _open(version: int, tmp_path: Path, params: dict):
    path = fmus.fmu_path("AdaptiveController", version)
    md = read_model_description(str(path))
    vr = {v.name: v for v in md.modelVariables}
    from fmpy import extract

    cls = FMU2Slave if version == 2 else FMU3Slave
    token = md.guid if version == 2 else md.instantiationToken
    fmu = cls(guid=token, unzipDirectory=extract(str(path), str(tmp_path / f"x{version}")),
              modelIdentifier="AdaptiveController", instanceName="ctrl")
    fmu.instantiate()
    if version == 2:
        fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    for k, val in params.items():
        v = vr[k]
        if v.type in ("Integer", "Int32"):
            (fmu.setInteger if version == 2 else fmu.setInt32)([v.valueReference], [int(val)])
        else:
            (fmu.setReal if version == 2 else fmu.setFloat64)([v.valueReference], [float(val)])
    fmu.exitInitializationMode()
    get = fmu.getReal if version == 2 else fmu.getFloat64
    set_ = fmu.setReal if version == 2 else fmu.setFloat64
    return fmu, vr, get, set_


def _steps(fmu, vr, get, set_, k0, n):
    us = []
    for k in range(k0, k0 + n):
        t = k * H
        us.append(get([vr["u"].valueReference])[0])
        set_([vr["y"].valueReference], [np.sin(300.0 * t) + 0.3 * np.sin(37.3 * t) + 1e-3 * us[-1]])
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=H)
    return np.array(us)


@pytest.mark.parametrize("version", [2, 3])
def test_controller_fmu_validates(version):
    assert validate_fmu(str(fmus.fmu_path("AdaptiveController", version))) == []


@pytest.mark.parametrize("version", [2, 3])
def test_fmu_state_snapshot_restores_an_adapted_controller(version, tmp_path):
    params = {"N": 20, "t_on": 0.0, **g0_parameters(plants.nominal_sections())}
    fmu, vr, get, set_ = _open(version, tmp_path, params)
    _steps(fmu, vr, get, set_, 0, 3000)   # adapt
    th = get([vr["theta_norm"].valueReference])[0]
    assert th > 0.1
    state = fmu.getFMUState() if version == 3 else fmu.getFMUstate()
    a = _steps(fmu, vr, get, set_, 3000, 800)
    if version == 2:
        fmu.setFMUstate(state)
        blob = fmu.serializeFMUstate(state)
        fmu.freeFMUstate(state)
    else:
        fmu.setFMUState(state)
        blob = fmu.serializeFMUState(state)
        fmu.freeFMUState(state)
    b = _steps(fmu, vr, get, set_, 3000, 800)
    state2 = fmu.deSerializeFMUstate(blob) if version == 2 else fmu.deserializeFMUState(blob)
    (fmu.setFMUstate if version == 2 else fmu.setFMUState)(state2)
    c = _steps(fmu, vr, get, set_, 3000, 800)
    assert np.abs(a).max() > 0 and np.array_equal(a, b) and np.array_equal(a, c)
    fmu.terminate()
    fmu.freeInstance()


def test_fmi2_and_fmi3_controllers_agree_bit_for_bit(tmp_path):
    params = {"N": 30, "t_on": 0.01, **g0_parameters(plants.nominal_sections())}
    runs = []
    for v in (2, 3):
        fmu, vr, get, set_ = _open(v, tmp_path, params)
        runs.append(_steps(fmu, vr, get, set_, 0, 2000))
        fmu.terminate()
        fmu.freeInstance()
    assert np.array_equal(runs[0], runs[1]) and np.abs(runs[0]).max() > 0


def test_bad_g0_is_refused_at_initialization_with_a_message(tmp_path, capfd):
    path = fmus.fmu_path("AdaptiveController", 2)
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    from fmpy import extract

    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), str(tmp_path / "bad")),
                    modelIdentifier="AdaptiveController", instanceName="ctrl",
                    fmiCallLogger=None)
    fmu.instantiate(loggingOn=True, callbacks=None)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setInteger([vr["G0_sections"], vr["G0_order_1"]], [1, 1])
    names = ["G0_num_1_0", "G0_num_1_1", "G0_den_1_0", "G0_den_1_1"]
    fmu.setReal([vr[n] for n in names], [0.0, 1.0, 1.0, -5.0])
    with pytest.raises(FMICallException):
        fmu.exitInitializationMode()
    assert "section 1 has its pole at 5" in capfd.readouterr().out


@pytest.mark.slow
def test_controller_fmu_in_the_fig5_loop_matches_the_python_controller(tmp_path):
    """Same loop, the controller once as the Python block and once as the FMU: u agrees to rounding
    (the G0 realization and the matrix exponentials of the set-up are computed by numpy in Python,
    controller.expm, and by C in the FMU, fmus/c/expm.c: one algorithm, other rounding), the RMS
    figures to 4 digits and more."""
    py = run_scenario(load_scenario(REPO / "scenarios" / "paper_fig5.toml"), tmp_path / "py")
    fm = run_scenario(load_scenario(REPO / "scenarios" / "paper_fig5_fmu.toml"), tmp_path / "fmu")
    assert py.status == "ok" and fm.status == "ok", (py.message, fm.message)
    a = pd.read_parquet(tmp_path / "py" / "signals.parquet")
    b = pd.read_parquet(tmp_path / "fmu" / "signals.parquet")
    assert np.array_equal(a.time, b.time)
    du = np.abs(a.u - b.u).max()
    print(f"\nmax |du| over the 40 s run: {du:.3g} (max |u| = {a.u.abs().max():.5g})")
    assert du <= 1e-12 * a.u.abs().max()
    for lo, hi in ((6.5, 15.0), (22.0, 40.0)):
        m = (a.time >= lo) & (a.time < hi)
        ra, rb = np.sqrt(np.mean(a.y[m] ** 2)), np.sqrt(np.mean(b.y[m] ** 2))
        print(f"RMS(y) over [{lo}, {hi}): {ra:.10f} (block) {rb:.10f} (FMU)")
        assert f"{ra:.4g}" == f"{rb:.4g}"
    # the FMU's signals are those of the step that ended at each point: one sample later
    assert np.allclose(a.theta_norm.values[:-1], b.theta_norm.values[1:], rtol=1e-9, atol=1e-12)
