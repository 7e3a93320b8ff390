"""Importing the engine, parsing, validating and running paper_fig5 load no heavy library (issue 22).

Plotting (matplotlib), the theta* design's solver (cvxpy), the JIT (numba),
tables (pandas), sweeps (dask), scipy and python-control
cost seconds to import and are needed by reports, figures, sweeps and the
design only.  Each check runs in a fresh interpreter (this test process has
imported them all long ago); the run's child lists its modules through
``COSIM_TRACE_IMPORTS``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper_fig5.toml"
#: what none of those steps may load
#: (scipy itself too: the run's ZOH is numpy's, controller.expm; importing scipy.linalg cost a
#: quarter of a run's start)
HEAVY = ("matplotlib", "cvxpy", "numba", "pandas", "dask", "scipy", "control")

_STEPS = f"""
import json, sys
HEAVY = {HEAVY!r}
def heavy():
    return sorted(m for m in HEAVY if m in sys.modules)
out = {{}}
import cosim
out["import cosim"] = heavy()
sc = cosim.load_scenario({str(SCENARIO)!r})
out["load_scenario"] = heavy()
cosim.validate(sc)
out["validate"] = heavy()
import cosim.engine.run
out["import cosim.engine.run"] = heavy()
import cosim.study.sweep  # a sweep forks its servers before it needs pandas (the table, the metrics)
out["import cosim.study.sweep"] = heavy()
print(json.dumps(out))
"""


@pytest.mark.process
def test_import_parse_and_validate_load_no_heavy_module():
    res = subprocess.run([sys.executable, "-c", _STEPS], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    found = json.loads(res.stdout.strip().splitlines()[-1])
    assert found == {step: [] for step in found}, found
    assert len(found) == 5


def _run_child_modules(scenario: Path, tmp_path: Path) -> tuple[set[str], subprocess.CompletedProcess]:
    """The modules the child of a 0.05 s `cosim run` of ``scenario`` loaded, and the command's result."""
    trace = tmp_path / "modules.txt"
    env = {**_env(), "COSIM_TRACE_IMPORTS": str(trace)}
    res = subprocess.run(
        [sys.executable, "-m", "cosim.cli", "run", str(scenario), "--set", "run.stop=0.05",
         "--out", str(tmp_path / "run"), "--no-progress"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )
    assert res.returncode == 0, res.stderr
    return set(trace.read_text().split()), res


@pytest.mark.process
def test_the_child_of_a_paper_fig5_run_loads_no_heavy_module(tmp_path):
    loaded, res = _run_child_modules(SCENARIO, tmp_path)
    # the trace is the child's: it holds what only the run loads (fmpy, the C law's wrapper)
    assert {"fmpy", "cosim.controller.adaptive", "cosim.engine.run", "pyarrow"} <= loaded
    assert sorted(m for m in HEAVY if m in loaded) == []
    assert "RMS(y)" in res.stdout  # the summary line, computed in the parent without pandas


#: the issue's list for the two-axis coupled law (its C kernel's wrapper uses scipy.linalg)
HEAVY_2X2 = ("matplotlib", "cvxpy", "numba", "pandas", "dask", "control", "scipy.signal", "scipy.stats",
             "scipy.optimize")


@pytest.mark.process
def test_the_coupled_two_axis_law_validates_and_runs_without_python_control_or_pandas(tmp_path):
    """two_axis_coupled: validate and the run's child load no heavy module (they loaded python-control
    for G0's realization and pandas for the 2 x 2 model reader: 4.6 s to validate, now under 1 s)."""
    scenario = ROOT / "scenarios" / "two_axis_coupled.toml"
    check = ("import json, sys, cosim; cosim.validate(cosim.load_scenario(sys.argv[1])); "
             f"print(json.dumps(sorted(m for m in {HEAVY_2X2!r} if m in sys.modules)))")
    res = subprocess.run([sys.executable, "-c", check, str(scenario)], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout.strip().splitlines()[-1]) == []
    loaded, _ = _run_child_modules(scenario, tmp_path)
    assert {"fmpy", "cosim.controller.mimo"} <= loaded
    assert sorted(m for m in HEAVY_2X2 if m in loaded) == []


@pytest.mark.process
def test_the_summary_line_rms_equals_the_pandas_reading(tmp_path):
    """``cosim run``'s RMS over the last window (pyarrow alone) is that of ``load_run`` (pandas)."""
    import numpy as np

    from cosim.engine.model.scenario import load_scenario
    from cosim.engine.process.isolate import run_isolated
    from cosim.study.metrics import last_window_rms, load_run, rms

    res = run_isolated(load_scenario(SCENARIO).set("run.stop", 0.3), tmp_path / "r")
    assert res.status == "ok", res.message
    alias, name, a, b, value = last_window_rms(res.out_dir)
    run = load_run(res.out_dir)
    assert (name, (a, b)) == list(run.windows.items())[-1]
    sel = (run.t >= a) & (run.t < b)
    assert value == rms(run.col("y")[sel]) and alias == "y"
    assert np.isfinite(value)


def _env() -> dict[str, str]:
    import os

    return {**os.environ, "PYTHONPATH": str(ROOT)}


def test_the_numpy_realization_builds_the_controller_python_control_built():
    """G0 as (A, B, C, D) arrays (the run-time path) gives the controller bit for bit that the
    python-control StateSpace gave before, for the plants and a model file's sections."""
    import numpy as np
    from cosim.controller.adaptive import AdaptiveController
    from cosim.controller.sections import cascade, cascade_abcd
    from cosim.fmus import plants

    for sections in (plants.nominal_sections(), plants.beam_sections()):
        arrays = cascade_abcd(sections)
        ss = cascade(sections)
        for a, m in zip(arrays, (ss.A, ss.B, ss.C, ss.D), strict=True):
            assert np.array_equal(a, np.asarray(m, float))
    a = AdaptiveController(cascade_abcd(plants.nominal_sections()), 1e-4, N=20)
    b = AdaptiveController(cascade(plants.nominal_sections()), 1e-4, N=20)
    for x, y in zip(a.G0, b.G0, strict=True):
        assert np.array_equal(x, y)
    for t in range(50):
        ua, ub = a.output(t * 1e-4), b.output(t * 1e-4)
        assert ua == ub
        y = np.sin(37.3 * t * 1e-4)
        a.update(t * 1e-4, y)
        b.update(t * 1e-4, y)
    assert np.array_equal(a.signal_values, b.signal_values, equal_nan=True)


def test_pade_denominator_equals_python_control():
    import control
    import numpy as np
    from cosim.fmus.plants import pade_denominator

    for n in (2, 4, 6, 8):
        den = np.asarray(control.pade(1.0, n)[1])
        assert np.array_equal(den / den[0], np.asarray(pade_denominator(n)))


_ROBUSTNESS = """
import json, sys
from cosim.study.robustness import _robustness_table
table, _ = _robustness_table("BeamPlant19", "NominalPlant3", 10, None, None, (314.159,), 0.01, 1e-4)
print(json.dumps({"rows": len(table), "loaded": sorted(m for m in ("control", "scipy.signal", "matplotlib")
                                                       if m in sys.modules)}))
"""


@pytest.mark.process
def test_a_reports_robustness_figures_need_no_python_control():
    """The theta* design and the robustness table of a report work from the plants' section matrices:
    importing python-control (with scipy.signal and matplotlib: 1.9 s at load 4) was the largest part of a
    report's start, for one isinstance check and the cascades it built."""
    res = subprocess.run([sys.executable, "-c", _ROBUSTNESS], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout.strip().splitlines()[-1]) == {"rows": 7, "loaded": []}


def _cli_in_a_child(args: list[str], heavy: tuple[str, ...]) -> tuple[int, list[str], str]:
    """``cosim.cli.main(args)`` in a fresh interpreter: exit code, which of ``heavy`` it loaded, stderr."""
    code = ("import json, sys, cosim.cli; rc = cosim.cli.main(sys.argv[2:]); heavy = sys.argv[1].split(','); "
            "print(json.dumps([rc, sorted(m for m in heavy if m in sys.modules)]))")
    res = subprocess.run([sys.executable, "-c", code, ",".join(heavy), *args], cwd=ROOT, capture_output=True,
                         text=True, timeout=300, env=_env())
    rc, loaded = json.loads(res.stdout.strip().splitlines()[-1])
    return rc, loaded, res.stderr


@pytest.mark.process
@pytest.mark.parametrize("command", [
    ["compare", "{run}", "--no-figures", "--out", "{tmp}/cmp"],
    ["plot", "{run}", "--out", "{tmp}/p.png"],
    ["export", "{run}", "--csv", "--out", "{tmp}/s.csv"],
    ["report", "{run}", "--no-figures", "--out", "{tmp}/rep"],
], ids=lambda c: c[0])
def test_a_reader_reports_a_bad_run_folder_before_importing_pandas_or_matplotlib(tmp_path, command):
    """A folder that is no run, or whose run.json is damaged, is exit 2 in the interpreter's start
    (before, each reader imported pandas and matplotlib first: 1.5-2.7 s for the message)."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "signals.parquet").write_bytes(b"")     # never opened: run.json is wrong first
    (run / "run.json").write_text(json.dumps({"scenario": 5}))
    args = [a.format(run=run, tmp=tmp_path) for a in command]
    rc, loaded, stderr = _cli_in_a_child(args, ("pandas", "matplotlib", "pyarrow"))
    assert (rc, loaded) == (2, []), stderr
    assert f"{run / 'run.json'}: " in stderr and '"scenario" must be an object' in stderr


@pytest.mark.process
def test_identify_reports_a_bad_port_before_importing_pandas_or_the_fit(tmp_path):
    """``cosim identify PLANT --input nope`` is exit 2 before pandas (the experiment's signals) and
    scipy.optimize (the fit) are imported: they are needed once an experiment has run."""
    args = ["identify", "NominalPlant3", "--input", "nope", "--output", "y", "--out", str(tmp_path / "id")]
    rc, loaded, stderr = _cli_in_a_child(args, ("pandas", "scipy.optimize", "matplotlib"))
    assert (rc, loaded) == (2, []), stderr
    assert "has no input 'nope'" in stderr and "valid names: u" in stderr
