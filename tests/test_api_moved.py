"""The old module paths (before the engine/study split) still work for one release.

Every entry of ``cosim._moved.MOVED`` imports, in a fresh process, as the
very module at its new path, with a DeprecationWarning; ``python -m
cosim.run_child`` runs an isolated run.  (The sweep's own run server of
``cosim.sweep_exec`` is gone: sweeps now isolate their runs through
``cosim.engine.isolate`` like every other run, so its code strings have
nothing left to start; the module path itself still imports.)  Three old paths
share their name with a public API
function (``cosim.report``, ``cosim.sweep``, ``cosim.paper``): importing the
old module must not replace the function.
"""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
import warnings
from pathlib import Path

import cosim
from cosim._moved import MOVED

ROOT = Path(__file__).resolve().parents[1]


def gain_scenario(out: Path) -> dict:
    return {
        "run": {"name": "moved", "stop": 0.01, "step": 1e-3, "output": str(out)},
        "components": {"src": {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 10.0}},
                       "g": {"block": "Gain", "parameters": {"k": 2.0}}},
        "connections": [{"from": "src.d", "to": "g.in"}],
        "record": {"y": "g.out"},
    }


def test_every_old_path_is_the_new_module_with_a_warning():
    code = """
import importlib, json, sys, warnings
import cosim
from cosim._moved import MOVED
out = {}
for old, new in MOVED.items():
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        mod = importlib.import_module(old)
    out[old] = [mod is importlib.import_module(new), [str(x.message) for x in w
                if issubclass(x.category, DeprecationWarning)]]
api = {n: type(getattr(cosim, n)).__name__ for n in ("report", "sweep", "paper")}
from cosim.report import write_report
from cosim.sweep import load_sweep
print(json.dumps({"paths": out, "api": api,
                  "from": [write_report.__module__, load_sweep.__module__]}))
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert set(res["paths"]) == set(MOVED) and len(MOVED) == 20
    for old, (same, warned) in res["paths"].items():
        assert same, old
        assert any(f"{old} moved to {MOVED[old]}" in m for m in warned), (old, warned)
    assert res["api"] == {"report": "function", "sweep": "function", "paper": "function"}
    assert res["from"] == ["cosim.study.report", "cosim.study.sweep.spec"]


def test_api_names_survive_an_old_import_in_this_process():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import cosim.report  # noqa: F401 - the old path, on purpose
        import cosim.sweep  # noqa: F401

    assert callable(cosim.report) and cosim.report.__module__ == "cosim.api"
    assert callable(cosim.sweep) and cosim.sweep.__module__ == "cosim.api"
    assert sys.modules["cosim.report"] is sys.modules["cosim.study.report"]


def test_python_m_cosim_run_child_runs_an_isolated_run(tmp_path):
    """The old module path still runs the isolated child (with the child's current protocol)."""
    out = tmp_path / "run"
    request, result = tmp_path / "request.pkl", tmp_path / "result.pkl"
    request.write_bytes(pickle.dumps({"op": "run", "scenario": cosim.Scenario.from_dict(gain_scenario(out)),
                                      "out": str(out), "progress": False, "sys_path": list(sys.path),
                                      "cwd": str(tmp_path)}))
    proc = subprocess.Popen([sys.executable, "-m", "cosim.run_child", str(request), str(result)],
                            stdin=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
    # stdin stays open while the child runs: its end means "the parent is gone"
    err = proc.stderr.read()
    proc.wait(timeout=300)
    proc.stdin.close()
    assert proc.returncode == 0, err
    kind, res = pickle.loads(result.read_bytes())
    assert kind == "result" and res.status == "ok", res
    y = cosim.read_signals(out)["y"]
    assert len(y) == 11 and abs(y.iloc[-1]) > 0  # 2 x the disturbance, 11 points
