"""SSP export: valid files, the Sum2 FMU form of the Sum block, round trips, and fmpy's SSP simulator.

Real FMUs, real files: ``cosim export-ssp`` writes the package, fmpy validates
it against the SSP 1.0 schemas, ``cosim run`` of the package gives the same
signals as the scenario's run, bit for bit, and fmpy's ``simulate_ssp`` runs
it too (with the constructs it does not apply shown and cross-checked).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssd, read_ssv
from fmpy.validation import validate_fmu

from cosim import fmus
from cosim.cli import main
from cosim.engine.model.scenario import Scenario, load_scenario
from cosim.engine.run import run_scenario

ROOT = Path(__file__).resolve().parent.parent

#: an open loop of FMUs and a Sum block: dist drives the plant through a linear transformation, y = plant + d
OPEN_LOOP = """
[run]
stop = 0.3
step = 1e-4
record_every = 2

[components.plant]
fmu = "BeamPlant19"

[components.dist]
fmu = "Disturbance"
parameters = { omega_1 = 37.3, a_1 = 1.0, omega_2 = 303.5, a_2 = 0.4, phi_2 = 2.0, v0 = 0.05, seed = 7 }

[components.meas]
block = "Sum"
parameters = { signs = [1.0, -0.5] }

[[connections]]
from = "dist.ds"
to = "plant.u"
factor = 0.5
offset = 0.1

[[connections]]
from = "plant.y"
to = "meas.in1"

[[connections]]
from = "dist.d"
to = "meas.in2"

[[events]]
time = 0.1
action = "set"
target = "dist.a_1"
value = 2.5

[record]
y = "meas.out"
u = "plant.u"
d = "dist.d"
"""


NO_EVENTS = OPEN_LOOP.replace(
    '[[events]]\ntime = 0.1\naction = "set"\ntarget = "dist.a_1"\nvalue = 2.5\n', ""
)


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("COSIM_CACHE", str(tmp_path / "cache"))


@pytest.mark.parametrize("version", [2, 3])
def test_sum2_fmu_is_valid(version):
    assert validate_fmu(str(fmus.fmu_path("Sum2", version, "cs"))) == []


def _run(scen, out: Path) -> pd.DataFrame:
    res = run_scenario(scen, out_dir=out)
    assert res.status == "ok", res.message
    return pd.read_parquet(out / "signals.parquet")


def test_round_trip_is_bit_identical(tmp_path, capsys):
    """export-ssp, then run the .ssp: the same columns and values as the scenario's run, bit for bit."""
    toml = tmp_path / "open.toml"
    toml.write_text(OPEN_LOOP)
    assert main(["export-ssp", str(toml), str(tmp_path / "open.ssp")]) == 0
    out = capsys.readouterr().out
    assert "3 FMU components (plant, dist, meas)" in out and "3 connections" in out
    read_ssd(str(tmp_path / "open.ssp"), validate=True)  # also validates the bound SSV file
    with zipfile.ZipFile(tmp_path / "open.ssp") as z:
        assert sorted(z.namelist()) == [
            "SystemStructure.ssd",
            "resources/BeamPlant19.fmu",
            "resources/Disturbance.fmu",
            "resources/Sum2.fmu",
            "resources/parameters.ssv",
        ]
        ssd = z.read("SystemStructure.ssd").decode()
    assert '<ssc:LinearTransformation factor="0.5" offset="0.1"/>' in ssd
    ref = _run(load_scenario(toml), tmp_path / "ref")
    back = _run(load_scenario(tmp_path / "open.ssp"), tmp_path / "back")
    assert list(back.columns) == list(ref.columns) == ["time", "y", "u", "d"]
    pd.testing.assert_frame_equal(back, ref, check_exact=True)
    assert ref["d"].iloc[-1] != 0 and np.ptp(ref["y"]) > 0.1  # a real signal, with the event at 0.1 s in it


def test_export_is_deterministic(tmp_path, capsys):
    toml = tmp_path / "open.toml"
    toml.write_text(OPEN_LOOP)
    for name in ("a.ssp", "b.ssp"):
        assert main(["export-ssp", str(toml), str(tmp_path / name)]) == 0
    assert (tmp_path / "a.ssp").read_bytes() == (tmp_path / "b.ssp").read_bytes()


def test_blocks_without_fmu_form_are_named(tmp_path, capsys):
    """The fixed controller (no FMU form): exported without it, and the command says so; the adaptive
    controller block has one (issue 25 item 7), so paper_fig5 keeps all four components."""
    sk = ROOT / "scenarios" / "nonadaptive_known.toml"
    assert main(["export-ssp", str(sk), str(tmp_path / "nk.ssp")]) == 0
    cap = capsys.readouterr()
    assert "left out (no FMU form): ctrl (block 'FixedController'" in cap.err
    assert "dropped [[connections]] #1 (ctrl.u -> plant.u)" in cap.err
    ssd = read_ssd(str(tmp_path / "nk.ssp"), validate=True)
    assert [e.name for e in ssd.system.elements] == ["plant", "dist", "meas"]
    assert main(["export-ssp", str(ROOT / "scenarios" / "paper_fig5.toml"), str(tmp_path / "f5.ssp")]) == 0
    assert "left out" not in capsys.readouterr().err
    ssd = read_ssd(str(tmp_path / "f5.ssp"), validate=True)
    assert [e.name for e in ssd.system.elements] == ["plant", "dist", "meas", "ctrl"]


def test_delay_connection_is_refused(tmp_path, capsys):
    toml = tmp_path / "d.toml"
    toml.write_text(OPEN_LOOP.replace('to = "meas.in2"', 'to = "meas.in2"\ndelay = true'))
    assert main(["export-ssp", str(toml), str(tmp_path / "d.ssp")]) == 2
    assert "delay = true" in capsys.readouterr().err and not (tmp_path / "d.ssp").exists()


#: a dyadic communication step: sums of it are exact, so fmpy's accumulated time equals our t0 + n h
H = 2.0**-13


def _fmpy(ssp: Path, stop: float, h: float, **kw) -> np.ndarray:
    return simulate_ssp(str(ssp), stop_time=stop, step_size=h, **kw)


def test_fmpy_ignores_ssd_parameter_bindings_cross_checked(tmp_path, capsys):
    """fmpy's simulate_ssp does not apply the SSD's ParameterBinding (a construct SSP defines): the
    disturbance stays at its zero start values.  Cross-check: the same SSV, read by fmpy's own read_ssv
    and passed explicitly, gives the disturbance our import applies."""
    toml = tmp_path / "open.toml"
    toml.write_text(NO_EVENTS)
    main(["export-ssp", str(toml), str(tmp_path / "open.ssp")])
    h, stop = H, 400 * H
    ignored = _fmpy(tmp_path / "open.ssp", stop, h)
    assert np.all(ignored["dist.d"] == 0.0)
    pset = read_ssv(str(tmp_path / "open.ssp"), resource="resources/parameters.ssv")
    applied = _fmpy(tmp_path / "open.ssp", stop, h, parameter_set=pset)
    scen = (
        load_scenario(tmp_path / "open.ssp")
        .set("run.step", h)
        .set("run.stop", stop)
        .set("run.record_every", 1)
    )
    ours = _run(scen, tmp_path / "ours")
    # fmpy's row at t holds the outputs after the step t -> t + h, i.e. ours at t + h
    np.testing.assert_array_equal(applied["dist.d"][:-1], ours["d"].to_numpy()[1:-1])


def test_fmpy_ignores_linear_transformation_cross_checked(tmp_path, capsys):
    """fmpy's simulate_ssp copies connector values without the connection's ssc:LinearTransformation:
    the plant input is d_s itself.  Cross-check: our run's input is 0.5 d_s + 0.1 of the same d_s."""
    toml = tmp_path / "open.toml"
    toml.write_text(OPEN_LOOP)
    main(["export-ssp", str(toml), str(tmp_path / "open.ssp")])
    h, stop = H, 400 * H
    pset = read_ssv(str(tmp_path / "open.ssp"), resource="resources/parameters.ssv")
    res = _fmpy(tmp_path / "open.ssp", stop, h, parameter_set=pset)
    np.testing.assert_array_equal(res["plant.u"], res["dist.ds"])  # the factor and offset were not applied
    scen = Scenario.from_dict(
        {**load_scenario(toml).to_dict(), "record": {"u": "plant.u", "ds": "dist.ds"}}, str(toml)
    )
    ours = _run(scen.set("run.record_every", 1), tmp_path / "lt")
    np.testing.assert_array_equal(ours["u"], 0.5 * ours["ds"].to_numpy() + 0.1)


def test_unknown_parameter_is_a_user_error(tmp_path, capsys):
    toml = tmp_path / "bad.toml"
    toml.write_text(OPEN_LOOP.replace("seed = 7 }", "seed = 7, omgea_1 = 3.0 }"))
    assert main(["export-ssp", str(toml), str(tmp_path / "bad.ssp")]) == 2
    err = capsys.readouterr().err
    assert "parameters.omgea_1" in err and "Traceback" not in err
