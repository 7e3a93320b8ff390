"""Native code outside a run (a report's Fig. 2 markers) runs in a supervised child, never the caller.

``call_isolated`` is to one function call what ``run_isolated`` is to a scenario: the report's Bode
plot steps BeamPlant19 and NominalPlant3 through it, so their shared libraries are never loaded into
the process writing the report, and a call whose native code crashes or raises ends the child only.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.engine.errors import SimulationError, UserError
from cosim.engine.process.isolate import call_isolated

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.process


def test_a_call_returns_its_value_from_the_child():
    got = call_isolated("numpy:arange", 5, what="counting")
    assert np.array_equal(got, np.arange(5))


def test_a_segfault_in_the_call_is_a_simulation_error_naming_what_it_did():
    # ctypes.string_at(0) reads address 0: SIGSEGV in native code, in the child
    with pytest.raises(SimulationError, match=r"native code crashed the process \(SIGSEGV\) while reading 0"):
        call_isolated("ctypes:string_at", 0, what="reading 0")
    assert call_isolated("math:hypot", 3.0, 4.0, what="after a crash") == 5.0  # the caller goes on


def test_the_calls_errors_come_back_as_the_callers(tmp_path):
    with pytest.raises(SimulationError, match=r"(?s)failed while parsing: .*ValueError"):
        call_isolated("builtins:int", "ten", what="parsing")
    with pytest.raises(UserError, match="nope.toml"):   # bad input stays exit 2, as in process
        call_isolated("cosim:load_scenario", str(tmp_path / "nope.toml"), what="loading")
    with pytest.raises(SimulationError, match=r"timed out after 0.5 s while sleeping"):
        call_isolated("time:sleep", 30, what="sleeping", timeout=0.5)


def test_the_report_measures_fig2_without_loading_an_fmu_into_its_process(tmp_path):
    """Before, ``cosim report`` of a Fig. 5 run stepped both FMUs in its own process (fmpy loaded
    their shared libraries there) for the Bode plot's markers."""
    code = f"""
import json, os, shutil, sys
from pathlib import Path
opened = []  # what this process dlopens: fmpy frees an FMU's library after use, so maps cannot tell
sys.addaudithook(lambda event, args: opened.append(str(args[0])) if event == "ctypes.dlopen" else None)
import matplotlib; matplotlib.use("Agg")
from cosim.fmus.build import fmu_path
from cosim.study.figures import plot_bode
kept_in = fmu_path("BeamPlant19").parent.parent / "measured"
shutil.rmtree(kept_in, ignore_errors=True)  # measure afresh
fig = plot_bode(Path({str(tmp_path / "bode.png")!r}))
fmus = [name for name in opened if "BeamPlant19" in name or "NominalPlant3" in name]
kept = sorted(p.name.split("_")[0] for p in kept_in.glob("*.npy"))
print(json.dumps([fig.path.stat().st_size, fmus, kept]))
"""
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    size, fmus, kept = json.loads(res.stdout.strip().splitlines()[-1])
    assert size > 20000 and fmus == []
    assert {"BeamPlant19", "NominalPlant3"} <= set(kept)   # measured in the child, kept for the next report
