"""Single FMUs through the cosim master against independent references.

- each of our FMUs reproduces ``fmpy.simulate_fmu`` with the same inputs to 1e-12;
- the Model-Exchange builds (integrated by the master with CVode) match their
  Co-Simulation twins within 1e-6;
- the FMI 3.0 builds give results identical to the FMI 2.0 builds.
"""

from __future__ import annotations

import fmpy
import numpy as np
import pandas as pd
import pytest

from cosim import fmus
from cosim.engine.model.scenario import Scenario
from cosim.engine.run import run_scenario

H = 1e-4
STOP = 0.1
DIST = {
    "a_1": 1.0,
    "omega_1": 37.3,
    "phi_1": 0.3,
    "a_2": 0.4,
    "omega_2": 303.5,
    "drift_2": 2.0,
    "a_3": 0.7,
    "omega_3": 111.9,
    "t_on_3": 0.03,
    "t_off_3": 0.07,
    "v0": 0.05,
    "noise_period": 3e-4,
    "seed": 7,
}


def source_values(n: int, seed: int, hold: int) -> np.ndarray:
    """The piecewise-constant test input: a new random value every ``hold`` steps."""
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-1.0, 1.0, n // hold + 1), hold)[: n + 1]


class TableSource:
    """A user block (the documented protocol): output ``out`` = source_values(...)[k] at t_k."""

    inputs = ()
    outputs = ("out",)

    def __init__(self, h: float, n: int, seed: int = 0, hold: int = 2) -> None:
        self.h = h
        self.values = source_values(n, seed, hold)

    def output(self, t, u):
        return (float(self.values[int(round(t / self.h))]),)

    def update(self, t, u):
        return None


def plant_scenario(name: str, out, version: int = 2, kind: str = "cs", stop: float = STOP) -> Scenario:
    n = int(round(stop / H))
    return Scenario.from_dict(
        {
            "run": {"name": f"{name}_{kind}{version}", "stop": stop, "step": H, "output": str(out)},
            "components": {
                "src": {"block": "test_cosim_fmus:TableSource", "parameters": {"n": n, "seed": 3}},
                "plant": {"fmu": name, "fmi_version": version, "kind": kind},
            },
            "connections": [{"from": "src.out", "to": "plant.u"}],
            "record": {"u": "src.out", "y": "plant.y"},
        }
    )


def dist_scenario(out, version: int = 2) -> Scenario:
    return Scenario.from_dict(
        {
            "run": {"name": f"dist{version}", "stop": STOP, "step": H, "output": str(out)},
            "components": {"dist": {"fmu": "Disturbance", "fmi_version": version, "parameters": DIST}},
            "record": {"d": "dist.d", "ds": "dist.ds", "v": "dist.v"},
        }
    )


def signals(res) -> pd.DataFrame:
    assert res.status == "ok", res.message
    return pd.read_parquet(res.out_dir / "signals.parquet")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Every run of this module, once: plants (CS 2/3, ME 2/3) and the disturbance (2/3)."""
    base = tmp_path_factory.mktemp("cosim_fmus")
    out = {}
    for name in ("NominalPlant3", "BeamPlant19"):
        for version in (2, 3):
            out[(name, "cs", version)] = signals(
                run_scenario(plant_scenario(name, base / f"{name}cs{version}", version))
            )
            # ME is integrated by CVode at every step: a shorter run keeps the suite fast
            out[(name, "me", version)] = signals(
                run_scenario(plant_scenario(name, base / f"{name}me{version}", version, "me", stop=0.02))
            )
    for version in (2, 3):
        out[("Disturbance", "cs", version)] = signals(
            run_scenario(dist_scenario(base / f"dist{version}", version))
        )
    return out


@pytest.mark.parametrize("name", ["NominalPlant3", "BeamPlant19"])
def test_plant_matches_simulate_fmu(runs, name):
    ours = runs[(name, "cs", 2)]
    n = len(ours) - 1
    u = source_values(n, 3, 2)
    t = np.arange(n + 1) * H
    # a zero-order-hold input for fmpy: each switch is a repeated time stamp (value before, value after)
    rows = [(0.0, u[0])]
    for k in range(1, n + 1):
        if u[k] != u[k - 1]:
            rows += [(t[k], u[k - 1]), (t[k], u[k])]
    signal = np.array(rows, dtype=[("time", np.float64), ("u", np.float64)])
    ref = fmpy.simulate_fmu(
        str(fmus.fmu_path(name)), stop_time=STOP, step_size=H, output_interval=H, input=signal, output=["y"]
    )
    assert len(ref) == len(ours)
    np.testing.assert_array_equal(ours.time.values, ref["time"])
    np.testing.assert_array_equal(ours.u.values, u)
    # fmpy samples y after doStep, *before* applying the next input; the master samples after it
    # (y = C x + D u(t_k)).  At the points where u did not switch both see the same input.
    same = np.r_[True, u[1:] == u[:-1]]
    assert same.sum() > n // 3
    err = np.abs(ours.y.values[same] - ref["y"][same])
    assert err.max() <= 1e-12 * max(1.0, np.abs(ref["y"]).max()), err.max()
    assert np.abs(ref["y"]).max() > 1e-4  # the plant was really excited


def test_disturbance_matches_simulate_fmu(runs):
    ours = runs[("Disturbance", "cs", 2)]
    ref = fmpy.simulate_fmu(
        str(fmus.fmu_path("Disturbance")),
        stop_time=STOP,
        step_size=H,
        output_interval=H,
        start_values=DIST,
        output=["d", "ds", "v"],
    )
    np.testing.assert_array_equal(ours.time.values, ref["time"])
    for col in ("d", "ds", "v"):
        assert np.abs(ours[col].values - ref[col]).max() <= 1e-12, col
    assert np.abs(ours.v).max() > 0.01 and np.abs(ours.ds).max() > 0.5


@pytest.mark.parametrize("name", ["NominalPlant3", "BeamPlant19"])
@pytest.mark.parametrize("version", [2, 3])
def test_model_exchange_matches_cosimulation(runs, name, version):
    me = runs[(name, "me", version)]
    cs = runs[(name, "cs", 2)].iloc[: len(me)]
    np.testing.assert_array_equal(me.time.values, cs.time.values)
    assert np.abs(cs.y).max() > 1e-4
    assert np.abs(me.y.values - cs.y.values).max() <= 1e-6


@pytest.mark.parametrize("name", ["NominalPlant3", "BeamPlant19", "Disturbance"])
def test_fmi3_identical_to_fmi2(runs, name):
    a, b = runs[(name, "cs", 2)], runs[(name, "cs", 3)]
    assert list(a.columns) == list(b.columns)
    for col in a.columns:
        np.testing.assert_array_equal(a[col].values, b[col].values, err_msg=col)


def test_step_plan_allocates_nothing_per_step(tmp_path):
    """The compiled loop (2 FMUs, checks, recording) runs 20,000 steps within a few hundred bytes."""
    import tracemalloc

    from cosim.engine.model.system import build_system
    from cosim.engine.output.recorder import Recorder
    from cosim.engine.step.plan import Plan

    sc = Scenario.from_dict(
        {
            "run": {"stop": 10.0, "step": H, "output": str(tmp_path)},
            "components": {
                "plant": {"fmu": "BeamPlant19"},
                "dist": {"fmu": "Disturbance", "parameters": DIST},
            },
            "connections": [{"from": "dist.d", "to": "plant.u"}],
            "record": {"y": "plant.y", "d": "dist.d"},
        }
    )
    system = build_system(sc)
    rec = Recorder(tmp_path / "signals.parquet", ["y", "d"], capacity=30000)
    try:
        for c in system.fmus().values():
            c.instantiate(0.0, 10.0)
        plan = Plan(system, rec)
        plan.bind()
        plan.run_steps(0, 1000, 0)
        tracemalloc.start()
        rows = plan.run_steps(1000, 21000, 0)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        assert rows == 20000
        assert peak < 4096, peak
        assert rec.view[1, :rows].std() > 0  # real values were recorded
    finally:
        rec.close()
        system.free()
