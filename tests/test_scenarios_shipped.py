"""The scenario files we ship are valid, and the identify-then-control example works end to end.

Every ``scenarios/*.toml`` that is a scenario (not a sweep) passes ``cosim validate`` through the
real CLI, FMUs loaded.  ``thirdparty_identified.toml`` is run (shortened to 8 s) through ``cosim run``:
the vendor FMU is identified first, and the adaptive loop with the identified G0 must bring y down
to the noise, judged from the recorded signals.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = sorted(p for p in (ROOT / "scenarios").glob("*.toml") if not p.name.startswith("sweep_"))


def _cosim(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)


@pytest.fixture(scope="module", autouse=True)
def vendor_fmu():
    """The third-party scenarios reference the pythonfmu vendor plant: build it (cached)."""
    spec = importlib.util.spec_from_file_location("_vendor", ROOT / "scenarios" / "thirdparty" / "build.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.build_vendor_fmu()


@pytest.mark.process
@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_shipped_scenario_validates(path):
    p = _cosim("validate", str(path))
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("ok:")


@pytest.mark.process
def test_identify_then_control_the_vendor_plant(tmp_path):
    out = tmp_path / "run"
    p = _cosim("run", "scenarios/thirdparty_identified.toml", "--set", "run.stop=8", "--out", str(out),
               "--no-progress")
    assert p.returncode == 0, p.stderr
    model = json.loads((out / "identify" / "model.json").read_text())
    assert len(model["poles"]) == 3 and all(re < 0 for re, _ in model["poles"])  # [re, im] pairs, stable
    s = pd.read_parquet(out / "signals.parquet")
    t, y, v = s["time"].to_numpy(), s["y"].to_numpy(), s["v"].to_numpy()
    before, steady = (t < 5.0), (t >= 6.5)
    noise = np.sqrt(np.mean(v[steady] ** 2))
    assert np.sqrt(np.mean(y[before] ** 2)) > 20 * noise     # the jitter before control is on
    assert np.sqrt(np.mean(y[steady] ** 2)) <= 1.15 * noise  # rejected down to the noise floor
