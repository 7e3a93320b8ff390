"""The project installs as a wheel and runs its shipped studies from any folder.

``pip install`` of the project (a wheel built from a copy of the tree, not an
editable install) into a fresh virtual environment; the dependencies are
taken from this environment through a ``.pth`` line so nothing is downloaded
again, but ``cosim`` (with ``cosim.controller``, ``cosim.fmus`` and ``cosim.scenarios``) comes
from the wheel only: the test asserts that the checkout is not on ``sys.path``.  The empty
folder holds a ``controller.py``, ``fmus.py``, ``scenarios.py`` and ``benchmarks.py`` that raise
on import, as a user's own files of those names would: nothing we install may be shadowed.  From
an empty folder, ``cosim examples`` copies the shipped scenarios, ``cosim
validate`` and ``cosim run`` use them (the FMUs are built on first use, inside
the new environment), and the run is bit-identical to the same run from the
checkout.  About a minute, most of it building the FMUs.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

import cosim

ROOT = Path(__file__).resolve().parents[1]
_IGNORE = shutil.ignore_patterns(".venv", ".git", "_build", "__pycache__", "runs", "report", "build",
                                 "*.egg-info", "*.so", "*.o", "*.fmu", ".pytest_cache", ".ruff_cache")


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    p = subprocess.run(cmd, capture_output=True, text=True, **kw)
    assert p.returncode == 0, f"{' '.join(map(str, cmd))}\n{p.stdout}\n{p.stderr}"
    return p


@pytest.mark.process
def test_wheel_in_a_fresh_venv_runs_the_shipped_scenarios_from_an_empty_folder(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=_IGNORE)
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path / "dist"), str(src)])
    wheel = next((tmp_path / "dist").glob("jitter_cosim-*.whl"))
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)])
    py = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index", "-q",
          str(wheel)])
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"])
                .stdout.strip())
    # the dependencies (numpy, fmpy, ...) from this environment, after the wheel's own packages
    (site / "zz_test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")

    empty = tmp_path / "empty"
    empty.mkdir()
    for name in ("controller", "fmus", "scenarios", "benchmarks"):
        (empty / f"{name}.py").write_text(f"raise ImportError('the user\\'s own {name}.py was imported')\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    where = _run([str(py), "-c", "import json, sys, cosim, cosim.controller as controller\n"
                  "import cosim.fmus as fmus\n"
                  "import cosim.scenarios as scenarios\n"
                  "from cosim.study.paper import scenario_path\n"
                  "print(json.dumps({'files': [m.__file__ for m in (cosim, controller, fmus, scenarios)],"
                  " 'path': sys.path, 'paper': str(scenario_path('paper_fig5')),"
                  " 'version': cosim.__version__}))"], cwd=empty, env=env)
    info = json.loads(where.stdout)
    assert all(f.startswith(str(site)) for f in info["files"]), info["files"]
    assert info["paper"].startswith(str(site)) and Path(info["paper"]).is_file()
    assert not any(p and Path(p).resolve() in (ROOT, src) for p in info["path"]), info["path"]
    assert info["version"] != "0+unknown"
    assert not any((site / n).exists() for n in ("controller", "fmus", "scenarios", "benchmarks"))
    pkg = site / "cosim"
    assert (pkg / "scenarios" / "thirdparty" / "build.py").is_file()  # cosim paper's vendor plant
    assert (pkg / "fmus" / "c" / "lti_model.c").is_file() and (pkg / "engine" / "step" / "c").is_dir()

    cli = str(venv / "bin" / "cosim")
    p = _run([cli, "examples", "ex"], cwd=empty, env=env)
    assert "paper_fig5.toml" in p.stdout
    _run([cli, "validate", "ex/paper_fig5.toml"], cwd=empty, env=env)
    p = _run([cli, "run", "ex/paper_fig5.toml", "--set", "run.stop=0.1", "--set", "ctrl.t_on=0.02",
              "--out", "r", "--no-progress"], cwd=empty, env=env)
    assert p.stdout.startswith("ok: paper_fig5, 1000 steps"), p.stdout
    assert (pkg / "fmus" / "_build" / "fmi2_cs" / "BeamPlant19.fmu").is_file()  # built on first use, there

    # bring your own plant, as the README says, in the folder `cosim examples` wrote (issue 25)
    ex = empty / "ex"
    _run([str(venv / "bin" / "python"), "thirdparty/build.py"], cwd=ex, env=env)
    _run([cli, "identify", "thirdparty/VendorPlant.fmu", "--input", "cmd", "--output", "los_x",
          "--order", "3", "--band", "1:600", "--out", "runs/id"], cwd=ex, env=env)
    text = (ex / "thirdparty_plant.toml").read_text()
    (ex / "my.toml").write_text(text.replace('G0 = "NominalPlant3"', 'G0 = "runs/id/model.json"'))
    _run([cli, "validate", "my.toml"], cwd=ex, env=env)
    p = _run([cli, "run", "my.toml", "--set", "run.stop=2", "--no-progress"], cwd=ex, env=env)
    assert p.stdout.startswith("ok: my, 20000 steps"), p.stdout
    _run([cli, "report", "runs/my", "--no-robustness"], cwd=ex, env=env)
    assert (ex / "runs" / "report" / "report.html").is_file()

    # the same run from the checkout: bit-identical
    sc = cosim.load_scenario(ROOT / "scenarios" / "paper_fig5.toml")
    sc = sc.set("run.stop", 0.1).set("ctrl.t_on", 0.02)
    res = cosim.simulate(sc, out_dir=tmp_path / "checkout")
    assert res.status == "ok"
    assert cosim.read_signals(empty / "r").equals(res.signals())
