"""The two-axis scenario with a vendor's FMI 3 tip/tilt FMU (pythonfmu3), mapped names, typed status outputs.

``tests/vendor2x2/TipTiltVendor.py`` is built with pythonfmu3 here (not by our generator): inputs
``cmd_tip``/``cmd_tilt``, outputs ``los_tip``/``los_tilt``, an Int32 ``status_code`` and a Boolean
``overrange``.  ``scenarios/two_axis_coupled.toml`` runs on it with only [components.plant]
changed (fmu path, inputs/outputs name maps, the vendor's own parameters) and the two status
outputs recorded.  The Python-stepped FMU is slow (~0.25 ms per step), so control starts at 0.5 s
and the run is 3 s; the coupled law must bring both axes to the noise over [1.5, 3] s.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parent.parent

pytest.importorskip("pythonfmu3")


@pytest.fixture(scope="module")
def vendor_fmu(tmp_path_factory) -> Path:
    from fmpy.validation import validate_fmu
    from pythonfmu3.builder import FmuBuilder

    out = tmp_path_factory.mktemp("vendor2x2")
    fmu = Path(FmuBuilder.build_FMU(ROOT / "tests" / "vendor2x2" / "TipTiltVendor.py", dest=out))
    assert validate_fmu(str(fmu)) == []
    return fmu


@pytest.mark.process
def test_coupled_scenario_runs_on_a_vendor_fmi3_fmu_with_status_outputs(vendor_fmu, tmp_path):
    text = (ROOT / "scenarios" / "two_axis_coupled.toml").read_text()
    plant_old = text[text.index("[components.plant]"):text.index("[components.dist_x]")]
    plant_new = (f'[components.plant]\nfmu = "{vendor_fmu}"\n'
                 'inputs = { u_x = "cmd_tip", u_y = "cmd_tilt" }\n'
                 'outputs = { y_x = "los_tip", y_y = "los_tilt" }\n\n'
                 "[components.plant.parameters]\ncoupling = 0.15\ncmd_limit = 3000.0\nlos_limit = 2.0\n\n")
    text = text.replace(plant_old, plant_new).replace(
        "[report]", 'status = "plant.status_code"\noverrange = "plant.overrange"\n\n[report]')
    scen = tmp_path / "two_axis_vendor.toml"
    scen.write_text(text)
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(scen), "--out", str(out),
                           "--no-progress", "--set", "run.stop=3.0", "--set", "ctrl.t_on=0.5"],
                          cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    d = pd.read_parquet(out / "signals.parquet")
    assert d["status"].dtype == np.int64 and d["overrange"].dtype == bool
    t = d["time"].to_numpy()
    late = (t >= 1.5) & (t < 3.0)
    for a in "xy":
        y, v = d[f"y_{a}"].to_numpy(), d[f"v_{a}"].to_numpy()
        r = np.sqrt(np.mean(y[late] ** 2)) / np.sqrt(np.mean(v**2))
        assert r <= 1.02, f"axis {a}: RMS(y)/noise over [1.5, 3] s = {r:.4f}"   # measured 1.003 / 1.006
    # the Int32 status is the vendor's flag for the command held over the previous step
    u = np.maximum(np.abs(d["u_x"].to_numpy()), np.abs(d["u_y"].to_numpy()))
    np.testing.assert_array_equal(d["status"].to_numpy()[1:], (u[:-1] > 3000.0).astype(np.int64))
    assert d["status"].any() and not d["status"].all() and d["overrange"].any()
