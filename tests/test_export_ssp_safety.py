"""Issue 24 item 14 (the export-ssp part): ``cosim export-ssp`` never writes its package over what the
scenario reads.

``cosim export-ssp s.toml s.toml`` used to replace the scenario with a zip (exit 0), and the same with
one of the scenario's own FMUs, its model JSON or a user block's module as the output.  Now each exits
2 with a message naming the file, and the file is unchanged; a folder as the output is refused the same
way.  Real files, real FMUs, the real CLI (``cosim.cli.main`` in this process: the thing under test is
the file handling, not the process boundary; one test runs the command as a process for the exit code).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cosim import fmus
from cosim.cli import main

ROOT = Path(__file__).resolve().parent.parent

SCENARIO = """
[run]
stop = 0.01
step = 1e-4

[components.plant]
fmu = "plant.fmu"

[components.ctrl]
block = "AdaptiveController"
parameters = { G0 = "g0.json", N = 5, t_on = 0.0 }

[components.gain]
block = "myblocks:Twice"

[[connections]]
from = "ctrl.u"
to = "plant.u"

[[connections]]
from = "plant.y"
to = "gain.x"

[[connections]]
from = "gain.y"
to = "ctrl.y"

[record]
y = "plant.y"
"""

BLOCK = '''
class Twice:
    inputs = ("x",)
    outputs = ("y",)

    def __init__(self, h):
        self.h = h

    def step(self, t, inputs):
        return {"y": 2.0 * inputs["x"]}
'''


@pytest.fixture
def study(tmp_path):
    """A scenario folder: the TOML, a copy of the plant FMU, the model JSON of G0 and a block module."""
    from cosim.fmus.plants import nominal_sections

    shutil.copy(fmus.fmu_path("BeamPlant19", 2), tmp_path / "plant.fmu")
    (tmp_path / "g0.json").write_text(json.dumps(
        {"sections": [{"num": list(s.num), "den": list(s.den)} for s in nominal_sections()]}))
    (tmp_path / "myblocks.py").write_text(BLOCK)
    (tmp_path / "s.toml").write_text(SCENARIO)
    return tmp_path


def _contents(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


@pytest.mark.parametrize("target, what", [
    ("s.toml", "the scenario itself"),
    ("plant.fmu", "the FMU of [components.plant]"),
    ("g0.json", "components.ctrl.parameters.G0 = 'g0.json'"),
    ("myblocks.py", "the module of components.gain.block"),
])
def test_export_over_a_file_the_scenario_reads_exits_2_and_keeps_it(study, capsys, target, what):
    before = _contents(study)
    assert main(["export-ssp", str(study / "s.toml"), str(study / target)]) == 2
    err = capsys.readouterr().err
    assert str((study / target).resolve()) in err and what in err, err
    assert "Traceback" not in err
    assert _contents(study) == before  # nothing replaced, nothing left beside it
    assert not list(study.glob("*.part"))


def test_export_through_a_symlink_to_the_scenario_is_refused(study, capsys):
    (study / "link.ssp").symlink_to(study / "s.toml")
    before = (study / "s.toml").read_bytes()
    assert main(["export-ssp", str(study / "s.toml"), str(study / "link.ssp")]) == 2
    assert "the scenario itself" in capsys.readouterr().err
    assert (study / "s.toml").read_bytes() == before


def test_export_of_an_ssp_onto_itself_is_refused(study, capsys):
    (study / "s.toml").write_text(SCENARIO.replace('[components.gain]\nblock = "myblocks:Twice"\n', "")
                                  .replace('to = "gain.x"', 'to = "ctrl.y"')
                                  .replace('[[connections]]\nfrom = "gain.y"\nto = "ctrl.y"\n', ""))
    assert main(["export-ssp", str(study / "s.toml"), str(study / "a.ssp")]) == 0
    capsys.readouterr()
    before = (study / "a.ssp").read_bytes()
    assert main(["export-ssp", str(study / "a.ssp"), str(study / "a.ssp")]) == 2
    assert "the scenario itself" in capsys.readouterr().err
    assert (study / "a.ssp").read_bytes() == before
    assert main(["export-ssp", str(study / "a.ssp"), str(study / "b.ssp")]) == 0  # elsewhere: fine


def test_export_into_a_folder_is_refused(study, capsys):
    (study / "out").mkdir()
    assert main(["export-ssp", str(study / "s.toml"), str(study / "out")]) == 2
    err = capsys.readouterr().err
    assert "is a folder" in err and "Traceback" not in err


@pytest.mark.process
def test_cosim_export_ssp_onto_the_scenario_exits_2_as_a_process(study):
    before = (study / "s.toml").read_bytes()
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "export-ssp", "s.toml", "s.toml"], cwd=study,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2, p.stdout + p.stderr
    assert str(study / "s.toml") in p.stderr and "Traceback" not in p.stderr
    assert (study / "s.toml").read_bytes() == before
