"""Identification on real FMUs through the master (cosim.study.identify); the identified G0 in closed loop."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import control
import numpy as np
import pandas as pd
import pytest
from cosim.controller import identify as ci
from cosim.fmus import plants
from cosim.fmus.lti import build_lti_fmu
from test_identify_math import G0_P, G0_Z, _match  # tests/ is on sys.path (pytest rootdir conftest)

from cosim.engine.errors import UserError
from cosim.engine.model.scenario import Scenario, load_scenario
from cosim.engine.run import run_scenario
from cosim.study.controllers import resolve_G0
from cosim.study.identify import identify_plant

#: tier: seconds of designs, long simulations or fits each (not in `make test-fast`)
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
H = 1e-4
def _rms_ratios(run_dir: Path) -> tuple[float, float]:
    df = pd.read_parquet(run_dir / "signals.parquet")
    t = df["time"].to_numpy()

    def ratio(lo, hi):
        m = (t >= lo) & (t <= hi)
        return float(np.sqrt(np.mean(df["y"][m] ** 2)) / np.sqrt(np.mean(df["v"][m] ** 2)))

    return ratio(6.5, 15.0), ratio(22.0, 40.0)


def _fig5_identified(plant: dict, out: Path, band: tuple[float, float] = (1.0, 600.0)) -> Path:
    """The paper's Fig. 5 scenario (40 s, full length) with [identify] (over ``band``) first and
    G0 = "identified"."""
    sc = load_scenario(ROOT / "scenarios" / "paper_fig5.toml")
    d = sc.to_dict()
    d["components"]["plant"] = plant
    d["identify"] = {"plant": "plant", "input": "u", "output": "y", "order": 3, "band": list(band),
                     "periods": 2}
    d["components"]["ctrl"]["parameters"]["G0"] = "identified"
    res = run_scenario(Scenario.from_dict(d, source=sc.source, base=sc.base), out_dir=out)
    assert res.status == "ok", res.message
    return out


def test_nominal_plant3_recovers_G0(tmp_path):
    """Noise-free NominalPlant3 FMU, band 1-3000 rad/s: poles, zeros, gain of eq. (20) to 1 %.

    Asserted much tighter (1e-6): the fit accounts for the zero-order hold exactly.  No theta* check
    (``frequencies=[]``): the fit comes before it and does not depend on it; the default check is
    tested by test_user_journey's test_2_*."""
    ident = identify_plant({"fmu": "NominalPlant3"}, "u", "y", h=H, band=(1.0, 3000.0),
                           measure_band=(1.0, 3000.0), periods=2, n_lines=100, frequencies=[],
                           out_dir=tmp_path)
    f = ident.fit
    print(f"NominalPlant3: pole dist {_match(f.poles, G0_P):.3g}, zero dist {_match(f.zeros, G0_Z):.3g}, "
          f"gain rel {abs(f.gain / plants.G0_GAIN - 1):.3g}, fit error {f.fit_error:.3g}")
    assert _match(f.poles, G0_P) < 1e-6
    assert _match(f.zeros, G0_Z) < 1e-6
    assert f.gain == pytest.approx(plants.G0_GAIN, rel=1e-6)
    # the FMU measurement is the exact ZOH response (independent: the sections' own discretization)
    assert np.abs(ident.frf.G / ci.zoh_freqresp(plants.nominal_sections(), ident.frf.w, H) - 1).max() < 1e-9
    # the written model is usable as a controller's G0 and is the same system
    G0_file = resolve_G0(str(ident.paths["model"]), tmp_path, "test")
    w = np.geomspace(1, 3000, 50)
    resp = np.array([complex(G0_file(1j * x)) for x in w])
    assert np.abs(resp / plants.freqresp(plants.nominal_sections(), w) - 1).max() < 1e-6
    assert ident.paths["bode"].stat().st_size > 10_000


def test_beam_plant19_order3_fit_and_closed_loop(tmp_path):
    """BeamPlant19 at order 3 over 1-600 rad/s: within 1 % of the measurement, close to G0; the full
    40 s Fig. 5 scenario with the identified G0 meets the paper-scenario RMS figures."""
    out = _fig5_identified({"fmu": "BeamPlant19", "fmi_version": 2}, tmp_path / "fig5")
    model = json.loads((out / "identify" / "model.json").read_text())
    fit_table = pd.read_csv(out / "identify" / "fit.csv")
    assert model["order"] == 3 and model["band"] == [1.0, 600.0]
    assert model["fit_error"] < 0.01 and fit_table["rel_error"].max() < 0.01
    sections = [plants.Section(tuple(s["num"]), tuple(s["den"])) for s in model["sections"]]
    w = np.geomspace(1.0, 600.0, 400)
    G0w = plants.freqresp(plants.nominal_sections(), w)
    dist_c = np.abs(plants.freqresp(sections, w) / G0w - 1).max()
    G0d = ci.zoh_freqresp(plants.nominal_sections(), w, H)
    dist_d = np.abs(ci.zoh_freqresp(sections, w, H) / G0d - 1).max()
    poles = np.array([complex(*p) for p in model["poles"]])
    zeros = np.array([complex(*z) for z in model["zeros"]])
    print(f"BeamPlant19 order 3: fit error {model['fit_error']:.3g}; max |G_fit/G0 - 1| over 1-600 rad/s "
          f"{dist_c:.3g} (ZOH-sampled {dist_d:.3g}); poles {poles}; zeros {zeros}; gain {model['gain']:.6g}; "
          f"pole dist {_match(poles, G0_P):.3g}, zero dist {_match(zeros, G0_Z):.3g}, "
          f"gain rel {model['gain'] / plants.G0_GAIN - 1:.3g}")
    assert dist_c < 0.1                     # G0 is a reduced model of this plant: close, not equal
    assert np.all(poles.real < 0)
    steady, after = _rms_ratios(out)
    print(f"fig5 with identified G0: steady RMS/noise {steady:.4f}, after-change {after:.4f}")
    assert steady <= 1.15 and after <= 1.2
    run = json.loads((out / "run.json").read_text())
    assert run["identified_model"].endswith("model.json")


@pytest.mark.process
def test_thirdparty_plant_identified_then_controlled(tmp_path):
    """The pythonfmu vendor plant (cmd -> los_x), identified and then controlled: within 1.2 x noise RMS.

    Identified from 10 rad/s (the disturbances are at 37-507 rad/s): a 0.63 s period, 3 of them
    simulated instead of 3 x 6.3 s of a plant that runs Python every step."""
    sys.path.insert(0, str(ROOT / "scenarios" / "thirdparty"))
    try:
        from build import build_vendor_fmu
    finally:
        sys.path.pop(0)
    fmu = build_vendor_fmu()
    out = _fig5_identified({"fmu": str(fmu), "inputs": {"u": "cmd"}, "outputs": {"y": "los_x"}},
                           tmp_path / "vendor", band=(10.0, 600.0))
    model = json.loads((out / "identify" / "model.json").read_text())
    steady, after = _rms_ratios(out)
    print(f"vendor plant: fit error {model['fit_error']:.3g}; steady RMS/noise {steady:.4f}, "
          f"after {after:.4f}")
    assert model["fit_error"] < 0.01
    assert steady <= 1.2 and after <= 1.2


@pytest.mark.process
@pytest.mark.parametrize("label, model, message", [
    ("unstable", control.tf([1.0], [1.0, -5.0]), "grows from period to period"),
    ("deaf", control.ss([[-1.0]], [[1.0]], [[0.0]], [[0.0]]), "does not respond to the input"),
])
def test_bad_plants_get_a_clear_error(tmp_path, label, model, message):
    fmu = build_lti_fmu(model, name=f"Bad_{label}")
    with pytest.raises(UserError, match=message):
        identify_plant({"fmu": str(fmu)}, "u", "y", h=H, band=(1.0, 600.0), periods=2, out_dir=tmp_path)
    assert not (tmp_path / "model.json").exists()


def _cosim(*args, cwd):
    """The real CLI in a subprocess, run from another folder (the repo on PYTHONPATH, like an install)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600, env=env)


@pytest.mark.process
def test_cli_identify_writes_model_plot_and_check(tmp_path):
    # from 10 rad/s: 3 periods of 0.63 s, not of 6.3 s (the check still reaches 0.5 pi/h = 15708 rad/s)
    p = _cosim("identify", "NominalPlant3", "--input", "u", "--output", "y", "--band", "10:3000",
               "--periods", "2", "--lines", "80", "--out", str(tmp_path / "id"), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = tmp_path / "id"
    model = json.loads((out / "model.json").read_text())
    for key in ("sections", "poles", "zeros", "gain", "band", "order", "fit_error", "source_fmu"):
        assert key in model
    assert model["source_fmu"] == "NominalPlant3" and model["band"] == [10.0, 3000.0]
    assert _match([complex(*p) for p in model["poles"]], G0_P) < 1e-6
    check = pd.read_csv(out / "check.csv")
    assert check["w"].max() > 3000.0 * 0.99 and check["abs_Delta_m"].max() < 1e-6   # exact-order plant
    assert (out / "bode.png").is_file()
    assert (out / "check.md").read_text().startswith("# Identification check")
    # well determined: no warning, and the measured condition is small (issue 29)
    assert model["warnings"] == [] and model["condition"] < 1e3 and "warning" not in p.stdout.lower()


def test_cli_identify_warns_when_the_band_cannot_determine_the_model(tmp_path):
    """Issue 29: a band of 1-20 rad/s, far below NominalPlant3's poles (162, 890 rad/s), cannot determine an
    order-3 model: the fit is still written (exit 0) but stdout, check.md and model.json say so.
    (``--frequencies none``: the warning is the fit's, written with or without the theta* check.)"""
    p = _cosim("identify", "NominalPlant3", "--input", "u", "--output", "y", "--step", "1e-3",
               "--band", "1:20", "--measure-band", "1:20", "--periods", "1", "--lines", "40",
               "--frequencies", "none", "--out", str(tmp_path / "id"), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "warning: ill-conditioned fit" in p.stdout
    model = json.loads((tmp_path / "id" / "model.json").read_text())
    assert any("ill-conditioned" in w for w in model["warnings"]) and model["condition"] > 1e6
    md = (tmp_path / "id" / "check.md").read_text()
    assert "Warning: the data may not determine this model" in md and "ill-conditioned" in md


@pytest.mark.process
def test_cli_identify_beam_check_with_theta_star(tmp_path):
    """The robustness check of a theta* controller on BeamPlant19's measured Delta_m, cross-checked against
    controller.robustness on the exact 19th-order model (the measurement must not overstate the margin much:
    lines between resonance peaks can only under-estimate the H-infinity norm).  From 10 rad/s (a 0.63 s
    period): measured/exact 0.953 (0.947 from 1 rad/s)."""
    from cosim.controller.design import theta_star
    from cosim.controller.robustness import robustness_table

    p = _cosim("identify", "BeamPlant19", "--input", "u", "--output", "y", "--band", "10:600",
               "--periods", "2", "--frequencies", "37.3,75.6,111.9,303.5", "--out", str(tmp_path / "b"),
               cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    model = json.loads((tmp_path / "b" / "model.json").read_text())
    rows = {r["equation"] + r["quantity"][:6]: r for r in model["check"]["verdict"]}
    measured = rows["(3)/(8)||G0 K"]["value"]
    sections = [plants.Section(tuple(s["num"]), tuple(s["den"])) for s in model["sections"]]
    design = theta_star(plants.cascade(sections), [37.3, 75.6, 111.9, 303.5], N=50)
    exact = robustness_table(plants.cascade(sections), plants.beam_sections(), design)
    exact_8 = float(exact.loc[exact["equation"] == "(3)/(8)", "value"].iloc[0])
    print(f"(3)/(8) for theta* on the identified model: measured lines {measured:.4f}, "
          f"exact model {exact_8:.4f}")
    assert 0.8 * exact_8 <= measured <= exact_8 * 1.02
    assert rows["(19)theta_"]["holds"] is False       # (19) is conservative: fails even when (8) holds
    assert "eq. (3)/(8)" in (tmp_path / "b" / "check.md").read_text()


@pytest.mark.process
def test_cli_identify_bad_input_exit_2(tmp_path):
    p = _cosim("identify", "NominalPlant3", "--input", "nope", "--output", "y", "--out", str(tmp_path / "x"),
               cwd=tmp_path)
    assert p.returncode == 2
    assert "nope" in p.stderr and "Traceback" not in p.stderr
    fmu = build_lti_fmu(control.tf([1.0], [1.0, -5.0]), name="Bad_unstable")
    p = _cosim("identify", str(fmu), "--input", "u", "--output", "y", "--band", "10:600", "--periods", "2",
               "--out", str(tmp_path / "y"), cwd=tmp_path)
    assert p.returncode == 2 and "unstable" in p.stderr and "Traceback" not in p.stderr


def test_fmi3_chirp_recovers_G0(tmp_path):
    """The chirp option on the FMI 3.0 build: same recovery as the multisine on FMI 2.0."""
    ident = identify_plant({"fmu": "NominalPlant3", "fmi_version": 3}, "u", "y", h=H, band=(1.0, 3000.0),
                           measure_band=(1.0, 3000.0), periods=2, n_lines=100, excitation="chirp",
                           frequencies=[], out_dir=tmp_path)
    assert ident.excitation.kind == "chirp" and ident.excitation.lines.size > 50
    assert _match(ident.fit.poles, G0_P) < 1e-6 and _match(ident.fit.zeros, G0_Z) < 1e-6


def test_measurement_noise_standard_error_is_honest(tmp_path):
    """With measurement noise the per-line standard error (from the spread over periods) predicts the
    actual error against the exact ZOH response: mean |G_est - G_d|^2 / sigma^2 ~ 1.

    The band starts at 10 rad/s: a 0.63 s period instead of 6.3 s (9 periods simulated), and the
    statistic does not depend on the period (measured over seeds 0-5: 0.99-1.21 here, 1.00-1.43
    from 1 rad/s)."""
    ident = identify_plant({"fmu": "NominalPlant3"}, "u", "y", h=H, band=(10.0, 3000.0),
                           measure_band=(10.0, 3000.0), periods=8, n_lines=100, noise_rms=1e-4, seed=3,
                           frequencies=[], out_dir=tmp_path)
    frf = ident.frf
    true = ci.zoh_freqresp(plants.nominal_sections(), frf.w, H)
    ratio = float(np.mean(np.abs(frf.G - true) ** 2 / frf.sigma**2))
    print(f"noise 1e-4: mean |err|^2/sigma^2 = {ratio:.3f} over {frf.w.size} lines")
    assert 0.6 < ratio < 2.0
    assert np.all(ident.fit.poles.real < 0)


def test_identify_table_bad_key_is_named(tmp_path):
    sc = load_scenario(ROOT / "scenarios" / "paper_fig5.toml")
    d = sc.to_dict()
    d["identify"] = {"plant": "plant", "ordr": 3}
    with pytest.raises(UserError, match=r"\[identify\] key 'ordr'.*order"):
        run_scenario(Scenario.from_dict(d, source=sc.source, base=sc.base), out_dir=tmp_path)
    d["identify"] = {"plant": "plant", "band": [600.0, 1.0]}
    with pytest.raises(UserError, match=r"\[identify\] key 'band'"):
        run_scenario(Scenario.from_dict(d, source=sc.source, base=sc.base), out_dir=tmp_path)


def test_identification_is_deterministic(tmp_path):
    """Same plant, same options (noise seed included) -> byte-identical model JSON (the theta* check in it
    too).  From 10 rad/s: the property does not depend on the period's length."""
    from cosim.controller import design

    docs = []
    for k in range(2):
        design._DESIGNS.clear()  # each check solves its convex program afresh (theta_star keeps designs)
        ident = identify_plant({"fmu": "NominalPlant3"}, "u", "y", h=H, band=(10.0, 600.0), periods=2,
                               n_lines=60, noise_rms=1e-5, seed=7, out_dir=tmp_path / str(k))
        docs.append(ident.paths["model"].read_bytes())
    assert docs[0] == docs[1]


def test_model_exchange_fmu_at_a_coarser_step(tmp_path):
    """The Model-Exchange NominalPlant3 (integrated by the master's solver), identified at h = 1e-3 s:
    the continuous-time G0 comes back, independent of the step, because the hold is fitted exactly.

    From 10 rad/s: the ME FMU restarts its solver every step (~11 ms each), and a 1 rad/s band meant
    2 x 6.3 s of it; from 10 rad/s the margins are as wide (pole/zero distance 5e-10 / 1.4e-8, gain
    2.3e-10 against the 1e-5 asserted)."""
    ident = identify_plant({"fmu": "NominalPlant3", "kind": "me"}, "u", "y", h=1e-3, band=(10.0, 1000.0),
                           measure_band=(10.0, 1500.0), periods=1, settle_periods=1, n_lines=60,
                           frequencies=[], out_dir=tmp_path)
    f = ident.fit
    print(f"ME, h = 1e-3: pole dist {_match(f.poles, G0_P):.3g}, zero dist {_match(f.zeros, G0_Z):.3g}, "
          f"gain rel {abs(f.gain / plants.G0_GAIN - 1):.3g}")
    assert _match(f.poles, G0_P) < 1e-5 and _match(f.zeros, G0_Z) < 1e-5
    assert f.gain == pytest.approx(plants.G0_GAIN, rel=1e-5)
