"""A sweep's keys are checked against the base scenario before any run (cosim.study.sweep.check).

Real FMU archives (their modelDescription.xml), real block and controller
classes, the real ``cosim sweep`` command: a misspelt key stops the study
with exit 2 before its folder, let alone a run folder, exists.
"""

from __future__ import annotations

import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from cosim import fmus
from cosim.engine.errors import UserError
from cosim.engine.model.scenario import load_scenario
from cosim.study.sweep import Sweep, expand, load_sweep, run_sweep
from cosim.study.sweep.check import block_parameters, check_sweep

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"


def _sweep(**d) -> Sweep:
    d.setdefault("base", "paper_fig5.toml")
    return Sweep.from_dict(d, source="study.toml", root=SCEN)


RANDOM = {"samples": 3, "seed": 1}


@pytest.mark.parametrize(
    ("d", "needles"),
    [
        # FMU variable (Disturbance's modelDescription.xml), in [grid]
        ({"grid": {"dist.omgea_1": [37.3, 41.0]}}, ["[grid] 'dist.omgea_1'", "Disturbance.fmu", "'omega_1'"]),
        # controller keyword (AdaptiveController's signature), in [[zip]]
        (
            {"zip": [{"ctrl.Nq": [10, 20], "ctrl.lam": [300.0, 600.0]}]},
            ["[zip #1] 'ctrl.Nq'", "did you mean 'N'"],
        ),
        # block constructor parameter (Sum), in [fixed]
        ({"fixed": {"meas.sings": [1.0, -1.0]}}, ["[fixed] 'meas.sings'", "block Sum", "'signs'"]),
        # unknown component, in [[random]]
        (
            {"random": [{**RANDOM, "ctlr.delta0": {"uniform": [0.01, 0.1]}}]},
            ["[random #1] 'ctlr.delta0'", "no component 'ctlr'", "'ctrl'"],
        ),
        # the seeds key
        ({"seeds": {"key": "dist.sead", "values": [1, 2]}}, ["[seeds] 'dist.sead'", "'seed'"]),
        # a run key
        ({"fixed": {"run.stpo": 1.0}}, ["[fixed] 'run.stpo'", "'stop'"]),
        # a variable that exists but cannot be set (an output), and a value of the wrong type
        ({"grid": {"dist.d": [0.0]}}, ["[grid] 'dist.d' = 0.0", "causality output"]),
        ({"zip": [{"dist.seed": [1.5, 2.5]}]}, ["[zip #1] 'dist.seed' = 1.5", "must be an integer"]),
        # a misspelt built-in FMU and a misspelt plant variant argument
        (
            {"grid": {"plant.fmu": ["BeamPlant19", "NominalPlnt3"]}},
            ["'plant.fmu' = 'NominalPlnt3'", "'NominalPlant3'"],
        ),
        ({"grid": {"plant.fmu": ["BeamPlant19@mode_scle=0.8"]}}, ["[grid] 'plant.fmu'", "mode_scale"]),
    ],
)
def test_misspelt_keys_are_refused_with_file_table_key_and_suggestion(d, needles):
    sweep = _sweep(**d)
    with pytest.raises(UserError) as exc:
        check_sweep(sweep, load_scenario(sweep.base))
    msg = str(exc.value)
    assert msg.startswith("study.toml: ")
    for needle in needles:
        assert needle in msg, msg


def test_a_parameter_must_exist_in_every_definition_a_run_gives_its_component():
    """Swapping what a component is: the parameter is looked up in each FMU / class a run uses."""
    # v0 is a Disturbance parameter; in the second run "dist" is the NominalPlant3 FMU, which has none
    sweep = _sweep(zip=[{"dist.fmu": ["Disturbance", "NominalPlant3"]}], fixed={"dist.v0": 0.02})
    with pytest.raises(UserError, match=r"\[fixed\] 'dist.v0': component 'dist' \(FMU NominalPlant3.fmu\)"):
        check_sweep(sweep, load_scenario(sweep.base))
    # P0 is an AdaptiveController keyword that FixedController does not take
    sweep = _sweep(grid={"ctrl.block": ["AdaptiveController", "FixedController"], "ctrl.P0": [1e3, 1e6]})
    with pytest.raises(UserError, match=r"\[grid\] 'ctrl.P0': component 'ctrl' \(FixedController\)"):
        check_sweep(sweep, load_scenario(sweep.base))
    # a plant variant has the variables of the built-in it varies: u is an input, set before the run
    ok = _sweep(grid={"plant.fmu": ["BeamPlant19@mode_scale=0.8", "NominalPlant3"], "plant.u": [0.0]})
    check_sweep(ok, load_scenario(ok.base))
    bad = _sweep(grid={"plant.fmu": ["BeamPlant19@mode_scale=0.8"], "plant.gain": [1.0]})
    with pytest.raises(UserError, match=r"'plant.gain': component 'plant' \(FMU BeamPlant19.fmu\) has no"):
        check_sweep(bad, load_scenario(bad.base))


def test_valid_sweeps_pass_quickly():
    """Shipped sweeps, plant variants, an FMU by path, run keys: accepted, in well under a second each."""
    nominal = str(fmus.fmu_path("NominalPlant3"))
    for sweep in (
        load_sweep(SCEN / "sweep_small.toml"),
        load_sweep(SCEN / "sweep_parameters.toml"),
        _sweep(
            fixed={"run.stop": 0.2, "ctrl.t_on": 0.1, "dist.t_on_5": 0.1},
            zip=[
                {
                    "plant.fmu": ["BeamPlant19", nominal, "BeamPlant19@mode_scale=0.8"],
                    "dist.v0": [0.0, 0.1, 0.2],
                }
            ],
            random=[
                {**RANDOM, "ctrl.delta0": {"log_uniform": [1e-3, 1e-1]}, "dist.seed": {"int_uniform": [1, 9]}}
            ],
        ),
    ):
        base = load_scenario(sweep.base)
        check_sweep(sweep, base)  # imports the controller package once
        tic = time.perf_counter()
        check_sweep(sweep, base)
        assert time.perf_counter() - tic < 1.0  # not a benchmark: a guard against checking per run


def test_the_check_reads_the_xml_only_never_the_binary(tmp_path):
    """A Disturbance FMU whose shared library is garbage: loading it fails, checking its names does not."""
    src = fmus.fmu_path("Disturbance")
    broken = tmp_path / "BrokenDisturbance.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            zout.writestr(item, b"not a shared library" if item.filename.endswith(".so") else data)
    sweep = _sweep(fixed={"dist.fmu": str(broken)}, grid={"dist.v0": [0.01, 0.02], "dist.omega_1": [37.3]})
    check_sweep(sweep, load_scenario(sweep.base))
    bad = _sweep(fixed={"dist.fmu": str(broken)}, grid={"dist.noise_perod": [1e-4]})
    with pytest.raises(
        UserError, match=r"'dist.noise_perod': component 'dist' \(FMU BrokenDisturbance.fmu\).*'noise_period'"
    ):
        check_sweep(bad, load_scenario(bad.base))


def test_block_parameters_mirror_the_constructors():
    assert block_parameters("Sum") == ("block Sum", ["signs"])
    label, names = block_parameters("AdaptiveController")
    assert label == "AdaptiveController" and {"G0", "h", "N", "lam", "delta0", "P0", "t_on"} <= set(names)
    assert block_parameters("cosim.engine.model.blocks:Gain")[1] == ["k"]
    # what cannot be looked at here is left to the run (which reports it with its own message)
    assert block_parameters("no_such_module_xyz:Block")[1] is None
    assert block_parameters("Nonsense")[1] is None


@pytest.mark.process
def test_a_bad_key_stops_before_the_study_folder_exists(tmp_path):
    out = tmp_path / "study"
    for d in (
        {"grid": {"dist.omgea_1": [1.0, 2.0]}},
        {"grid": {"ctrl.Nq": [10, 20]}},
        {"fixed": {"meas.sings": [1.0, 1.0]}},
        {"grid": {"ctlr.N": [10, 20]}},
    ):
        with pytest.raises(UserError):
            run_sweep(_sweep(**d), out, workers=1, progress=False)
        with pytest.raises(UserError):
            expand(_sweep(**d), out)
        assert not out.exists()


@pytest.mark.process
def test_cli_misspelt_parameter_exits_2_without_traceback_or_run_folder(tmp_path):
    study = tmp_path / "bad.toml"
    study.write_text(f'base = "{SCEN / "paper_fig5.toml"}"\n[grid]\n"dist.omgea_1" = [37.3, 41.0]\n')
    out = tmp_path / "out"
    res = subprocess.run(
        [sys.executable, "-m", "cosim.cli", "sweep", str(study), "--out", str(out), "--no-progress"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2, res.stderr
    assert f"{study}: [grid] 'dist.omgea_1'" in res.stderr and "did you mean 'omega_1'?" in res.stderr
    assert "Traceback" not in res.stderr
    assert not out.exists()


def test_user_block_parameters_are_read_without_running_the_module(tmp_path):
    """The sweep's check reads a user block's constructor from source: its module's code never runs."""
    marker = tmp_path / "ran"
    (tmp_path / "myblk.py").write_text(
        "import pathlib\n"
        f"pathlib.Path({str(marker)!r}).write_text('module code ran')\n"
        "class Blk:\n"
        "    inputs = ('in',)\n"
        "    outputs = ('out',)\n"
        "    def __init__(self, h, gain=1.0, *, offset=0.0):\n"
        "        pass\n"
        "class Open:\n"
        "    def __init__(self, **kw):\n"
        "        pass\n"
    )
    assert block_parameters("myblk:Blk", [tmp_path]) == ("myblk:Blk", ["h", "gain", "offset"])
    assert block_parameters("myblk:Open", [tmp_path])[1] is None  # **kwargs: any name
    assert block_parameters("myblk:Missing", [tmp_path])[1] is None
    assert not marker.exists()
