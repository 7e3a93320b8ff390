"""The native run loop (issue 16): bit-identical to the Python plan, same failures, the engine switch.

Golden test: every shipped scenario whose components all have a native form runs once with
``[run] engine = "python"`` and once natively; ``signals.parquet`` must be equal bit for bit
(the paper's five runs on their time axis compressed tenfold, 4 s, the others over a short
stretch).  The crash and interrupt tests of tests/test_cosim_crash.py run on the native path too
(native is the default).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from cosim.engine.errors import UserError
from cosim.engine.model.scenario import Scenario, load_scenario
from cosim.engine.process.isolate import run_scenario_isolated
from cosim.engine.run import run_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
BAD = Path(__file__).resolve().parent / "bad_scenarios"

FULL = ("paper_fig3", "paper_fig4", "paper_fig5", "nonadaptive_known", "nominal_plant")
#: the paper runs' time axis is compressed by this factor (40 s -> 4 s, 40001 rows)
COMPRESS = 10.0
#: shipped scenarios that keep the Python engine, and why (run.json's engine_note must say so)
# two_axis_coupled is native since its block offers native_block(); paper_fig5_udp's controller is in
# another process (a UdpPeer block in Python; without its peer here the run fails on the first reply)
NOT_NATIVE: dict[str, str] = {"paper_fig5_udp": "UdpPeer has no native form"}
SHIPPED = sorted(p.stem for p in SCENARIOS.glob("*.toml") if not p.stem.startswith("sweep"))


def both(scenario: Scenario, tmp_path: Path, isolated: bool = False) -> tuple[pd.DataFrame, pd.DataFrame, list, str]:  # noqa: E501
    """Run with engine = python and = native; the frames, results, and why not native ('' if native).

    ``isolated``: in a child process (a pythonfmu FMU run in this process shadows pythonfmu's builder
    for the tests that build one later).

    An ``[identify]`` table runs in the Python-engine run only: the native run takes the model it
    wrote (``G0`` = that model.json, exactly what ``G0 = "identified"`` resolves to).  The
    identification experiment is its own scenario on the default engine, the same in both runs, and
    over a minute of simulated time of a Python FMU; what differs between the runs is the main loop.
    """
    frames, results, note, model = [], [], "", None
    for engine in ("python", "native"):
        d = scenario.to_dict()
        if model is not None:
            del d["identify"]
            for c in d["components"].values():
                if c.get("parameters", {}).get("G0") == "identified":
                    c["parameters"]["G0"] = model
        s = Scenario.from_dict(d, source=scenario.source)
        s.data["run"]["engine"] = engine
        res = (run_scenario_isolated if isolated else run_scenario)(s, tmp_path / engine)
        doc = json.loads((tmp_path / engine / "run.json").read_text())
        if "identify" in d:
            model = doc["identified_model"]
        if engine == "native" and doc["engine"] != "native":
            note = doc["engine_note"]
        else:
            assert doc["engine"] == engine
        results.append(res)
        frames.append(pd.read_parquet(tmp_path / engine / "signals.parquet"))
    return frames[0], frames[1], results, note


def compress(d: dict, factor: float) -> None:
    """Every time of a paper scenario divided by ``factor``: stop, the controller's t_on, the events
    (the freeze of Fig. 4) and the new sinusoids' t_on_i.

    The engines' comparison then still covers every phase the 40 s run has (open loop, the
    adaptation switched on, the freeze event, the disturbance change and the adaptation after it),
    the chunk loop's growing chunks and two full recorder batches (16384 rows) plus a tail; the
    control law itself is one C function both engines call (``controller/c/adaptive_law.c``).
    """
    assert d["run"]["start"] == 0.0
    d["run"]["stop"] /= factor
    for c in d["components"].values():
        par = c.get("parameters", {})
        for key in [k for k in par if k == "t_on" or k.startswith("t_on_")]:
            par[key] /= factor
    for ev in d.get("events", []):
        ev["time"] /= factor


def test_compress_moves_every_phase_of_the_paper_runs():
    """The compressed Fig. 4 run keeps its phases in order inside its shorter time axis."""
    d = load_scenario(SCENARIOS / "paper_fig4.toml").data
    compress(d, COMPRESS)
    assert d["run"]["stop"] == 4.0 and d["components"]["ctrl"]["parameters"]["t_on"] == 0.5
    assert [ev["time"] for ev in d["events"]] == [1.5]
    assert {d["components"]["dist"]["parameters"][f"t_on_{i}"] for i in (5, 6, 7)} == {2.0}
    assert round(d["run"]["stop"] / d["run"]["step"]) + 1 > 2 * 16384  # two full recorder batches


@pytest.fixture(scope="module")
def vendor_fmu_built() -> None:
    """The thirdparty_* scenarios reference the pythonfmu vendor plant: build it (cached) in a fresh
    process, so a fresh checkout does not depend on another test having built it first."""
    code = (f"import sys; sys.path.insert(0, {str(SCENARIOS / 'thirdparty')!r}); "
            "from build import build_vendor_fmu; build_vendor_fmu()")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


@pytest.mark.process
@pytest.mark.parametrize("name", SHIPPED)
def test_native_equals_python_bit_for_bit(name, tmp_path, request):
    if name.startswith("thirdparty"):
        request.getfixturevalue("vendor_fmu_built")
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    if name in FULL:
        compress(scenario.data, COMPRESS)
    else:
        scenario.data["run"]["stop"] = min(scenario.data["run"]["stop"], scenario.data["run"]["start"] + 0.5)
    a, b, (ra, rb), why = both(scenario, tmp_path, isolated=name.startswith("thirdparty"))
    if name in NOT_NATIVE:
        assert why and NOT_NATIVE[name] in why, f"{name}: expected {NOT_NATIVE[name]!r}, got {why!r}"
        pytest.skip(f"no native form: {why}")
    assert not why, f"{name} should run natively: {why}"
    if "identify" in scenario.data:  # identified once, in the Python run; the native run reused its model
        assert (tmp_path / "python" / "identify" / "model.json").is_file()
        assert not (tmp_path / "native" / "identify").exists()
    assert ra.status == rb.status == "ok", (ra.message, rb.message)
    assert ra.steps == rb.steps
    assert len(a) == int(round((scenario.run["stop"] - scenario.run["start"]) / scenario.run["step"])) + 1
    assert a.equals(b)   # same columns, same bits (NaN where NaN)
    if name in FULL and "theta_norm" in a:  # the compressed run reaches every phase: adapting, frozen
        ctrl = scenario.components["ctrl"]["parameters"]
        t, th = a["time"].to_numpy(), a["theta_norm"].to_numpy()
        assert (th[t < ctrl["t_on"]] == 0.0).all() and th[-1] > 0.0
        for ev in scenario.data.get("events", []):
            assert ev["action"] == "freeze" and len(set(th[t >= ev["time"] + scenario.run["step"]])) == 1


@pytest.fixture(scope="module")
def faulty(tmp_path_factory) -> Path:
    """The failing pythonfmu plant, built in a fresh process: once a pythonfmu FMU has run in this
    process (thirdparty_plant), its extracted copy of pythonfmu shadows the builder's."""
    d = tmp_path_factory.mktemp("faulty")
    code = (f"import sys; sys.path.insert(0, {str(ROOT / 'scenarios' / 'thirdparty')!r}); "
            f"from build import build_pythonfmu; from pathlib import Path; "
            f"build_pythonfmu(Path({str(BAD / 'faulty_plant.py')!r}), Path({str(d)!r}), 'faulty')")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)
    return d / "faulty.fmu"


@pytest.mark.process
@pytest.mark.parametrize("mode", [1, 2])  # an error status, a NaN output
def test_failures_have_the_same_message_and_rows(mode, faulty, tmp_path):
    d = {
        "run": {"stop": 0.05, "step": 1e-3},
        "components": {"src": {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 30.0}},
                       "plant": {"fmu": str(faulty), "parameters": {"mode": mode, "fail_at": 0.02}}},
        "connections": [{"from": "src.d", "to": "plant.u"}],
        "record": {"y": "plant.y", "d": "src.d"},
    }
    a, b, (ra, rb), why = both(Scenario.from_dict(d), tmp_path, isolated=True)
    assert not why and ra.status == rb.status == "failed"
    assert ra.message == rb.message and "component 'plant' at t = 0.02" in ra.message
    assert ra.steps == rb.steps and a.equals(b)


def test_engine_key_is_checked(tmp_path):
    d = json.loads(json.dumps(load_scenario(SCENARIOS / "paper_fig5.toml").to_dict()))
    d["run"]["engine"] = "fast"
    with pytest.raises(UserError, match="'engine'"):
        Scenario.from_dict(d)


def test_a_python_block_runs_in_python_and_run_json_says_why(tmp_path):
    d = {
        "run": {"stop": 0.01, "step": 1e-3, "engine": "native"},
        "components": {"src": {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 30.0}},
                       "blk": {"block": "test_native_loop:Twice"}},
        "connections": [{"from": "src.d", "to": "blk.in"}],
        "record": {"y": "blk.out"},
    }
    res = run_scenario(Scenario.from_dict(d), tmp_path / "x")
    doc = json.loads((tmp_path / "x" / "run.json").read_text())
    assert res.status == "ok" and doc["engine"] == "python"
    assert "native" in doc["engine_note"] and "Twice" in doc["engine_note"]
    assert sorted(p.name for p in (tmp_path / "x").iterdir()) == ["run.json", "signals.parquet"]


class Twice:
    """A Python user block (no native form)."""

    inputs = ("in",)
    outputs = ("out",)
    feedthrough = {"out": ("in",)}

    def output(self, t, u):
        return (2.0 * u[0],)

    def update(self, t, u):
        return None
