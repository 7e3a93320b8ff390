"""Model Exchange with events (issue 12, item 3) on the project's own ME test FMUs, FMI 2 and 3.

* BouncingMass (fmus/c/test_bounce.c): a state event from the indicator z = h, v := -e v at impact,
  terminateSimulation at the ``max_bounces``-th bounce;
* Staircase (fmus/c/test_staircase.c): time events, y steps by 1 every T s (nextEventTime);
* Quantizer (fmus/c/test_quantizer.c): step events, completedIntegratorStep asks for event mode;
* Saturation (fmus/c/test_saturation.c): indicators that depend on the input, so a new input at a
  communication point can be an event there.

Each run is cross-checked against ``fmpy.simulate_fmu`` (ME, CVode) on the same output grid
(output_interval = the communication step): the time columns are the same (no one-step shift) and
the FMI cross-check rule holds (a tube of +-10 % of the reference's range, at most 10 % of the samples
outside).  Independently of fmpy: the bounce times and heights of the analytic ballistic solution,
the staircase's values and area at every communication point, the quantizer's rule replayed on its
analytic state, and terminateSimulation -> status ``terminated`` with the rows on disk.
"""

from __future__ import annotations

import ctypes
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import test_cosim_validate_probe as probe
import testfmus
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

import cosim
from cosim.engine.fmi.archive import check_fmu_archive
from cosim.engine.fmi.fmu import capability
from cosim.engine.model.scenario import Scenario
from cosim.engine.run import run_scenario

ROOT = Path(__file__).resolve().parents[1]
H = 0.01  # communication step = fmpy's output interval
G, E, H0, V_MIN = 9.81, 0.7, 1.0, 0.1  # BouncingMass defaults


def scenario(out: Path, fmu: Path, record: dict, stop: float, parameters: dict | None = None) -> Scenario:
    return Scenario.from_dict({
        "run": {"name": "events", "stop": stop, "step": H, "output": str(out)},
        "components": {"p": {"fmu": str(fmu), "parameters": parameters or {}}},
        "record": record,
    })


def run(out: Path, fmu: Path, record: dict, stop: float, parameters: dict | None = None,
        status: str = "ok") -> pd.DataFrame:
    res = run_scenario(scenario(out, fmu, record, stop, parameters))
    assert res.status == status, res.message
    return pd.read_parquet(res.out_dir / "signals.parquet")


def reference(fmu: Path, names: list[str], stop: float, parameters: dict | None = None, rtol: float = 1e-5):
    return simulate_fmu(str(fmu), stop_time=stop, output_interval=H, record_events=False, output=names,
                        start_values=parameters or {}, relative_tolerance=rtol)


def assert_cross_check(df: pd.DataFrame, ref, columns: dict[str, str]) -> None:
    """Same time grid, and the FMI cross-check tube: +-10 % of the reference's range, <= 10 % outside."""
    np.testing.assert_array_equal(df["time"].to_numpy(), ref["time"])  # no one-step shift
    for alias, name in columns.items():
        x, r = df[alias].to_numpy(dtype=float), np.asarray(ref[name], dtype=float)
        outside = np.abs(x - r) > 0.1 * max(np.ptp(r), 1e-12)
        assert outside.mean() <= 0.1, (name, outside.mean())


def bounce_times(n: int, h0: float = H0, g: float = G, e: float = E) -> np.ndarray:
    """Impact times of the ballistic solution: t1 = sqrt(2 h0 / g), then flights of 2 e^k v1 / g."""
    v1 = math.sqrt(2 * g * h0)
    flights = [2 * e**k * v1 / g for k in range(1, n)]
    return math.sqrt(2 * h0 / g) + np.concatenate([[0.0], np.cumsum(flights)])


def ballistic_height(t: np.ndarray, impacts: np.ndarray, h0: float = H0, g: float = G, e: float = E):
    """h(t) of the ballistic solution between the impacts (rest after the last one)."""
    v1 = math.sqrt(2 * g * h0)
    h = np.empty_like(t)
    for j, tj in enumerate(t):
        k = int(np.searchsorted(impacts, tj, side="right"))  # impacts so far
        if k == 0:
            h[j] = h0 - g * tj**2 / 2
        elif k == len(impacts):
            h[j] = 0.0
        else:
            s, v = tj - impacts[k - 1], e**k * v1
            h[j] = v * s - g * s**2 / 2
    return h


@pytest.mark.parametrize("fmi", [2, 3])
def test_bouncing_mass_state_events(tmp_path, fmi):
    """State events: impacts where z = h crosses zero, located by CVode inside the steps."""
    fmu = testfmus.bounce_fmu(fmi)
    assert validate_fmu(str(fmu)) == []  # fmpy's schema and rule validation of our modelDescription.xml
    df = run(tmp_path, fmu, {"h": "p.h", "v": "p.v", "n": "p.bounces"}, 3.0)
    t = df["time"].to_numpy()
    assert len(t) == 301
    ref = reference(fmu, ["h", "v", "bounces"], 3.0)
    assert_cross_check(df, ref, {"h": "h", "v": "v", "n": "bounces"})
    tight = reference(fmu, ["h", "v", "bounces"], 3.0, rtol=1e-9)
    np.testing.assert_allclose(df["h"], tight["h"], atol=1e-6)
    np.testing.assert_array_equal(df["n"], tight["bounces"])
    # the analytic solution: rebound speeds e^k v1 until one is below v_min (11 bounces here)
    v1 = math.sqrt(2 * G * H0)
    n_bounces = next(k for k in range(1, 100) if E**k * v1 < V_MIN)
    impacts = bounce_times(n_bounces)
    assert df["n"].iloc[-1] == n_bounces == 11
    near = np.min(np.abs(t[:, None] - impacts[None, :]), axis=1) < 1e-9
    np.testing.assert_array_equal(df["n"].to_numpy()[~near], np.searchsorted(impacts, t[~near], side="right"))
    np.testing.assert_allclose(df["h"], ballistic_height(t, impacts), atol=1e-7)
    assert (df["h"] >= -1e-9).all()  # never below the floor at a communication point


@pytest.mark.parametrize("fmi", [2, 3])
def test_terminate_simulation_ends_the_run_terminated_with_its_rows(tmp_path, fmi):
    """max_bounces = 3: the model asks to terminate at the 3rd impact; the rows up to then are kept."""
    fmu = testfmus.bounce_fmu(fmi)
    t3 = bounce_times(3)[-1]
    res = run_scenario(scenario(tmp_path, fmu, {"h": "p.h", "n": "p.bounces"}, 3.0, {"max_bounces": 3}))
    assert res.status == "terminated", res.message
    said = re.search(r"requested terminateSimulation at t = (\S+) s", res.message)
    assert said and float(said.group(1)) == pytest.approx(t3, abs=1e-6)  # the impact, found by CVode
    doc = json.loads((tmp_path / "run.json").read_text())
    assert doc["status"] == "terminated" and doc["steps"] == res.steps == math.floor(t3 / H)
    df = res.signals()  # readable, through the public reader
    t = df["time"].to_numpy()
    assert t[-1] == pytest.approx(math.floor(t3 / H) * H, abs=1e-12) and t[-1] <= t3
    assert df["n"].iloc[-1] == 2  # the 3rd impact is after the last communication point
    ref = reference(fmu, ["h", "bounces"], 3.0, {"max_bounces": 3})
    assert_cross_check(df, ref, {"h": "h", "n": "bounces"})  # fmpy stops at the same sample


#: the user's way, one FMU each: (id, FMU builder, parameters, outputs, stop, status)
CLI_CASES = [
    ("BouncingMass FMI 2 terminating", lambda: testfmus.bounce_fmu(2), {"max_bounces": 2}, ["h", "v"], 3.0,
     "terminated"),
    ("Staircase FMI 3", lambda: testfmus.staircase_fmu(3), {"T": 0.123}, ["y", "area"], 2.0, "ok"),
    ("Quantizer FMI 2", lambda: testfmus.quantizer_fmu(2), {}, ["x", "q"], 2.0, "ok"),
    ("Saturation FMI 3", lambda: testfmus.saturation_fmu(3), {"u": 5.0}, ["y", "x", "mode"], 1.0, "ok"),
]


@pytest.mark.process
@pytest.mark.parametrize("case", CLI_CASES, ids=lambda c: c[0])
def test_cosim_run_of_each_event_fmu_matches_fmpy(tmp_path, case):
    """`cosim run` (its child process) on a scenario file, read back with cosim.read_signals, against
    fmpy on the same grid.  A run the model terminated exits 0 with the reason on stdout."""
    _, build, params, outputs, stop, status = case
    fmu = build()
    par = ", ".join(f"{k} = {v!r}" for k, v in params.items())
    rec = "\n".join(f'{o} = "p.{o}"' for o in outputs)
    path = tmp_path / "one.toml"
    path.write_text(f'[run]\nname = "one"\nstop = {stop}\nstep = {H}\noutput = "{tmp_path / "out"}"\n'
                    f'[components.p]\nfmu = "{fmu}"\nparameters = {{ {par} }}\n[record]\n{rec}\n')
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(path), "--no-progress"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith(f"{status}: one")
    assert json.loads((tmp_path / "out" / "run.json").read_text())["status"] == status
    if status == "terminated":
        assert "requested terminateSimulation" in p.stdout
    df = cosim.read_signals(tmp_path / "out")
    assert_cross_check(df, reference(fmu, outputs, stop, params), {o: o for o in outputs})


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("period", [0.25, 0.123])  # events on the grid / inside the steps
def test_staircase_time_events(tmp_path, fmi, period):
    """Time events: y = floor(t / T) at every communication point; the area proves the integrator
    stopped at each event inside a step (integrating across it would smear the corner)."""
    fmu = testfmus.staircase_fmu(fmi)
    assert validate_fmu(str(fmu)) == []
    df = run(tmp_path, fmu, {"y": "p.y", "a": "p.area", "k": "p.k"}, 2.0, {"T": period})
    t = df["time"].to_numpy()
    k = np.floor(t / period + 1e-9)  # steps taken by t (an event at a communication point is handled)
    np.testing.assert_array_equal(df["y"].to_numpy(), k)
    np.testing.assert_array_equal(df["k"].to_numpy(), k)
    area = period * k * (k - 1) / 2 + k * (t - k * period)  # integral of the staircase
    np.testing.assert_allclose(df["a"].to_numpy(), area, rtol=0, atol=1e-9)
    ref = reference(fmu, ["y", "area", "k"], 2.0, {"T": period})
    assert_cross_check(df, ref, {"y": "y", "a": "area", "k": "k"})
    np.testing.assert_array_equal(df["y"].to_numpy(), ref["y"])  # discrete: the same values


@pytest.mark.parametrize("fmi", [2, 3])
def test_quantizer_step_events(tmp_path, fmi):
    """Step events: q is re-quantized when completedIntegratorStep finds |x - q| >= quantum."""
    fmu = testfmus.quantizer_fmu(fmi)
    assert validate_fmu(str(fmu)) == []
    df = run(tmp_path, fmu, {"x": "p.x", "q": "p.q", "n": "p.updates"}, 2.0)
    t, x, q = df["time"].to_numpy(), df["x"].to_numpy(), df["q"].to_numpy()
    np.testing.assert_allclose(x, np.sin(np.pi * t) / np.pi, rtol=0, atol=1e-8)  # x' = cos(pi t)
    # the rule replayed: the integrator's steps end at the communication points, so q follows x there
    qq, expected = 0.0, []
    for xi in x:
        if abs(xi - qq) >= 0.1:
            qq = 0.1 * round(xi / 0.1)
        expected.append(qq)
    np.testing.assert_array_equal(q, expected)
    assert np.all(np.abs(x - q) < 0.1) and df["n"].iloc[-1] >= 10
    ref = reference(fmu, ["x", "q", "updates"], 2.0)
    assert_cross_check(df, ref, {"x": "x", "q": "q"})


@pytest.mark.parametrize("fmi", [2, 3])
def test_inputs_that_flip_an_indicator_are_an_event_before_outputs_are_read(tmp_path, fmi):
    """Saturation (indicators u - u_max, u - u_min, its mode a discrete state): `set` events jump u
    across the limits at communication points.  Each jump is an event there, handled before y is
    read, as fmpy handles the same input table's discontinuities (its input events)."""
    fmu = testfmus.saturation_fmu(fmi)
    assert validate_fmu(str(fmu)) == []
    jumps = [(0.5, 2.0), (1.0, -3.0), (1.5, 0.3)]
    sc = Scenario.from_dict({
        "run": {"name": "sat", "stop": 2.0, "step": H, "output": str(tmp_path)},
        "components": {"p": {"fmu": str(fmu), "parameters": {"u": 0.5}}},
        "events": [{"time": t, "action": "set", "target": "p.u", "value": u} for t, u in jumps],
        "record": {"u": "p.u", "y": "p.y", "x": "p.x", "mode": "p.mode"},
    })
    res = run_scenario(sc)
    assert res.status == "ok", res.message
    df = res.signals()
    table = [(0.0, 0.5)]
    for t, u in jumps:
        table += [(t, table[-1][1]), (t, u)]
    table.append((2.0, table[-1][1]))
    signal = np.array(table, dtype=[("time", float), ("u", float)])
    ref = simulate_fmu(str(fmu), stop_time=2.0, output_interval=H, record_events=False, input=signal,
                       output=["u", "y", "x", "mode"])
    assert_cross_check(df, ref, {"y": "y", "x": "x", "mode": "mode"})
    np.testing.assert_array_equal(df["y"].to_numpy(), ref["y"])  # the jump samples too: post-event
    np.testing.assert_array_equal(df["mode"].to_numpy(), ref["mode"])
    t, u = df["time"].to_numpy(), df["u"].to_numpy()
    np.testing.assert_array_equal(df["y"].to_numpy(), np.clip(u, -1.0, 1.0))
    x = np.concatenate([[0.0], np.cumsum(np.clip(u, -1.0, 1.0)[:-1] * H)])  # y held over each step
    np.testing.assert_allclose(df["x"].to_numpy(), x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(df["x"].to_numpy(), ref["x"], rtol=0, atol=1e-9)


def test_a_connected_input_that_flips_an_indicator(tmp_path):
    """The Staircase's y (steps of 1 every 0.25 s) into the Saturation's u (u_max = 2.5): from the
    3rd step on the mode is +1 and y = 2.5, at every communication point (the plan's set is checked)."""
    sc = Scenario.from_dict({
        "run": {"name": "chain", "stop": 2.0, "step": H, "output": str(tmp_path)},
        "components": {"s": {"fmu": str(testfmus.staircase_fmu(3)), "parameters": {"T": 0.25}},
                       "p": {"fmu": str(testfmus.saturation_fmu(2)), "parameters": {"u_max": 2.5}}},
        "connections": [{"from": "s.y", "to": "p.u"}],
        "record": {"k": "s.y", "y": "p.y", "mode": "p.mode", "x": "p.x"},
    })
    res = run_scenario(sc)
    assert res.status == "ok", res.message
    df = res.signals()
    k = np.floor(df["time"].to_numpy() / 0.25 + 1e-9)
    np.testing.assert_array_equal(df["k"].to_numpy(), k)
    np.testing.assert_array_equal(df["y"].to_numpy(), np.minimum(k, 2.5))
    np.testing.assert_array_equal(df["mode"].to_numpy(), (k > 2.5).astype(int))
    x = np.concatenate([[0.0], np.cumsum(np.minimum(k, 2.5)[:-1] * H)])
    np.testing.assert_allclose(df["x"].to_numpy(), x, rtol=0, atol=1e-9)


def test_inspect_says_me_with_events_can_run():
    """`cosim inspect`'s closing verdict: an ME FMU with event indicators now runs."""
    for fmi in (2, 3):
        info = check_fmu_archive(testfmus.bounce_fmu(fmi))
        assert info.model_description.numberOfEventIndicators == 1
        assert capability(info) == ["Co-Simulation: no, the FMU does not offer it", "Model Exchange: yes"]


def _validate_cases():
    b2, b3 = testfmus.bounce_fmu(2), testfmus.bounce_fmu(3)
    s2, q3 = testfmus.staircase_fmu(2), testfmus.quantizer_fmu(3)
    return [
        ("bounce FMI 2", {"fmu": str(b2)}, H, {"h": "p.h"}, True),
        ("bounce FMI 3 terminating", {"fmu": str(b3), "parameters": {"max_bounces": 1}}, 0.1, {"h": "p.h"},
         True),
        ("bounce v_min < 0 refused by the FMU", {"fmu": str(b3), "parameters": {"v_min": -1.0}}, H,
         {"h": "p.h"}, False),
        ("staircase", {"fmu": str(s2), "parameters": {"T": 0.005}}, H, {"y": "p.y"}, True),
        ("staircase T = 0 refused by the FMU", {"fmu": str(s2), "parameters": {"T": 0.0}}, H, {"y": "p.y"},
         False),
        ("staircase T = 1e-14 chatters", {"fmu": str(s2), "parameters": {"T": 1e-14}}, H, {"y": "p.y"},
         False),
        ("quantizer", {"fmu": str(q3)}, H, {"q": "p.q", "n": "p.updates"}, True),
        ("saturation", {"fmu": str(testfmus.saturation_fmu(3)), "parameters": {"u": 5.0}}, H,
         {"y": "p.y", "m": "p.mode"}, True),
        ("saturation u_min above u_max refused by the FMU",
         {"fmu": str(testfmus.saturation_fmu(2)), "parameters": {"u_min": 2.0}}, H, {"y": "p.y"}, False),
    ]


@pytest.mark.parametrize("case", _validate_cases(), ids=lambda c: c[0])
def test_validate_ok_iff_the_first_step_passes(tmp_path, case):
    """`cosim validate` is ok iff the run gets past its first step (the probe test's own check)."""
    probe.test_validate_ok_iff_the_first_step_passes(tmp_path, case)


@pytest.mark.parametrize("engine", ["native", "python"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_co_simulation_terminate_simulation_is_terminated_too(tmp_path, engine, fmi):
    """StepSizes with stop_at = 0.5: the step 0.4 -> 0.5 returns terminateSimulation (FMI 3) or
    fmi2Discard with fmi2GetBooleanStatus(fmi2Terminated) true (FMI 2, as the Reference FMU Stair,
    issue 23).  Status terminated, as for ME (it was 'failed'), rows up to 0.4 s equal to fmpy's
    (which also samples the end of that last step)."""
    fmu = testfmus.steps_fmu(fmi)
    params = {"u": 2.0, "stop_at": 0.5}
    sc = Scenario.from_dict({
        "run": {"name": "cs", "stop": 1.0, "step": 0.1, "output": str(tmp_path), "engine": engine},
        "components": {"p": {"fmu": str(fmu), "parameters": params}},
        "record": {"y": "p.y", "steps": "p.steps"},
    })
    res = run_scenario(sc)
    assert res.status == "terminated", res.message
    assert res.message.startswith("component 'p' requested terminateSimulation in its step from t = 0.4 s")
    df = res.signals()
    ref = simulate_fmu(str(fmu), stop_time=1.0, step_size=0.1, output_interval=0.1, start_values=params,
                       output=["y", "steps"])
    assert ref["time"][-1] == pytest.approx(0.5)  # fmpy stopped there too
    np.testing.assert_array_equal(df["time"].to_numpy(), ref["time"][:-1])
    np.testing.assert_array_equal(df["steps"].to_numpy(), ref["steps"][:-1])
    np.testing.assert_allclose(df["y"].to_numpy(), ref["y"][:-1], rtol=1e-14, atol=0)


def test_time_events_late_in_a_long_run(tmp_path):
    """At t = 1e6 s a double's spacing is 1.2e-10 s: a time event one rounding off the grid must be
    taken at the communication point (with an absolute 1e-12 s tolerance CVode was asked to step
    across 1 ulp and failed, 'tout too close to t0')."""
    sc = Scenario.from_dict({
        "run": {"name": "late", "start": 1e6, "stop": 1e6 + 1.0, "step": H, "output": str(tmp_path)},
        "components": {"p": {"fmu": str(testfmus.staircase_fmu(2)), "parameters": {"T": 0.03}}},
        "record": {"y": "p.y"},
    })
    res = run_scenario(sc)
    assert res.status == "ok", res.message
    k = np.floor((res.signals()["time"].to_numpy() - 1e6) / 0.03 + 1e-6)
    np.testing.assert_array_equal(res.signals()["y"].to_numpy(), k)


def test_time_events_that_do_not_let_time_move_on_fail_the_run(tmp_path):
    """T = 1e-14 s: every time event is within rounding of the last one; after 100 of them at one
    time the run fails with a message instead of hanging."""
    res = run_scenario(scenario(tmp_path, testfmus.staircase_fmu(3), {"y": "p.y"}, 0.1, {"T": 1e-14}))
    assert res.status == "failed"
    assert res.message.startswith("component 'p' at t = 0 s: the Model-Exchange step (CVode, events) "
                                  "returned Error")
    assert "without time moving on (chattering?)" in res.message


def _me_instance(fmu: Path, fmi: int, logs: list):
    """One ME instance of our test FMU through fmpy, initialized (event mode), its errors in ``logs``."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Model, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
    from fmpy.fmi2 import defaultCallbacks as fmi2_defaults
    from fmpy.fmi3 import FMU3Model

    md = read_model_description(str(fmu))
    kw = {"unzipDirectory": extract(str(fmu)), "modelIdentifier": md.modelExchange.modelIdentifier,
          "instanceName": "misuse"}
    if fmi == 2:
        m = FMU2Model(guid=md.guid, **kw)
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: logs.append(msg.decode()))
        cb.allocateMemory, cb.freeMemory = fmi2_defaults.allocateMemory, fmi2_defaults.freeMemory
        m._keep_callbacks = cb
        m.instantiate(callbacks=cb)
        m.setupExperiment(startTime=0.0)
        m.enterInitializationMode()
    else:
        m = FMU3Model(guid=md.instantiationToken, **kw)
        m.instantiate(logMessage=lambda env, status, cat, msg: logs.append(msg.decode()))
        m.enterInitializationMode(startTime=0.0)
    m.exitInitializationMode()
    return m


@pytest.mark.parametrize("fmi", [2, 3])
def test_event_calls_out_of_place_are_errors_with_a_message(fmi):
    """The C core's event functions check the mode and the indicator count (misuse never crashes)."""
    from fmpy.fmi1 import FMICallException

    fmu = testfmus.bounce_fmu(fmi)
    logs: list[str] = []
    m = _me_instance(fmu, fmi, logs)
    update = m.newDiscreteStates if fmi == 2 else m.updateDiscreteStates
    assert not update()[0]  # in event mode: fine, nothing more to update
    m.enterContinuousTimeMode()
    with pytest.raises(FMICallException):
        update()
    assert any("DiscreteStates: not allowed in continuous-time mode" in s for s in logs), logs
    m.freeInstance()
    logs.clear()
    m = _me_instance(fmu, fmi, logs)
    z = (ctypes.c_double * 2)()
    with pytest.raises(FMICallException):
        m.getEventIndicators(z, 2)
    assert any("nz=2 but the model has 1 event indicators" in s for s in logs), logs
    m.freeInstance()
