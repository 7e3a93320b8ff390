"""The generated step plan of paper_fig5 is a contract: a refactor must not change it.

The golden file was written from the plan before the cosim/ reorganisation.  If a
change to the plan is intended, regenerate it with
``COSIM_WRITE_GOLDEN=1 pytest tests/test_plan_golden.py`` and say why in the commit.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from cosim.engine.model.scenario import load_scenario
from cosim.engine.model.system import build_system
from cosim.engine.output.recorder import Recorder
from cosim.engine.step.plan import Plan

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = Path(__file__).with_name("golden") / "paper_fig5_plan.txt"


def _plan_source(tmp_path: Path) -> str:
    sc = load_scenario(ROOT / "scenarios" / "paper_fig5.toml")
    system = build_system(sc)
    rec = Recorder(tmp_path / "signals.parquet", list(sc.data["record"]))
    try:
        for c in system.fmus().values():
            c.instantiate(sc.run["start"], sc.run["stop"])
        plan = Plan(system, rec)
        plan.bind()
        # addresses of ctypes objects differ per process: keep only the structure
        return re.sub(r"0x[0-9a-f]+", "0x?", plan.source)
    finally:
        rec.close()
        system.free()


def test_paper_fig5_plan_source_unchanged(tmp_path):
    src = _plan_source(tmp_path)
    if os.environ.get("COSIM_WRITE_GOLDEN"):
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(src)
    assert src == GOLDEN.read_text(), "the generated step plan of paper_fig5 changed"
