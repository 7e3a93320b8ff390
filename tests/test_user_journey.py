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

import pytest

import cosim

ROOT = Path(__file__).resolve().parent.parent


def _cosim(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600)


# --- item 1: one rule for relative paths; `cosim examples` gives the templates -------------------------

def test_1_examples_copy_the_bring_your_own_plant_templates_first(tmp_path):
    p = _cosim("examples", "ex", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    listed = [Path(line).relative_to("ex").as_posix() for line in p.stdout.splitlines()
              if line.startswith("ex/")]
    assert listed[:3] == ["thirdparty_plant.toml", "thirdparty_identified.toml", "paper_fig5_fmu.toml"]
    assert (tmp_path / "ex/thirdparty/build.py").is_file()
    assert (tmp_path / "ex/thirdparty/vendor_plant.py").is_file()
    assert "thirdparty_plant.toml" in p.stdout.splitlines()[-1]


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


def test_1_a_missing_fmu_file_names_the_absolute_path_tried(tmp_path):
    text = (ROOT / "scenarios/thirdparty_plant.toml").read_text()
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub/my.toml").write_text(text)
    p = _cosim("validate", "sub/my.toml", cwd=tmp_path)
    assert p.returncode == 2
    assert str(tmp_path / "sub" / "thirdparty" / "VendorPlant.fmu") in p.stderr, p.stderr
