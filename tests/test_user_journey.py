"""Issue 25: the user's journey (bring your own plant, compare, export, report) works as written.

One test (or a few) per numbered item of the issue, each through the real CLI or API on real FMUs
and real files, each failing on the code before its fix.
"""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import cosim

ROOT = Path(__file__).resolve().parent.parent


def _cosim(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600)


# --- item 1: one rule for relative paths; `cosim examples` gives the templates -------------------------

@pytest.mark.process
def test_1_examples_copy_the_bring_your_own_plant_templates_first(tmp_path):
    p = _cosim("examples", "ex", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    listed = [Path(line).relative_to("ex").as_posix() for line in p.stdout.splitlines()
              if line.startswith("ex/")]
    assert listed[:3] == ["thirdparty_plant.toml", "thirdparty_identified.toml", "paper_fig5_fmu.toml"]
    assert (tmp_path / "ex/thirdparty/build.py").is_file()
    assert (tmp_path / "ex/thirdparty/vendor_plant.py").is_file()
    assert "thirdparty_plant.toml" in p.stdout.splitlines()[-1]


@pytest.mark.process
def test_1_a_model_json_path_is_relative_to_the_scenario_and_the_message_says_so(tmp_path):
    """The README recipe's mistake (G0 written relative to the shell's folder) gets the fix in the message."""
    model = tmp_path / "runs" / "id" / "model.json"
    model.parent.mkdir(parents=True)
    model.write_text(json.dumps({"sections": [{"num": [1.0, 2.0], "den": [1.0, 3.0]}]}))
    (tmp_path / "scenarios").mkdir()
    text = (ROOT / "scenarios/paper_fig5.toml").read_text().replace(
        'G0 = "NominalPlant3"', 'G0 = "runs/id/model.json"')
    assert 'G0 = "runs/id/model.json"' in text
    (tmp_path / "scenarios/my.toml").write_text(text)
    p = _cosim("validate", "scenarios/my.toml", cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    tried = str(tmp_path / "scenarios" / "runs" / "id" / "model.json")
    assert tried in p.stderr and "'../runs/id/model.json'" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    (tmp_path / "scenarios/my.toml").write_text(text.replace("runs/id/model.json", "../runs/id/model.json"))
    p = _cosim("validate", "scenarios/my.toml", cwd=tmp_path)
    assert p.returncode == 0, p.stderr


@pytest.mark.process
def test_1_a_missing_fmu_file_names_the_absolute_path_tried(tmp_path):
    text = (ROOT / "scenarios/thirdparty_plant.toml").read_text()
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub/my.toml").write_text(text)
    p = _cosim("validate", "sub/my.toml", cwd=tmp_path)
    assert p.returncode == 2
    assert str(tmp_path / "sub" / "thirdparty" / "VendorPlant.fmu") in p.stderr, p.stderr


# --- item 4: Scenario.set checks the key and the value's type at once, and returns a new scenario ------

@pytest.mark.parametrize(("key", "value", "needle"), [
    ("ctrl.NN", 5, r"has no parameter 'NN'; did you mean 'N'\?"),
    ("ctrl.N", "ten", r"parameter 'N': expected int, got 'ten'"),
    ("ctrl.N", True, r"parameter 'N': expected int, got True"),
    ("ctrl.lam", "fast", r"parameter 'lam': expected float"),
    ("dist.omgea_1", 3.0, r"has no variable 'omgea_1'; did you mean 'omega_1'\?"),
    ("dist.seed", "one", r"seed"),
    ("run.stpo", 3.0, r"\[run\] has no key 'stpo'; did you mean 'stop'\?"),
])
def test_4_set_refuses_an_unknown_parameter_or_a_wrong_type_at_once(key, value, needle):
    sc = cosim.load_scenario(ROOT / "scenarios/paper_fig5.toml")
    with pytest.raises(cosim.UserError, match=needle):
        sc.set(key, value)


def test_4_set_checks_a_vendor_fmus_variables(tmp_path):
    sys.path.insert(0, str(ROOT / "scenarios" / "thirdparty"))
    try:
        from build import build_vendor_fmu
    finally:
        sys.path.pop(0)
    fmu = build_vendor_fmu(tmp_path)
    text = (ROOT / "scenarios/thirdparty_plant.toml").read_text().replace(
        "thirdparty/VendorPlant.fmu", fmu.as_posix())
    (tmp_path / "v.toml").write_text(text)
    sc = cosim.load_scenario(tmp_path / "v.toml")
    with pytest.raises(cosim.UserError, match=r"has no variable 'mode_hzz'; did you mean 'mode_hz'\?"):
        sc.set("plant.mode_hzz", 250.0)
    assert sc.set("plant.mode_hz", 250.0).components["plant"]["parameters"]["mode_hz"] == 250.0


def test_4_set_returns_a_new_scenario_and_leaves_the_first_unchanged():
    sc = cosim.load_scenario(ROOT / "scenarios/paper_fig5.toml")
    n30 = sc.set("ctrl.N", 30)
    assert n30 is not sc
    assert (sc.components["ctrl"]["parameters"]["N"], n30.components["ctrl"]["parameters"]["N"]) == (50, 30)
    frozen = n30.add_event(time=15.0, action="freeze", target="ctrl")
    assert len(frozen.data["events"]) == len(n30.data["events"]) + 1


@pytest.mark.process
def test_4_a_wrong_type_in_the_toml_is_a_message_not_a_conversion_error(tmp_path):
    text = (ROOT / "scenarios/paper_fig5.toml").read_text().replace("N = 50 ", 'N = "ten" ', 1)
    assert 'N = "ten"' in text
    (tmp_path / "s.toml").write_text(text)
    p = _cosim("validate", str(tmp_path / "s.toml"))
    assert p.returncode == 2
    assert "parameters.N" in p.stderr and "expected int, got 'ten'" in p.stderr, p.stderr
    assert "invalid literal" not in p.stderr


# --- item 3: compare refuses a signal no run recorded; its warnings name the caller's line --------------

@pytest.fixture(scope="module")
def short_runs(tmp_path_factory):
    """Two short Fig. 5 runs (N = 10 and 25) and one that recorded the measured output as los, not y."""
    root = tmp_path_factory.mktemp("runs")
    base = cosim.load_scenario(ROOT / "scenarios/paper_fig5.toml").set("run.stop", 0.4).set("ctrl.t_on", 0.1)
    out = {}
    for n in (10, 25):
        res = cosim.simulate(base.set("ctrl.N", n), out_dir=root / f"n{n}")
        assert res.status == "ok", res.message
        out[n] = res.out_dir
    d = base.to_dict()
    d["record"] = {"los": "meas.out", "u": "ctrl.u", "d": "dist.d"}
    res = cosim.simulate(cosim.Scenario.from_dict(d, base=base.base), out_dir=root / "no_y")
    assert res.status == "ok", res.message
    out["no_y"] = res.out_dir
    return out


@pytest.mark.process
def test_3_compare_raises_when_the_signal_is_in_no_run(short_runs):
    with pytest.raises(cosim.UserError, match=r"signal 'los' was recorded by none of the runs.*recorded: "):
        cosim.compare([short_runs[10], short_runs[25]], signal="los")
    p = _cosim("compare", str(short_runs[10]), str(short_runs[25]), "--signal", "los", "--out",
               str(short_runs[10].parent / "cmp"))
    assert p.returncode == 2 and "'los' was recorded by none" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr


@pytest.mark.process
def test_3_compare_warnings_point_at_the_callers_line_and_speak_python(short_runs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        df = cosim.compare([short_runs[10], short_runs["no_y"]])
    w = [x for x in caught if "no output signal 'y'" in str(x.message)]
    assert w and Path(w[0].filename) == Path(__file__), [(x.filename, x.lineno) for x in caught]
    assert 'signal="los" in Python' in str(w[0].message)
    wide = df[df.frequency.isna()].pivot_table(index="ctrl.N", columns=["window", "metric"], values="value")
    assert "y_rms" in wide[wide.columns.levels[0][0]].columns


# --- item 2: identify writes the whole check by default; cosim.identify exists ------------------------

@pytest.mark.slow
@pytest.mark.process
def test_2_identify_writes_the_full_check_by_default_and_eq9_is_a_number(tmp_path):
    # the check's defaults are under test, not the experiment's: from 10 rad/s, 0.63 s periods, not 6.3 s
    p = _cosim("identify", "NominalPlant3", "--input", "u", "--output", "y", "--band", "10:600",
               "--out", "id", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    md = (tmp_path / "id" / "check.md").read_text()
    lines = {ln.split(":")[0]: ln for ln in md.splitlines() if ln.startswith("- eq. ")}
    assert {"- eq. (3)/(8)", "- eq. (9)", "- eq. (19)"} <= set(lines), md
    assert "37.3, 75.6, 111.9, 303.5" in md and "N = 50, lambda = 300" in md
    nine = [ln for ln in p.stdout.splitlines() if "eq. (9)" in ln]
    assert nine and "nan" not in nine[0].lower(), p.stdout
    value = float(nine[0].split("=")[-1].split(":")[0])
    assert 0 < value < 1.0  # ||S||_1 v0 with v0 = 0.05: a bound near the noise level, not inf or nan


@pytest.mark.slow
def test_2_cosim_identify_in_python(tmp_path):
    ident = cosim.identify("NominalPlant3", "u", "y", out_dir=tmp_path / "id", band=(10.0, 600.0),
                           frequencies=[37.3, 111.9], N=20, lam=200.0)
    assert ident.fit.order == 3 and ident.fit.fit_error < 1e-6  # NominalPlant3 is order 3: recovered
    v = ident.verdict.set_index("equation")
    assert v.loc["(3)/(8)", "holds"] in (True, False)
    assert 0 < float(v.loc["(9)", "value"]) < float("inf")
    chk = json.loads((tmp_path / "id" / "model.json").read_text())["check"]
    assert (chk["N"], chk["lam"], chk["frequencies"]) == (20, 200.0, [37.3, 111.9])
    assert "identify" in cosim.__all__


# --- item 5: no [record] records every output; a report claims only what it wrote ---------------------

def _short(tmp_path: Path, name: str, drop_record: bool = False) -> Path:
    """A copy of a shipped scenario, 0.3 s long, next to the shipped ones' FMUs (built-in names)."""
    text = (ROOT / "scenarios" / f"{name}.toml").read_text()
    if drop_record:
        head, _, rest = text.partition("\n[record]")
        tail = rest.split("\n[", 1)
        text = head + ("\n[" + tail[1] if len(tail) > 1 else "\n")
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    assert "[record]" not in path.read_text() or not drop_record
    return path


@pytest.mark.slow
@pytest.mark.process
def test_5_without_record_every_output_is_recorded_and_the_report_claims_no_figure(tmp_path):
    sc = _short(tmp_path, "paper_fig5", drop_record=True)
    p = _cosim("run", str(sc), "--set", "run.stop=0.3", "--out", "runs/all", "--no-progress", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    import pandas as pd

    cols = set(pd.read_parquet(tmp_path / "runs/all/signals.parquet").columns)
    assert {"time", "plant.y", "dist.d", "dist.v", "meas.out", "ctrl.u"} <= cols, cols
    p = _cosim("report", "runs/all", "--no-robustness", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = tmp_path / "runs" / "report"
    claimed = [ln.rsplit("(", 1)[1].rstrip(")") for ln in p.stderr.splitlines() if ": figure " in ln]
    assert sorted(claimed) == sorted(f.name for f in (out / "figures").glob("*.png")), p.stderr
    assert "adaptation" not in p.stderr and "spectra" not in p.stderr  # nothing to draw them from
    assert "no figures of the output: no run recorded it" in (out / "summary.md").read_text()


@pytest.mark.slow
@pytest.mark.process
def test_5_every_figure_the_report_announces_is_on_disk(short_runs, tmp_path):
    p = _cosim("report", str(short_runs[10]), str(short_runs["no_y"]), "--out", str(tmp_path / "r"))
    assert p.returncode == 0, p.stderr
    claimed = [ln.rsplit("(", 1)[1].rstrip(")") for ln in p.stderr.splitlines() if ": figure " in ln]
    assert claimed, p.stderr
    for name in claimed:
        assert (tmp_path / "r" / "figures" / name).is_file(), name
    robust_said = "robustness figures of" in p.stderr
    assert robust_said == ("## Robustness figures" in (tmp_path / "r" / "summary.md").read_text())


# --- item 6: no silent overwrite of another scenario's run; reports next to the runs -------------------

@pytest.mark.slow
@pytest.mark.process
def test_6_a_run_of_another_scenario_is_not_overwritten_without_overwrite(tmp_path):
    a, b = _short(tmp_path, "paper_fig5"), _short(tmp_path, "nominal_plant")
    args = ("--set", "run.stop=0.2", "--out", "runs/x", "--no-progress")
    assert _cosim("run", str(a), *args, cwd=tmp_path).returncode == 0
    again = _cosim("run", str(a), *args, "--set", "ctrl.N=20", cwd=tmp_path)
    assert again.returncode == 0, again.stderr  # the same scenario into its own folder: iterate freely
    other = _cosim("run", str(b), *args, cwd=tmp_path)
    assert other.returncode == 2, other.stderr
    assert "holds a run of another scenario" in other.stderr and "--overwrite" in other.stderr
    doc = json.loads((tmp_path / "runs/x/run.json").read_text())
    assert doc["scenario"]["components"]["ctrl"]["parameters"]["N"] == 20  # the earlier run is intact
    assert _cosim("run", str(b), *args, "--overwrite", cwd=tmp_path).returncode == 0
    assert json.loads((tmp_path / "runs/x/run.json").read_text())["source_path"] == str(b.resolve())
    with pytest.raises(cosim.UserError, match="another scenario"):
        cosim.simulate(cosim.load_scenario(a).set("run.stop", 0.2), out_dir=tmp_path / "runs/x")
    ssp = tmp_path / "a.ssp"
    fmu_loop = _short(tmp_path, "paper_fig5_fmu")
    assert _cosim("export-ssp", str(fmu_loop), str(ssp), cwd=tmp_path).returncode == 0
    p = _cosim("run", str(ssp), *args, cwd=tmp_path)  # the exported system is another scenario too
    assert p.returncode == 2 and "another scenario" in p.stderr, p.stderr


@pytest.mark.process
def test_6_report_defaults_to_a_folder_next_to_the_runs(short_runs, tmp_path):
    p = _cosim("report", str(short_runs[10]), str(short_runs[25]), "--no-robustness", "--no-figures",
               cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert not (tmp_path / "report").exists()
    assert (short_runs[10].parent / "report" / "report.html").is_file()


# --- item 7: export-ssp keeps the [report] hints ---------------------------------------------------------

@pytest.mark.process
def test_7_exported_ssp_keeps_the_report_hints(tmp_path):
    src = ROOT / "scenarios/paper_fig5_fmu.toml"
    p = _cosim("export-ssp", str(src), str(tmp_path / "f.ssp"))
    assert p.returncode == 0, p.stderr
    sc = cosim.load_scenario(tmp_path / "f.ssp")
    assert sc.data["report"] == cosim.load_scenario(src).data["report"]
    assert sc.data["report"]["windows"]["steady"] == [6.5, 15.0]


# --- item 9: the small things -------------------------------------------------------------------------

@pytest.mark.process
def test_9_inspect_messages_name_no_scenario_and_list_the_builtins_once(tmp_path):
    p = _cosim("inspect", "nosuch.fmu", cwd=tmp_path)
    assert p.returncode == 2 and "scenario" not in p.stderr and str(tmp_path / "nosuch.fmu") in p.stderr
    p = _cosim("inspect", "VendorBPlant", cwd=tmp_path)
    assert p.returncode == 2 and p.stderr.count("BeamPlant19") == 1, p.stderr


@pytest.mark.process
def test_9_run_help_names_what_runs():
    p = _cosim("run", "--help")
    assert ".ssp" in p.stdout and "--overwrite" in p.stdout


# --- item 8: figures ----------------------------------------------------------------------------------

def test_8_decimation_keeps_the_windows_end_and_every_extreme():
    import numpy as np

    from cosim.study.figures import MAX_PLOT_POINTS, envelope

    n = 25_001  # 19.5:22 s at h = 1e-4, not a multiple of the bins
    t = 19.5 + 1e-4 * np.arange(n)
    x = np.sin(40 * t) + (np.arange(n) == n - 1) * 5.0  # a peak on the very last sample
    tt, xx = envelope(t, x)
    assert tt.size <= MAX_PLOT_POINTS
    assert tt.max() == t[-1] and xx.max() == x.max() == x[-1] and xx.min() == x.min()


@pytest.mark.process
def test_8_a_window_outside_every_run_is_an_error(short_runs, tmp_path):
    p = _cosim("plot", str(short_runs[10]), "--window", "50:60", "--out", str(tmp_path / "p.png"))
    assert p.returncode == 2 and "holds no sample of any run" in p.stderr, p.stderr
    assert not (tmp_path / "p.png").exists()


@pytest.mark.slow
@pytest.mark.process
def test_7_export_writes_the_adaptive_controller_block_as_its_fmu_with_g0_from_the_model(tmp_path):
    import numpy as np
    import pandas as pd
    from cosim.fmus.controller_fmu import g0_parameters
    from cosim.fmus.plants import nominal_sections

    model = tmp_path / "g0.json"
    model.write_text(json.dumps({"sections": [{"num": list(s.num), "den": list(s.den)}
                                              for s in nominal_sections()]}))
    text = (ROOT / "scenarios/paper_fig5.toml").read_text().replace(
        'G0 = "NominalPlant3"', 'G0 = "g0.json"')
    (tmp_path / "s.toml").write_text(text)
    p = _cosim("export-ssp", "s.toml", "s.ssp", "--set", "run.stop=0.3", "--set", "ctrl.t_on=0.1",
               cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    said = (p.stdout + p.stderr).splitlines()
    assert not [ln for ln in said if "left out" in ln and "ctrl" in ln], said
    sc = cosim.load_scenario(tmp_path / "s.ssp")
    ctrl = sc.components["ctrl"]
    assert Path(ctrl["fmu"]).name == "AdaptiveController.fmu"
    for k, v in g0_parameters(nominal_sections()).items():
        assert ctrl["parameters"][k] == v, k
    assert ctrl["parameters"]["N"] == 50 and ctrl["parameters"]["h"] == 1e-4
    ours = _cosim("run", "s.toml", "--set", "run.stop=0.3", "--set", "ctrl.t_on=0.1", "--out", "toml",
                  "--no-progress", cwd=tmp_path)
    assert ours.returncode == 0, ours.stderr
    ssp = _cosim("run", "s.ssp", "--out", "ssp", "--no-progress", cwd=tmp_path)
    assert ssp.returncode == 0, ssp.stderr
    a = pd.read_parquet(tmp_path / "toml/signals.parquet")
    b = pd.read_parquet(tmp_path / "ssp/signals.parquet")
    assert len(a) == len(b)
    # Not bit for bit: the block discretizes G0 and the Laguerre bank with scipy.linalg.expm, the FMU
    # with its own Pade-13 expm (fmus/c/expm.c); the coefficients differ in the last bits and the same
    # C law (adaptive_law.c) then gives |du| <= 1.7e-10 (3e-14 of max |u| = 5738) and |dy| <= 4.3e-14
    # over these 0.3 s (measured).  The bound below is 30x that.
    np.testing.assert_allclose(b["u"], a["u"], rtol=0, atol=1e-12 * np.abs(a["u"]).max())
    np.testing.assert_allclose(b["y"], a["y"], rtol=0, atol=1e-12 * np.abs(a["y"]).max())


@pytest.mark.process
def test_8_report_header_names_runs_plant_g0_and_date(short_runs, tmp_path):
    html_path = cosim.report([short_runs[10], short_runs[25]], tmp_path / "r", robustness=False,
                             figures=False)
    md = (tmp_path / "r" / "summary.md").read_text()
    assert md.startswith("# Report: n10, n25\n")
    assert "plant = BeamPlant19" in md and "ctrl: G0 = NominalPlant3" in md and " UTC" in md
    assert "<title>Report: n10, n25</title>" in html_path.read_text()


@pytest.mark.process
def test_9_help_shows_no_rest_markup():
    for cmd in ("examples", "report", "run", "compare"):
        p = _cosim(cmd, "--help")
        assert p.returncode == 0 and ":func:" not in p.stdout and "``" not in p.stdout, p.stdout


def test_9_the_public_api_lists_compare_plot_export_csv_identify_and_not_sys():
    assert {"compare", "plot", "export_csv", "identify"} <= set(cosim.__all__)
    for name in ("compare", "plot", "export_csv", "identify"):
        assert name in cosim.__doc__, name
    assert "sys" not in dir(cosim) or "sys" not in cosim.__all__
    assert not hasattr(cosim, "sys")


@pytest.mark.process
def test_6_an_ssp_in_another_folder_runs_from_here(tmp_path):
    (tmp_path / "out").mkdir()
    src = str(ROOT / "scenarios/paper_fig5_fmu.toml")
    assert _cosim("export-ssp", src, "out/f.ssp", cwd=tmp_path).returncode == 0
    p = _cosim("validate", "out/f.ssp", cwd=tmp_path)
    assert p.returncode == 0, p.stderr


# --- item 7: the controller FMU takes G0 = "<model JSON>" (or a plant name), as the block does ---------

def _fig5_fmu_with_g0(folder: Path, g0: str) -> Path:
    """paper_fig5_fmu.toml (the controller as its FMU) with ``G0 = g0``."""
    text = (ROOT / "scenarios/paper_fig5_fmu.toml").read_text()
    assert 'G0 = "NominalPlant3"' in text
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "s.toml"
    path.write_text(text.replace('G0 = "NominalPlant3"', f'G0 = "{g0}"'))
    return path


def _nominal_model_json(path: Path) -> None:
    from cosim.fmus.plants import nominal_sections

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"sections": [{"num": list(s.num), "den": list(s.den)}
                                             for s in nominal_sections()]}))


def _first_fifth_second(sc: cosim.Scenario) -> cosim.Scenario:
    return sc.set("run.stop", 0.2).set("ctrl.t_on", 0.05)


@pytest.fixture(scope="module")
def fmu_g0_runs(tmp_path_factory):
    """The controller FMU with G0 from a model JSON beside the scenario, and with the 13 parameters."""
    import pandas as pd
    from cosim.fmus.controller_fmu import g0_parameters
    from cosim.fmus.plants import nominal_sections

    from cosim.engine.run import run_scenario

    root = tmp_path_factory.mktemp("fmu_g0")
    _nominal_model_json(root / "scen" / "id" / "model.json")
    src = _fig5_fmu_with_g0(root / "scen", "id/model.json")  # relative to the scenario file
    d = cosim.load_scenario(src).to_dict()
    del d["components"]["ctrl"]["parameters"]["G0"]
    d["components"]["ctrl"]["parameters"].update(g0_parameters(nominal_sections()))  # by hand, as before
    out = {}
    by_hand = cosim.Scenario.from_dict(d, base=src.parent)
    for key, sc in (("json", cosim.load_scenario(src)), ("params", by_hand)):
        res = run_scenario(_first_fifth_second(sc), out_dir=root / key)
        assert res.status == "ok", res.message
        out[key] = pd.read_parquet(root / key / "signals.parquet")
    out["src"], out["root"] = src, root
    return out


def test_7_controller_fmu_takes_g0_as_a_model_json_relative_to_the_scenario(fmu_g0_runs):
    import pandas as pd

    a, b = fmu_g0_runs["json"], fmu_g0_runs["params"]
    pd.testing.assert_frame_equal(a, b, check_exact=True)  # the same 13 parameters, bit for bit
    assert a["u"].abs().max() > 1.0  # the controller acted


def test_7_controller_fmu_g0_errors_name_the_absolute_path_and_the_conflict(tmp_path):
    src = _fig5_fmu_with_g0(tmp_path / "scen", "id/model.json")
    sc = cosim.load_scenario(src)
    with pytest.raises(cosim.UserError, match="tried " + str(tmp_path / "scen" / "nope.json")):
        sc.set("ctrl.G0", "nope.json")
    with pytest.raises(cosim.UserError, match="neither a plant name"):
        sc.set("ctrl.G0", "NominalPlant")
    assert sc.set("ctrl.G0", "NominalPlant3").components["ctrl"]["parameters"]["G0"] == "NominalPlant3"
    from cosim.engine.model.system import build_system

    tried = str(tmp_path / "scen" / "id" / "model.json")
    with pytest.raises(cosim.UserError, match=r"parameters.G0': model JSON file 'id/model.json' does not "
                                              r"exist: tried " + tried):
        build_system(sc)  # the scenario's own value, when the system is built (validate, run)
    _nominal_model_json(tmp_path / "scen" / "id" / "model.json")
    with pytest.raises(cosim.UserError, match="give G0 or its section parameters, not both"):
        build_system(cosim.load_scenario(src).set("ctrl.G0_num_1_0", 1.0))


def test_7_export_ssp_of_the_controller_fmu_with_g0_runs_bit_identical(fmu_g0_runs, capsys):
    import pandas as pd
    from cosim.fmus.controller_fmu import g0_parameters
    from cosim.fmus.plants import nominal_sections

    from cosim.cli import main
    from cosim.engine.run import run_scenario

    root = fmu_g0_runs["root"]
    assert main(["export-ssp", str(fmu_g0_runs["src"]), str(root / "f.ssp"), "--set", "run.stop=0.2",
                 "--set", "ctrl.t_on=0.05"]) == 0
    assert "left out" not in capsys.readouterr().err
    sc = cosim.load_scenario(root / "f.ssp")
    params = sc.components["ctrl"]["parameters"]
    assert "G0" not in params and all(params[k] == v for k, v in g0_parameters(nominal_sections()).items())
    res = run_scenario(sc, out_dir=root / "ssp")
    assert res.status == "ok", res.message
    pd.testing.assert_frame_equal(pd.read_parquet(root / "ssp/signals.parquet"), fmu_g0_runs["json"],
                                  check_exact=True)



@pytest.mark.slow
@pytest.mark.process
def test_7_controller_fmu_takes_g0_identified_into_a_run_folder_relative_to_here(tmp_path, monkeypatch):
    """[identify] then G0 = "identified" on the controller FMU, the run folder given relative to the
    current folder (not the scenario's): the identified model is found (its path is made absolute).
    Identified from 10 rad/s: 0.63 s periods (the paths are under test, not the band)."""
    monkeypatch.chdir(tmp_path)
    sc = cosim.load_scenario(ROOT / "scenarios/paper_fig5_fmu.toml")
    d = sc.to_dict()
    d["identify"] = {"plant": "plant", "input": "u", "output": "y", "order": 3, "band": [10.0, 600.0],
                     "periods": 2}
    d["components"]["ctrl"]["parameters"]["G0"] = "identified"
    d["run"]["stop"] = 0.2
    d["components"]["ctrl"]["parameters"]["t_on"] = 0.05
    res = cosim.simulate(cosim.Scenario.from_dict(d, base=sc.base), out_dir="runs/ident")
    assert res.status == "ok", res.message
    model = Path(json.loads((tmp_path / "runs/ident/run.json").read_text())["identified_model"])
    assert model.is_absolute() and model.is_file()
    import pandas as pd

    assert pd.read_parquet(tmp_path / "runs/ident/signals.parquet")["u"].abs().max() > 1.0

# --- item 8: the sweep figure, the paper criteria, the steady-state residual, one number format per column

@pytest.fixture
def saved_figures(monkeypatch):
    """Every matplotlib figure saved while the test runs (inspected after the code under test closed it)."""
    from matplotlib.figure import Figure

    saved = []
    original = Figure.savefig

    def record(self, *args, **kwargs):
        saved.append(self)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", record)
    return saved


def test_8_sweep_figure_keeps_coinciding_curves_visible_delta0_on_log_and_every_panel_labelled(tmp_path):
    """The sweep's figure is SVG (cosim.study.sweep.svg): its panels and lines are read back from it."""
    import xml.etree.ElementTree as ET

    import pandas as pd

    from cosim.study.sweep.plots import make_sweep_figures

    rows = [{"run": f"r{n}_{d}_{s}", "status": "ok", "ctrl.N": n, "ctrl.delta0": d, "dist.seed": s,
             "y_rms@before": 0.8 + 0.01 * n + 0.001 * s}  # before control: delta0 has no effect at all
            for n in (10, 20) for d in (0.01, 0.1) for s in (1, 2)]
    table = pd.DataFrame(rows)
    figs = make_sweep_figures(table, ["ctrl.N", "ctrl.delta0", "dist.seed"], tmp_path, ["y_rms@before"],
                              seed_key="dist.seed")
    assert len(figs) == 1
    root = ET.fromstring(figs[0][0].read_text())
    panels = [g for g in root.iter("{http://www.w3.org/2000/svg}g") if g.get("class") == "panel"]
    by_x = {g.get("data-xlabel").split(" ")[0]: g for g in panels}
    assert set(by_x) == {"ctrl.N", "ctrl.delta0"}
    for g in by_x.values():
        assert g.get("data-ylabel") == "y_rms@before", "every panel has a y label"
        assert "y_rms@before" in [t.text for t in g.iter("{http://www.w3.org/2000/svg}text")]
    assert by_x["ctrl.delta0"].get("data-xscale") == "log"
    lines = [e for e in by_x["ctrl.N"].iter("{http://www.w3.org/2000/svg}polyline") if e.get("data-label")]
    assert len(lines) == 2  # delta0 = 0.01 and 0.1, on the same points
    assert lines[0].get("data-points") == lines[1].get("data-points")
    styles = {e.get("data-style") for e in lines}
    assert len(styles) == 2, styles  # each its own marker, dash and size: the second does not hide the first
    assert "same as" in lines[1].get("data-label")


@pytest.fixture(scope="module")
def short_paper_run(tmp_path_factory):
    """paper_fig5 compressed into 1.2 s: control on at 0.1 s, steady [0.4, 0.8), change at 0.8 s."""
    root = tmp_path_factory.mktemp("crit")
    sc = cosim.load_scenario(ROOT / "scenarios/paper_fig5.toml")
    d = sc.to_dict()
    d["run"]["stop"] = 1.2
    d["components"]["ctrl"]["parameters"]["t_on"] = 0.1
    d["report"]["windows"] = {"before": [0.0, 0.1], "transient": [0.1, 0.4], "steady": [0.4, 0.8],
                              "after": [0.9, 1.2]}
    d["report"]["markers"] = {"control_on": 0.1, "change": 0.8}
    for k in (5, 6, 7):
        d["components"]["dist"]["parameters"][f"t_on_{k}"] = 0.8
    res = cosim.simulate(cosim.Scenario.from_dict(d, base=sc.base), out_dir=root / "fig5_short")
    assert res.status == "ok", res.message
    return res.out_dir


@pytest.mark.process
def test_8_report_has_a_pass_fail_table_against_the_papers_criteria(short_paper_run, tmp_path):
    import pandas as pd

    from cosim.study.criteria import criteria_table

    cosim.report([short_paper_run], tmp_path / "r", robustness=False, figures=False)
    md = (tmp_path / "r" / "summary.md").read_text()
    assert "## Paper criteria (pass/fail)" in md
    section = md.split("## Paper criteria (pass/fail)")[1].split("\n## ")[0]
    # recomputed from the report's own metrics.csv: the table says what the numbers say
    m = pd.read_csv(tmp_path / "r" / "metrics.csv")
    ratio = float(m[(m.window == "steady") & (m.metric == "y_rms_over_noise")]["value"].iloc[0])
    row = next(ln for ln in section.splitlines() if "y_rms_over_noise @steady" in ln)
    assert ("| pass |" in row) == (ratio <= 1.15) and f"{ratio:.4g}" in row and "Theorem 2" in row
    assert "eq. (19)" in section and "not in this run" in section  # robustness figures off: said, not faked
    assert "<h2>Paper criteria (pass/fail)</h2>" in (tmp_path / "r" / "report.html").read_text()
    # eq. (9) and eq. (8) of Theorem 1 for the theta* run, with the paper's bound and number
    fake = pd.DataFrame([
        {"run": "nk", "window": "steady", "metric": "y_peak", "value": 0.15},
        {"run": "nk", "window": "run", "metric": "bound9", "value": 0.195},
        {"run": "nk", "window": "run", "metric": "G0KDm_inf", "value": 1.2},
    ])
    t = criteria_table(fake, {"nk": "nonadaptive_known"}).set_index("source")
    assert t.loc["Theorem 1, eq. (9)", "verdict"] == "pass" and "bound9 = 0.195" in t.loc[
        "Theorem 1, eq. (9)", "threshold"]
    assert t.loc["Theorem 1, eq. (8)", "verdict"] == "FAIL"


@pytest.mark.process
def test_8_steady_state_residual_is_drawn_where_the_noise_floor_shows(short_paper_run, tmp_path,
                                                                      saved_figures):
    import pandas as pd

    from cosim.study.figures import make_figures
    from cosim.study.metrics import load_run

    run = load_run(short_paper_run)
    make_figures([run], tmp_path)
    s = pd.read_parquet(short_paper_run / "signals.parquet")
    steady = s[(s.time >= 0.4) & (s.time < 0.8)]
    y_top, noise = steady["y"].abs().max(), float(np.sqrt((steady["v"] ** 2).mean()))
    assert s["y"].abs().max() > 20 * noise  # the whole run spans the disturbance before control
    zoomed = [ax for f in saved_figures for ax in f.axes
              if ax.get_xlim() == (0.4, 0.8) and np.ptp(ax.get_ylim()) <= 3 * y_top]
    assert zoomed, [(ax.get_xlim(), ax.get_ylim()) for f in saved_figures for ax in f.axes]
    floor = [ln for ln in zoomed[0].get_lines() if np.allclose(ln.get_ydata(), noise)]
    assert floor, "the noise RMS is drawn"


def test_8_report_tables_use_one_number_format_per_column():
    import pandas as pd

    from cosim.study.report import format_headline, markdown_table

    df = pd.DataFrame({"run": ["a", "b", "c"], "min atten. steady (dB)": [60.61, 60.6, 86.5],
                       "conv. (s)": [0.098, float("nan"), 0.579], "peak u": [5321.3, 5433.0, 7254.9]})
    md = markdown_table(df, index=False)
    assert "| 60.61 |" in md and "| 60.60 |" in md and "| 86.50 |" in md
    assert "| 0.09800 |" in md and "| 0.57900 |" in md and "| 5321 |" in md and "| 7255 |" in md
    text = format_headline(df)
    assert "60.60" in text and "60.61" in text
