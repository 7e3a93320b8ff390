"""The native run loop (issue 16): bit-identical to the Python plan, same failures, the engine switch.

Golden test: every shipped scenario whose components all have a native form runs once with
``[run] engine = "python"`` and once natively; ``signals.parquet`` must be equal bit for bit
(the paper's five runs over their full 40 s, the others over a short stretch).  The crash and
interrupt tests of tests/test_cosim_crash.py run on the native path too (native is the default).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd
import pytest

from cosim.engine.errors import UserError
from cosim.engine.native_loop import NativePlan, NotNative
from cosim.engine.recorder import Recorder
from cosim.engine.run import run_scenario
from cosim.engine.scenario import Scenario, load_scenario
from cosim.engine.system import build_system

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
BAD = Path(__file__).resolve().parent / "bad_scenarios"
sys.path.insert(0, str(ROOT / "scenarios" / "thirdparty"))
from build import build_pythonfmu  # noqa: E402

FULL = ("paper_fig3", "paper_fig4", "paper_fig5", "nonadaptive_known", "nominal_plant")
SHIPPED = sorted(p.stem for p in SCENARIOS.glob("*.toml") if not p.stem.startswith("sweep"))


def native_form(scenario: Scenario, tmp_path: Path) -> str:
    """'' if the scenario runs natively, else why not."""
    system = build_system(scenario, {})
    rec = Recorder(tmp_path / "probe" / "signals.parquet", list(scenario.data["record"]))
    try:
        NativePlan(system, rec)
        return ""
    except NotNative as exc:
        return str(exc)
    finally:
        rec.close()
        system.free()


def both(scenario: Scenario, tmp_path: Path) -> tuple[pd.DataFrame, pd.DataFrame, list]:
    frames, results = [], []
    for engine in ("python", "native"):
        s = Scenario.from_dict(scenario.to_dict(), source=scenario.source)
        s.data["run"]["engine"] = engine
        res = run_scenario(s, tmp_path / engine)
        doc = json.loads((tmp_path / engine / "run.json").read_text())
        assert doc["engine"] == engine
        results.append(res)
        frames.append(pd.read_parquet(tmp_path / engine / "signals.parquet"))
    return frames[0], frames[1], results


@pytest.mark.parametrize("name", SHIPPED)
def test_native_equals_python_bit_for_bit(name, tmp_path):
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    (tmp_path / "probe").mkdir()
    why = native_form(scenario, tmp_path)
    if why:
        assert name.startswith("two_axis"), f"{name} should run natively: {why}"
        pytest.skip(f"no native form: {why}")
    if name not in FULL:
        scenario.data["run"]["stop"] = min(scenario.data["run"]["stop"], scenario.data["run"]["start"] + 0.5)
    a, b, (ra, rb) = both(scenario, tmp_path)
    assert ra.status == rb.status == "ok", (ra.message, rb.message)
    assert ra.steps == rb.steps
    assert len(a) == int(round((scenario.run["stop"] - scenario.run["start"]) / scenario.run["step"])) + 1
    assert a.equals(b)   # same columns, same bits (NaN where NaN)


@pytest.fixture(scope="module")
def faulty(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("faulty")
    build_pythonfmu(BAD / "faulty_plant.py", d, "faulty")
    return d / "faulty.fmu"


@pytest.mark.parametrize("mode", [1, 2])  # an error status, a NaN output
def test_failures_have_the_same_message_and_rows(mode, faulty, tmp_path):
    d = {
        "run": {"stop": 0.05, "step": 1e-3},
        "components": {"src": {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 30.0}},
                       "plant": {"fmu": str(faulty), "parameters": {"mode": mode, "fail_at": 0.02}}},
        "connections": [{"from": "src.d", "to": "plant.u"}],
        "record": {"y": "plant.y", "d": "src.d"},
    }
    a, b, (ra, rb) = both(Scenario.from_dict(d), tmp_path)
    assert ra.status == rb.status == "failed"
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
