"""A Model-Exchange FMU whose initialization fails prints cosim's message only (issue 12).

fmpy's CVodeSolver reads the states before it creates the solver; when that read fails its
``__del__`` used to print "AttributeError: 'CVodeSolver' object has no attribute 'cvode_mem'"
after cosim's own message.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.process
def test_failed_me_initialization_prints_no_solver_traceback():
    code = textwrap.dedent("""
        import gc
        from cosim import fmus
        from fmpy.fmi2 import FMU2Model
        from cosim.engine.fmi.archive import check_fmu_archive
        from cosim.engine.errors import SimulationError
        from cosim.engine.fmi.fmu import FMUComponent

        def refuse(self, *args):
            raise Exception("fmi2GetContinuousStates failed with status 3 (error).")

        FMU2Model.getContinuousStates = refuse  # the FMU refuses to give its states
        info = check_fmu_archive(fmus.fmu_path("NominalPlant3", fmi_version=2, kind="me"))
        c = FMUComponent("plant", info, "me")
        try:
            c.instantiate(0.0, 1.0)
        except SimulationError as exc:
            print("message:", exc)
        gc.collect()
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert "message: component 'plant': initialization failed" in r.stdout, r.stdout + r.stderr
    assert "cvode_mem" not in r.stderr and "Exception ignored" not in r.stderr, r.stderr
