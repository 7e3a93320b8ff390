"""FMU state get/set/serialize, reset, several instances at once, and the Model-Exchange twins."""

from __future__ import annotations

from ctypes import c_double

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from cosim.fmus.plants import PLANTS, cascade
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model
from fmpy.fmi3 import FMU3Model

from cosim import fmus

H = 1e-4


def drive(inst, k0, n, rng_seed):
    rng = np.random.default_rng(rng_seed)
    y = []
    for k in range(k0, k0 + n):
        inst.set(u=rng.standard_normal())
        inst.step(k * H, H)
        y.append(inst.get("y")[0])
    return np.array(y)


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_get_set_and_serialized_state_replay_exactly(open_fmu, fmi_version):
    inst = open_fmu(fmus.fmu_path("BeamPlant19", fmi_version))
    drive(inst, 0, 300, 1)
    state = inst.fmu.getFMUState()
    blob = inst.fmu.serializeFMUState(state)
    first = drive(inst, 300, 200, 2)
    inst.fmu.setFMUState(state)
    again = drive(inst, 300, 200, 2)
    np.testing.assert_array_equal(first, again)
    # a serialized state restores into another instance of the same FMU
    other = open_fmu(fmus.fmu_path("BeamPlant19", fmi_version), name="other")
    deserialize = other.fmu.deSerializeFMUstate if fmi_version == 2 else other.fmu.deserializeFMUState
    restored = deserialize(blob)
    other.fmu.setFMUState(restored)
    np.testing.assert_array_equal(drive(other, 300, 200, 2), first)
    inst.fmu.freeFMUState(state)
    other.fmu.freeFMUState(restored)


def test_disturbance_state_includes_parameters_and_time(open_fmu):
    inst = open_fmu(fmus.fmu_path("Disturbance", 3), parameters={"a_1": 1.0, "omega_1": 40.0, "v0": 0.1})
    for k in range(50):
        inst.step(k * H, H)
    state = inst.fmu.getFMUState()
    before = inst.get("d", "ds", "v")
    inst.set(a_1=5.0)
    for k in range(50, 80):
        inst.step(k * H, H)
    inst.fmu.setFMUState(state)
    assert inst.get("d", "ds", "v") == before
    inst.step(50 * H, H)     # time is restored too: stepping on from t = 50 h is accepted


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_reset_gives_a_fresh_instance(open_fmu, fmi_version):
    inst = open_fmu(fmus.fmu_path("NominalPlant3", fmi_version))
    y1 = drive(inst, 0, 100, 3)
    inst.fmu.reset()
    inst.initialize()
    np.testing.assert_array_equal(drive(inst, 0, 100, 3), y1)


def test_instances_are_independent(open_fmu):
    path = fmus.fmu_path("BeamPlant19", 2)
    solo = drive(open_fmu(path, name="solo"), 0, 100, 4)
    a, b = open_fmu(path, name="a"), open_fmu(path, name="b")
    ra, rb = np.random.default_rng(4), np.random.default_rng(5)
    ya = []
    for k in range(100):
        a.set(u=ra.standard_normal())
        b.set(u=10 * rb.standard_normal())
        a.step(k * H, H)
        b.step(k * H, H / 4)      # other instance, other step size (its own expm cache)
        b.step(k * H + H / 4, 3 * H / 4)
        ya.append(a.get("y")[0])
    np.testing.assert_array_equal(np.array(ya), solo)


def _me_instance(path, fmi_version):
    md = read_model_description(str(path))
    cls = FMU2Model if fmi_version == 2 else FMU3Model
    token = md.guid if fmi_version == 2 else md.instantiationToken
    fmu = cls(guid=token, unzipDirectory=extract(str(path)),
              modelIdentifier=md.modelExchange.modelIdentifier, instanceName="me")
    fmu.instantiate()
    if fmi_version == 2:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
    else:
        fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    fmu.enterContinuousTimeMode()
    return md, fmu


@pytest.mark.parametrize("fmi_version", [2, 3])
@pytest.mark.parametrize("name", list(PLANTS))
def test_model_exchange_derivatives_and_output(name, fmi_version):
    sys = cascade(PLANTS[name]())
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    md, fmu = _me_instance(fmus.fmu_path(name, fmi_version, "me"), fmi_version)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    x = np.random.default_rng(6).standard_normal(n)
    u = 0.7
    set_real = fmu.setReal if fmi_version == 2 else fmu.setFloat64
    get_real = fmu.getReal if fmi_version == 2 else fmu.getFloat64
    fmu.setContinuousStates((c_double * n)(*x), n)
    set_real([vr["u"]], [u])
    dx_buf = (c_double * n)()
    (fmu.getDerivatives if fmi_version == 2 else fmu.getContinuousStateDerivatives)(dx_buf, n)
    dx = np.array(dx_buf)
    x_back = (c_double * n)()
    fmu.getContinuousStates(x_back, n)
    np.testing.assert_array_equal(np.array(x_back), x)
    ref = A @ x + B[:, 0] * u
    assert np.max(np.abs(dx - ref)) <= 1e-12 * np.max(np.abs(ref))
    y = get_real([vr["y"]])[0]
    assert y == pytest.approx(C[0] @ x + D[0, 0] * u, rel=1e-13)
    assert md.derivatives[0].variable.name == "der(x_1)" and len(md.derivatives) == n
    fmu.terminate()
    fmu.freeInstance()


@pytest.mark.slow
@pytest.mark.parametrize("name, fmi_version", [("BeamPlant19", 2), ("NominalPlant3", 3)])
def test_model_exchange_integrates_to_the_exact_step_response(name, fmi_version):
    """An ODE solver driving the ME twin through setTime/setContinuousStates/getDerivatives
    reproduces the exact step response (for a constant input, ZOH is exact)."""
    sys = cascade(PLANTS[name]())
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    md, fmu = _me_instance(fmus.fmu_path(name, fmi_version, "me"), fmi_version)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    (fmu.setReal if fmi_version == 2 else fmu.setFloat64)([vr["u"]], [1.0])
    get_dx = fmu.getDerivatives if fmi_version == 2 else fmu.getContinuousStateDerivatives
    buf = (c_double * n)()

    def rhs(t, x):
        fmu.setTime(t)
        fmu.setContinuousStates((c_double * n)(*x), n)
        get_dx(buf, n)
        return np.array(buf)

    t_eval = np.linspace(0.0, 0.01, 11)
    sol = scipy.integrate.solve_ivp(rhs, (0.0, 0.01), np.zeros(n), method="Radau", t_eval=t_eval,
                                    rtol=1e-11, atol=1e-14, jac=A)
    fmu.setContinuousStates((c_double * n)(*sol.y[:, -1]), n)
    y_fmu = (fmu.getReal if fmi_version == 2 else fmu.getFloat64)([vr["y"]])[0]
    fmu.terminate()
    fmu.freeInstance()
    y_ref = []
    for t in t_eval:
        M = np.zeros((n + 1, n + 1))
        M[:n, :n], M[:n, n] = A * t, B[:, 0] * t
        y_ref.append(C[0] @ scipy.linalg.expm(M)[:n, n] + D[0, 0])
    y_ode = C[0] @ sol.y + D[0, 0]
    assert np.max(np.abs(y_ode - y_ref)) < 1e-7 * np.max(np.abs(y_ref))
    assert y_fmu == pytest.approx(y_ode[-1], rel=1e-12)


def test_fmpy_cvode_on_the_me_twin_is_accurate():
    """The ME twin declares realistic state nominals, so a solver with atol = rtol * nominal
    (fmpy's CVode) is accurate although the states are ~1e-5 (with nominal 1 it was off by 1e-5)."""
    from fmpy import simulate_fmu

    name = "NominalPlant3"
    path = fmus.fmu_path(name, 2, "me")
    md = read_model_description(str(path))
    nominals = [float(v.nominal) for v in md.modelVariables if v.name.startswith("x_")]
    assert len(nominals) == 3 and max(nominals) < 1e-2
    res = simulate_fmu(str(path), stop_time=0.02, output_interval=1e-3, start_values={"u": 1.0},
                       relative_tolerance=1e-8, output=["y"])
    sys = cascade(PLANTS[name]())
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    err = 0.0
    for t, y in zip(res["time"], res["y"], strict=True):
        M = np.zeros((n + 1, n + 1))
        M[:n, :n], M[:n, n] = A * t, B[:, 0] * t
        err = max(err, abs(y - (C[0] @ scipy.linalg.expm(M)[:n, n] + D[0, 0])))
    assert err < 1e-6 * np.max(np.abs(res["y"]))
