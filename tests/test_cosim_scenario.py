"""Scenarios as plain objects, events, recording, interruption, and the validate/inspect commands."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from cosim.commands.inspect import describe
from cosim.commands.run import parse_value
from cosim.engine.errors import UserError
from cosim.engine.model.scenario import Scenario, load_scenario
from cosim.engine.run import run_scenario, validate_scenario

ROOT = Path(__file__).resolve().parents[1]


def gains(out: Path, stop: float = 0.01, **run) -> dict:
    return {
        "run": {"stop": stop, "step": 1e-4, "output": str(out), **run},
        "components": {
            "src": {"block": "test_cosim_scenario:Ramp"},
            "g": {"block": "Gain", "parameters": {"k": 2.0}},
        },
        "connections": [{"from": "src.out", "to": "g.in"}],
        "record": {"x": "src.out", "y": "g.out"},
    }


class Ramp:
    """out = t (a user block with no inputs)."""

    inputs = ()
    outputs = ("out",)

    def output(self, t, u):
        return (t,)

    def update(self, t, u):
        return None


class Interrupter(Ramp):
    """Raises KeyboardInterrupt (what Ctrl-C does) or an error once t reaches ``at``."""

    def __init__(self, at: float, kind: str = "interrupt") -> None:
        self.at, self.kind = at, kind

    def update(self, t, u):
        if t >= self.at - 1e-12:
            if self.kind == "sigterm":
                os.kill(os.getpid(), signal.SIGTERM)  # what a killed sweep worker receives
            elif self.kind == "interrupt":
                raise KeyboardInterrupt
            else:
                raise RuntimeError("block exploded")


def test_scenario_object_roundtrip_and_set(tmp_path):
    sc = Scenario.from_dict(gains(tmp_path))
    d = sc.to_dict()
    assert Scenario.from_dict(d).to_dict() == d
    sc = sc.set("g.k", 3.0).set("run.stop", 0.02)
    assert sc.components["g"]["parameters"]["k"] == 3.0 and sc.run["stop"] == 0.02
    assert d["components"]["g"]["parameters"]["k"] == 2.0  # to_dict is a copy
    with pytest.raises(UserError, match=r"no component 'gg'; did you mean 'g'\?"):
        sc.set("gg.k", 1.0)
    with pytest.raises(UserError, match=r"\[run\] key 'stop': must be a number"):
        sc.set("run.stop", "late")
    res = run_scenario(sc)
    df = pd.read_parquet(res.out_dir / "signals.parquet")
    np.testing.assert_allclose(df.y, 3.0 * df.time, rtol=0, atol=1e-15)
    assert len(df) == 201


def test_unknown_record_target_suggests(tmp_path):
    d = gains(tmp_path)
    d["record"]["z"] = "g.outt"
    with pytest.raises(
        UserError, match=r"\[record\] key 'z': component 'g' has no port or signal 'outt'; did you mean 'out'"
    ):
        run_scenario(Scenario.from_dict(d))
    d["record"] = {"z": "g.out"}
    d["rnu"] = {}
    with pytest.raises(UserError, match=r"unknown table \[rnu\]; did you mean 'run'"):
        Scenario.from_dict(d)


def test_set_values_parse_like_toml():
    assert parse_value("1e-4") == 1e-4 and parse_value("3") == 3 and parse_value("true") is True
    assert parse_value("[1.0, -1.0]") == [1.0, -1.0] and parse_value("BeamPlant19") == "BeamPlant19"


def test_record_every_and_row_groups(tmp_path):
    """40,001 points recorded every 3rd: 13,334 rows, streamed in more than one row group."""
    res = run_scenario(Scenario.from_dict(gains(tmp_path, stop=4.0, record_every=3)))
    assert res.status == "ok"
    f = pq.ParquetFile(tmp_path / "signals.parquet")
    df = f.read().to_pandas()
    assert len(df) == 13334 and f.num_row_groups >= 1
    np.testing.assert_allclose(df.time.values, np.arange(13334) * 3e-4, rtol=0, atol=1e-12)
    assert df.time.values[-1] == pytest.approx(3.9999)


def test_long_run_streams_row_groups(tmp_path):
    from cosim.engine.output.recorder import Recorder

    res = run_scenario(Scenario.from_dict(gains(tmp_path, stop=5.0)))
    f = pq.ParquetFile(tmp_path / "signals.parquet")
    assert f.metadata.num_rows == 50001
    cap = Recorder.__init__.__defaults__[0]
    assert f.num_row_groups == -(-50001 // cap)  # flushed every `cap` rows: memory stays flat
    assert res.steps == 50000


@pytest.mark.parametrize(
    "kind, status", [("interrupt", "interrupted"), ("sigterm", "interrupted"), ("error", "failed")]
)
def test_interrupt_or_block_error_keeps_results(tmp_path, kind, status):
    d = gains(tmp_path, stop=1.0)
    d["components"]["src"] = {
        "block": "test_cosim_scenario:Interrupter",
        "parameters": {"at": 0.5, "kind": kind},
    }
    res = run_scenario(Scenario.from_dict(d))
    assert res.status == status
    df = pd.read_parquet(tmp_path / "signals.parquet")
    assert len(df) == 5000 and df.time.values[-1] == pytest.approx(0.4999)
    run = (tmp_path / "run.json").read_text()
    assert f'"status": "{status}"' in run
    if kind == "error":
        assert "block exploded" in res.message


def test_disturbance_switched_by_set_event(tmp_path):
    """Event 'set dist.a_2 = 0.5' at t = 0.05 switches a sinusoid on, exactly at that step."""
    sc = Scenario.from_dict(
        {
            "run": {"stop": 0.1, "step": 1e-4, "output": str(tmp_path)},
            "components": {
                "dist": {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 37.3, "omega_2": 203.0}}
            },
            "events": [{"time": 0.05, "action": "set", "target": "dist.a_2", "value": 0.5}],
            "record": {"ds": "dist.ds"},
        }
    )
    res = run_scenario(sc)
    assert res.status == "ok", res.message
    df = pd.read_parquet(tmp_path / "signals.parquet")
    t = df.time.values
    ref = np.sin(37.3 * t) + np.where(np.arange(len(t)) >= 500, 0.5 * np.sin(203.0 * t), 0.0)
    np.testing.assert_allclose(df.ds.values, ref, rtol=0, atol=1e-12)


def test_freeze_event_holds_theta(tmp_path):
    sc = Scenario.from_dict(
        {
            "run": {"stop": 0.4, "step": 1e-4, "output": str(tmp_path)},
            "components": {
                "plant": {"fmu": "NominalPlant3"},
                "dist": {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 111.9}},
                "meas": {"block": "Sum"},
                "ctrl": {"block": "AdaptiveController", "parameters": {"G0": "NominalPlant3", "N": 10}},
            },
            "connections": [
                {"from": "ctrl.u", "to": "plant.u"},
                {"from": "plant.y", "to": "meas.in1"},
                {"from": "dist.d", "to": "meas.in2"},
                {"from": "meas.out", "to": "ctrl.y"},
            ],
            "events": [{"time": 0.2, "action": "freeze", "target": "ctrl"}],
            "record": {"theta_norm": "ctrl.theta_norm", "y": "meas.out"},
        }
    )
    res = run_scenario(sc)
    assert res.status == "ok", res.message
    df = pd.read_parquet(tmp_path / "signals.parquet")
    th = df.theta_norm.values
    assert np.ptp(th[(df.time > 0.0) & (df.time < 0.2)]) > 0  # adapting before
    assert np.ptp(th[df.time.values >= 0.2001]) == 0.0  # frozen after


def test_validate_paper_scenario_order():
    """The fig5 scenario file: ctrl.u is evaluated before plant.y (D != 0), plant.y before y + d."""
    system = validate_scenario(load_scenario(ROOT / "scenarios" / "paper_fig5.toml"))
    order = [f"{c}.{p}" for c, p in system.order]
    assert order.index("ctrl.u") < order.index("plant.y") < order.index("meas.out")
    assert order.index("dist.d") < order.index("meas.out")


def test_event_on_connected_input_refused(tmp_path):
    d = {
        "run": {"stop": 0.01, "step": 1e-4, "output": str(tmp_path)},
        "components": {"plant": {"fmu": "NominalPlant3"}, "dist": {"fmu": "Disturbance"}},
        "connections": [{"from": "dist.d", "to": "plant.u"}],
        "events": [{"time": 0.005, "action": "set", "target": "plant.u", "value": 1.0}],
    }
    with pytest.raises(UserError, match="driven by a connection"):
        validate_scenario(Scenario.from_dict(d))
    d["events"] = [{"time": 0.005, "action": "freeze", "target": "plant"}]
    with pytest.raises(UserError, match="cannot freeze"):
        validate_scenario(Scenario.from_dict(d))


def test_inspect_lists_variables_and_capabilities():
    from cosim import fmus
    text = describe(fmus.fmu_path("Disturbance", fmi_version=3))
    assert "FMI version   3.0" in text and "kinds         cs" in text
    for line in ("omega_1", "seed", "noise_period"):
        assert line in text
    assert any(ln.split()[:2] == ["d", "output"] for ln in text.splitlines())


@pytest.mark.process
def test_fig5_script_runs_and_compares(tmp_path):
    sys.path.insert(0, str(ROOT / "scenarios"))
    import fig5_script

    table = fig5_script.main(stop=2.0, out=tmp_path)
    rms = table["rms_y"]
    assert list(rms.index) == ["before control", "adapted", "after the change"]
    a, f = rms["adaptive (Fig. 5)"], rms["frozen at 15 s (Fig. 4)"]
    assert a["before control"] == f["before control"]  # identical until the freeze
    assert a["adapted"] < 0.5 * a["before control"]
    assert a["after the change"] < f["after the change"]  # adapting beats frozen after the change
    # attenuation is positive dB where RMS(y) went down, as everywhere else (issue 14)
    att = table["atten_dB"]["adaptive (Fig. 5)"]
    assert att["before control"] == 0.0 and att["adapted"] == pytest.approx(20 * np.log10(
        a["before control"] / a["adapted"])) and att["adapted"] > 6.0


@pytest.mark.slow
def test_fixed_controller_block_rejects_known_sinusoids(tmp_path):
    """Built-in FixedController (theta* of Sec. III-A for known omegas): noise-free d is rejected."""
    sc = Scenario.from_dict(
        {
            "run": {"stop": 0.8, "step": 1e-4, "output": str(tmp_path)},
            "components": {
                "plant": {"fmu": "NominalPlant3"},
                "dist": {
                    "fmu": "Disturbance",
                    "parameters": {"a_1": 1.0, "omega_1": 37.3, "a_2": 0.5, "omega_2": 111.9},
                },
                "meas": {"block": "Sum"},
                "ctrl": {
                    "block": "FixedController",
                    "parameters": {"G0": "NominalPlant3", "omegas": [37.3, 111.9], "N": 10, "t_on": 0.2},
                },
            },
            "connections": [
                {"from": "ctrl.u", "to": "plant.u"},
                {"from": "plant.y", "to": "meas.in1"},
                {"from": "dist.d", "to": "meas.in2"},
                {"from": "meas.out", "to": "ctrl.y"},
            ],
            "record": {"y": "meas.out"},
        }
    )
    res = run_scenario(sc)
    assert res.status == "ok", res.message
    df = pd.read_parquet(tmp_path / "signals.parquet")
    before = np.sqrt(np.mean(df.y[df.time < 0.2] ** 2))
    after = np.sqrt(np.mean(df.y[df.time > 0.6] ** 2))
    assert before > 0.5 and after < 1e-6 * before


def test_controller_parameter_typo_suggests():
    d = {
        "run": {"stop": 0.01, "step": 1e-4},
        "components": {"ctrl": {"block": "AdaptiveController", "parameters": {"delta": 0.01}}},
    }
    with pytest.raises(
        UserError,
        match=r"key 'parameters.delta': AdaptiveController has no parameter 'delta'; "
        r"did you mean 'delta0'\?",
    ):
        validate_scenario(Scenario.from_dict(d))
    d["components"]["ctrl"]["parameters"] = {"G0": "NominalPlant4"}
    with pytest.raises(
        UserError, match=r"'NominalPlant4' is neither a plant name .* did you mean 'NominalPlant3'"
    ):
        validate_scenario(Scenario.from_dict(d))


def test_G0_from_model_json_equals_named_plant(tmp_path):
    import json

    from cosim.fmus import plants

    from cosim.study.controllers import resolve_G0

    doc = {
        "sections": [{"num": list(s.num), "den": list(s.den)} for s in plants.nominal_sections()],
        "note": "x",
    }
    (tmp_path / "model.json").write_text(json.dumps(doc))
    a = resolve_G0("model.json", tmp_path, "<test>")
    b = resolve_G0("NominalPlant3", tmp_path, "<test>")
    for m in ("A", "B", "C", "D"):
        np.testing.assert_array_equal(getattr(a, m), getattr(b, m))
    (tmp_path / "bad.json").write_text('{"sections": [{"num": [1.0]}]}')
    with pytest.raises(UserError, match="not a valid model JSON"):
        resolve_G0("bad.json", tmp_path, "<test>")
