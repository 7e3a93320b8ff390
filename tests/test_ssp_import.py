"""SSP import: the hand-written SSP of ssp_handmade.py, imported and run through real FMUs.

Checked against independent computations: the disturbance against numpy's
sine with the SSV/SSM/prefix parameter values, the plant input against the
unit conversion and linear transformation done by hand, the plant output
against scipy's exact ZOH discretization of NominalPlant3.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import scipy.signal
import ssp_handmade as hand
from fmpy.ssp.ssd import read_ssd

from cosim.engine.model.scenario import Scenario, load_scenario
from cosim.engine.run import run_scenario
from cosim.engine.ssp import import_ssp

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("COSIM_CACHE", str(tmp_path / "cache"))


def test_handmade_ssp_is_valid_ssp(tmp_path):
    """The hand-written file follows the standard: fmpy validates it against the SSP 1.0 schemas."""
    ssd = read_ssd(str(hand.write_ssp(tmp_path / "hand.ssp")), validate=True)
    assert [e.name for e in ssd.system.elements] == ["dist", "sub"]


@pytest.mark.parametrize("form", ["archive", "folder"])
def test_import_flattens_binds_and_converts(tmp_path, form):
    path = (
        hand.write_ssp(tmp_path / "hand.ssp") if form == "archive" else hand.write_folder(tmp_path / "hand")
    )
    imp = import_ssp(path)
    assert list(imp.components) == ["dist", "sub.plant"]  # the nested system's name kept as a prefix
    # component SSV (a_1, omega_1 = 10), then the root system's bindings win: SSM freq 6 x 2 -> 12, phi_1
    assert imp.components["dist"]["parameters"] == {
        "a_1": hand.A1,
        "omega_1": hand.OMEGA1,
        "phi_1": hand.PHI1,
    }
    assert imp.components["sub.plant"]["kind"] == "cs"  # implementation="CoSimulation"
    assert imp.connections == [
        {"from": "dist.d", "to": "sub.plant.u", "factor": hand.FACTOR, "offset": hand.OFFSET}
    ]
    assert imp.run == {"start": 0.0, "stop": 0.5, "step": 1e-4}  # default experiment; step: the FMUs' default
    assert len(imp.unmatched) == 1 and "not_a_variable" in imp.unmatched[0] and "line 6" in imp.unmatched[0]
    if form == "folder":  # an unpacked folder is used in place, nothing is copied
        assert Path(imp.components["dist"]["fmu"]).is_relative_to(path.resolve())


def _zoh_response(u: np.ndarray, h: float) -> np.ndarray:
    from cosim.fmus.lti import state_space
    from cosim.fmus.plants import PLANTS

    A, B, C, D = state_space(PLANTS["NominalPlant3"]())
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((A, B.reshape(-1, 1), C.reshape(1, -1), [[D]]), h, "zoh")
    x = np.zeros(A.shape[0])
    y = np.empty_like(u)
    for k, uk in enumerate(u):
        y[k] = Cd[0] @ x + float(np.asarray(Dd).ravel()[0]) * uk
        x = Ad @ x + Bd[:, 0] * uk
    return y


def test_scenario_imports_ssp_and_adds_blocks(tmp_path):
    """[system] ssp = ... in a TOML: the imported components by their SSD names, plus a TOML block."""
    hand.write_ssp(tmp_path / "hand.ssp")
    toml = tmp_path / "with_gain.toml"
    toml.write_text(
        '[system]\nssp = "hand.ssp"\n\n'
        '[components.g]\nblock = "Gain"\nparameters = { k = -3.0 }\n\n'
        '[[connections]]\nfrom = "sub.plant.y"\nto = "g.in"\n\n'
        '[record]\nd = "dist.d"\nu = "sub.plant.u"\ny = "sub.plant.y"\ng = "g.out"\n'
    )
    scen = load_scenario(toml)
    assert scen.run["stop"] == 0.5 and scen.run["step"] == 1e-4  # from the SSP
    res = run_scenario(scen, out_dir=tmp_path / "run")
    assert res.status == "ok", res.message
    df = pd.read_parquet(tmp_path / "run" / "signals.parquet")
    t = df["time"].to_numpy()
    np.testing.assert_allclose(df["d"], hand.A1 * np.sin(hand.OMEGA1 * t + hand.PHI1), rtol=0, atol=1e-13)
    np.testing.assert_array_equal(df["u"], hand.FACTOR * df["d"].to_numpy() + hand.OFFSET)
    y_ref = _zoh_response(df["u"].to_numpy(), 1e-4)
    np.testing.assert_allclose(df["y"], y_ref, rtol=1e-9, atol=1e-12 * np.abs(y_ref).max())
    np.testing.assert_array_equal(df["g"], -3.0 * df["y"].to_numpy())


def test_set_reaches_nested_component_and_ssv_override(tmp_path):
    """--set on a dotted component name, and a scenario SSV file applied after the SSD's bindings."""
    hand.write_ssp(tmp_path / "hand.ssp")
    (tmp_path / "mine.ssv").write_text(
        f'<ssv:ParameterSet xmlns:ssv="{hand.SSV}" version="1.0" name="mine"><ssv:Parameters>'
        '<ssv:Parameter name="dist.a_1"><ssv:Real value="5.0"/></ssv:Parameter>'
        "</ssv:Parameters></ssv:ParameterSet>"
    )
    scen = Scenario({"system": {"ssp": "hand.ssp", "ssv": ["mine.ssv"]}}, str(tmp_path / "x.toml"), tmp_path)
    assert scen.components["dist"]["parameters"]["a_1"] == 5.0
    scen = scen.set("dist.omega_1", 3.0).set("run.stop", 0.25)
    assert scen.components["dist"]["parameters"]["omega_1"] == 3.0
    assert list(scen.components) == ["dist", "sub.plant"]  # re-validation did not import again
    with pytest.raises(Exception, match="no component 'sub'"):
        scen.set("sub.x", 1.0)


@pytest.mark.process
def test_cosim_run_ssp_alone(tmp_path):
    """``cosim run hand.ssp``: a real CLI process runs the system with its default experiment."""
    ssp = hand.write_ssp(tmp_path / "hand.ssp")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COSIM_CACHE": str(tmp_path / "cache")}
    p = subprocess.run(
        [sys.executable, "-m", "cosim.cli", "run", str(ssp), "--out", str(tmp_path / "r"), "--no-progress"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    df = pd.read_parquet(tmp_path / "r" / "signals.parquet")
    assert list(df.columns) == ["time", "dist.d", "sub.plant.y"]  # every output connector, by its SSD name
    assert len(df) == 5001 and df["time"].iloc[-1] == 0.5


def test_fmpy_runs_the_nested_system_without_units_or_transformation(tmp_path):
    """fmpy's simulate_ssp traces the nested system's connectors, but applies neither the mrad -> rad
    conversion nor the linear transformation (README SSP table): its plant input is d itself, where
    ours is 0.002 d + 0.5 (test_scenario_imports_ssp_and_adds_blocks)."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet

    ssp = hand.write_ssp(tmp_path / "hand.ssp")
    pset = ParameterSet(
        parameters=[
            Parameter(name="dist.a_1", type="Real", value="2.0"),
            Parameter(name="dist.omega_1", type="Real", value="12.0"),
        ]
    )
    r = simulate_ssp(str(ssp), stop_time=0.01, step_size=1e-3, parameter_set=pset)
    assert np.abs(r["dist.d"]).max() > 0.1
    np.testing.assert_array_equal(r["sub.plant.u"], r["dist.d"])


def test_variant_selects_another_ssd(tmp_path):
    """SSP chapter 3: extra SSDs at the root are variants, chosen by file name or by their name attribute."""
    var_b = hand.SSD_TEXT.replace('name="handmade"', 'name="slow"').replace(
        'factor="2.0" offset="0.5"', 'factor="4.0" offset="0.0"'
    )
    ssp = hand.write_ssp(tmp_path / "v.ssp", extra={"VarB.ssd": var_b.encode()})
    assert import_ssp(ssp).connections[0]["factor"] == hand.FACTOR
    for choice in ("VarB", "VarB.ssd", "slow"):
        imp = import_ssp(ssp, variant=choice)
        assert imp.variant == "VarB.ssd" and imp.connections[0]["factor"] == 0.004
        assert "offset" not in imp.connections[0]
    with pytest.raises(Exception, match="no SSD variant 'VarC'.*valid names: SystemStructure.ssd, VarB.ssd"):
        import_ssp(ssp, variant="VarC")


def test_system_table_errors_name_the_key(tmp_path):
    hand.write_ssp(tmp_path / "hand.ssp")
    with pytest.raises(Exception, match=r"\[system\] key 'spp': unknown key; did you mean 'ssp'"):
        Scenario({"system": {"spp": "hand.ssp"}}, str(tmp_path / "x.toml"), tmp_path)
    with pytest.raises(Exception, match="'dist' is a component of the imported SSP"):
        Scenario(
            {"system": {"ssp": "hand.ssp"}, "components": {"dist": {"block": "Gain"}}},
            str(tmp_path / "x.toml"),
            tmp_path,
        )
    # only parameters: they override the SSP's values
    s = Scenario(
        {"system": {"ssp": "hand.ssp"}, "components": {"dist": {"parameters": {"a_1": 9.0}}}},
        str(tmp_path / "x.toml"),
        tmp_path,
    )
    assert s.components["dist"]["parameters"]["a_1"] == 9.0 and s.components["dist"]["fmu"].endswith(".fmu")


def test_reexport_of_an_imported_nested_system(tmp_path, capsys):
    """An imported SSP (nested names, unit conversion folded into the factor) exports and re-imports."""
    from cosim.cli import main

    hand.write_ssp(tmp_path / "hand.ssp")
    assert main(["export-ssp", str(tmp_path / "hand.ssp"), str(tmp_path / "flat.ssp")]) == 0
    read_ssd(str(tmp_path / "flat.ssp"), validate=True)
    again = import_ssp(tmp_path / "flat.ssp")
    assert list(again.components) == ["dist", "sub.plant"]
    assert again.connections == import_ssp(tmp_path / "hand.ssp").connections
    assert again.components["dist"]["parameters"] == {
        "a_1": hand.A1,
        "omega_1": hand.OMEGA1,
        "phi_1": hand.PHI1,
    }


def test_unit_carried_through_a_system_connector_without_unit(tmp_path):
    """sub.u_in declares no unit: the value keeps d's mrad through it, the linear transformation
    applies in mrad, and the conversion to rad happens at plant.u: u = 0.001 (2 d + 0.5)."""
    ssd = hand.SSD_TEXT.replace(
        '<ssd:Connector name="u_in" kind="input"><ssc:Real unit="rad"/>',
        '<ssd:Connector name="u_in" kind="input"><ssc:Real/>',
    )
    assert ssd != hand.SSD_TEXT
    con = import_ssp(hand.write_ssp(tmp_path / "carry.ssp", ssd=ssd)).connections[0]
    assert (con["factor"], con["offset"]) == (0.001 * 2.0, 0.001 * 0.5)
