"""The build: valid FMUs (fmpy.validate_fmu), no-op when current, reproducible, rebuildable from sources."""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import control
import numpy as np
import pytest
from cosim.fmus import package
from cosim.fmus.build import spec, target_path, targets
from cosim.fmus.lti import build_lti_fmu
from cosim.fmus.plants import beam_sections
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from cosim import fmus


@pytest.mark.parametrize("target", targets(), ids=lambda t: f"{t[0]}-fmi{t[1]}-{t[2]}")
def test_validate_fmu_reports_nothing(built_fmus, target):
    assert validate_fmu(str(built_fmus[target])) == []


@pytest.mark.process
def test_build_is_a_noop_when_current(built_fmus):
    results = fmus.build_all()
    assert [compiled for _, compiled in results] == [False] * len(results)
    assert fmus.fmu_path("BeamPlant19") == target_path("BeamPlant19", 2, "cs")


def test_unknown_names_are_clear_errors():
    with pytest.raises(ValueError, match="unknown FMU 'Beam'"):
        fmus.fmu_path("Beam")
    with pytest.raises(ValueError, match="not built for fmi_version=2, kind='me'"):
        fmus.fmu_path("Disturbance", 2, "me")


def test_model_description_declares_interface(built_fmus):
    md = read_model_description(str(built_fmus[("BeamPlant19", 2, "cs")]))
    v = {x.name: x for x in md.modelVariables}
    assert v["u"].causality == "input" and v["y"].causality == "output"
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canHandleVariableCommunicationStepSize
    assert md.generationTool and md.generationDateAndTime and float(md.defaultExperiment.stepSize) == 1e-4
    # G0 is biproper (D = 0.0018 != 0): y depends directly on u
    assert [d.name for d in md.outputs[0].dependencies] == ["u"]
    md3 = read_model_description(str(built_fmus[("Disturbance", 3, "cs")]))
    v3 = {x.name: x for x in md3.modelVariables}
    assert v3["v0"].min == "0.0" and v3["omega_7"].unit == "rad/s" and v3["seed"].type == "Int32"
    assert v3["a_16"].variability == "tunable" and v3["t_off_3"].start == "1e+30"


@pytest.mark.process
def test_strictly_proper_model_has_no_feedthrough(tmp_path):
    path = build_lti_fmu(control.tf([100.0], [1.0, 100.0]), tmp_path / "Lag.fmu", name="Lag")
    md = read_model_description(str(path))
    assert md.outputs[0].dependencies == []
    assert validate_fmu(str(path)) == []


@pytest.mark.process
def test_archive_carries_sources_and_rebuilds_from_them(tmp_path, built_fmus):
    for version in (2, 3):
        path = built_fmus[("BeamPlant19", version, "cs")]
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
            z.extractall(tmp_path / f"v{version}")
        src = tmp_path / f"v{version}" / "sources"
        if version == 3:
            text = (src / "buildDescription.xml").read_text()
            files = [line.split('"')[1] for line in text.splitlines() if "<SourceFile " in line]
        else:
            with zipfile.ZipFile(path) as z:
                text = z.read("modelDescription.xml").decode()
            files = [line.split('"')[1] for line in text.splitlines() if "<File " in line]
        assert "lti_model.c" in files and f"fmi{version}Functions.h" in [n.split("/")[-1] for n in names]
        out = tmp_path / f"rebuilt{version}.so"
        subprocess.run(["cc", "-shared", "-fPIC", "-O2", f"-I{src}", *[str(src / f) for f in files],
                        "-o", str(out), "-lm"], check=True)
        syms = subprocess.run(["nm", "-D", str(out)], capture_output=True, text=True).stdout
        assert f"fmi{version}DoStep" in syms


def test_archives_are_reproducible(tmp_path):
    s = spec("NominalPlant3", 3, "cs")
    package.build(s, tmp_path / "a.fmu", force=True)
    package.build(s, tmp_path / "b.fmu", force=True)
    assert (tmp_path / "a.fmu").read_bytes() == (tmp_path / "b.fmu").read_bytes()


@pytest.mark.process
def test_build_lti_fmu_from_sections_is_cached_by_content(tmp_path):
    moved = beam_sections(mode_scale=0.8)
    p1 = build_lti_fmu(moved, name="BeamMoved")
    mtime = p1.stat().st_mtime_ns
    assert build_lti_fmu(beam_sections(mode_scale=0.8), name="BeamMoved") == p1
    assert p1.stat().st_mtime_ns == mtime                      # reused, not rebuilt
    p2 = build_lti_fmu(beam_sections(mode_scale=0.9), name="BeamMoved")
    assert p2 != p1
    out = build_lti_fmu(moved, tmp_path / "x" / "Moved.fmu", name="BeamMoved", fmi_version=3)
    assert out.is_file() and validate_fmu(str(out)) == []


@pytest.mark.process
def test_bad_models_are_rejected_with_a_clear_message():
    with pytest.raises(ValueError, match="SISO"):
        build_lti_fmu(control.ss(np.eye(2) * -1, np.eye(2), np.eye(2), np.zeros((2, 2))))
    with pytest.raises(ValueError, match="continuous time"):
        build_lti_fmu(control.tf([1.0], [1.0, 0.5], 0.1))
    with pytest.raises(ValueError, match="C identifier"):
        build_lti_fmu(control.tf([1.0], [1.0, 1.0]), name="my plant")


@pytest.mark.process
def test_cli_build_is_a_noop_in_a_real_process(built_fmus):
    import sys

    res = subprocess.run([sys.executable, "-m", "fmus", "build"], capture_output=True, text=True, check=True,
                         cwd=Path(fmus.__file__).resolve().parent.parent)
    assert f"0 of {len(built_fmus)} FMUs compiled" in res.stdout
