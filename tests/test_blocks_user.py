"""Bring your own block: a module next to the scenario, the block protocol checked, set events.

Every test runs the real CLI (``python -m cosim.cli``) in a fresh process with PYTHONPATH unset,
from a temporary folder that is not the scenario's, on the real NominalPlant3 and Disturbance FMUs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pandas as pd
import pytest
from scenario_text import LOOP_CONNECTIONS

BLOCKS = '''
import numpy as np


class FixedGain:
    """u = -k y, no feedthrough (uses the previous step's y)."""

    inputs = ("y",)
    outputs = ("u",)
    settable = ("k",)
    signal_names = ("e",)

    def __init__(self, k=0.5):
        self.k = float(k)
        self.y = 0.0
        self.signal_values = np.zeros(1)

    def output(self, t, u):
        return (-self.k * self.y,)

    def update(self, t, u):
        self.y = u[0]
        self.signal_values[0] = abs(u[0])


class ReturnsFloat(FixedGain):
    def output(self, t, u):
        return -self.k * self.y


class ReturnsTwo(FixedGain):
    def output(self, t, u):
        return (0.0, 1.0)


class GoesNaN(FixedGain):
    def output(self, t, u):
        return (float("nan") if t >= 0.05 else 0.0,)


class NaNNotRecorded(FixedGain):
    def output(self, t, u):
        return (float("inf") if t >= 0.05 else 0.0,)


class Raises(FixedGain):
    def update(self, t, u):
        if t >= 0.03:
            helper(t)


class BadSignals(FixedGain):
    def __init__(self, k=0.5):
        super().__init__(k)
        self.signal_values = [0.0]


def helper(t):
    raise RuntimeError(f"my own bug at {t:.3f}")
'''


def scenario(block: str, stop: float = 0.1, record_u: bool = True, extra: str = "") -> str:
    return textwrap.dedent(f"""
        [run]
        name = "mine"
        stop = {stop}
        step = 1e-3
        python_path = ["lib"]

        [components.plant]
        fmu = "NominalPlant3"

        [components.dist]
        fmu = "Disturbance"
        parameters = {{ omega_1 = 37.3, a_1 = 1.0, v0 = 0.01, seed = 1 }}

        [components.meas]
        block = "Sum"

        [components.ctrl]
        block = "{block}"

        {LOOP_CONNECTIONS}

        [record]
        y = "meas.out"
        {'u = "ctrl.u"' if record_u else ''}
        e = "ctrl.e"
        {extra}
    """)


@pytest.fixture()
def folder(tmp_path: Path) -> Path:
    """A scenario folder holding the user's block module in lib/ (on [run] python_path)."""
    (tmp_path / "study" / "lib").mkdir(parents=True)
    (tmp_path / "study" / "lib" / "my_blocks.py").write_text(BLOCKS)
    (tmp_path / "elsewhere").mkdir()
    return tmp_path


def cosim(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def write(folder: Path, text: str, name: str = "s.toml") -> Path:
    p = folder / "study" / name
    p.write_text(text)
    return p


@pytest.mark.process
def test_module_next_to_scenario_imports_in_run_validate_and_sweep(tmp_path: Path) -> None:
    study = tmp_path / "study"
    study.mkdir()
    (study / "my_blocks.py").write_text(BLOCKS)  # next to the scenario: no python_path needed
    (study / "s.toml").write_text(scenario("my_blocks:FixedGain").replace('python_path = ["lib"]', ""))
    (study / "sw.toml").write_text('base = "s.toml"\nname = "sw"\n[grid]\n"ctrl.k" = [0.2, 0.4]\n')
    cwd = tmp_path / "elsewhere"
    cwd.mkdir()
    v = cosim("validate", str(study / "s.toml"), cwd=cwd)
    assert v.returncode == 0, v.stderr
    r = cosim("run", str(study / "s.toml"), "--out", str(tmp_path / "run"), "--no-progress", cwd=cwd)
    assert r.returncode == 0, r.stderr
    sig = pd.read_parquet(tmp_path / "run" / "signals.parquet")
    assert len(sig) == 101 and sig["e"].abs().max() > 0  # the block's own signal was recorded
    s = cosim("sweep", str(study / "sw.toml"), "--workers", "1", "--out", str(tmp_path / "sw"),
              "--no-report", "--no-progress", "--strict", cwd=cwd)
    assert s.returncode == 0, s.stdout + s.stderr
    assert "2 runs, 2 ok" in s.stdout


@pytest.mark.process
def test_python_path_and_provenance(folder: Path) -> None:
    p = write(folder, scenario("my_blocks:FixedGain"))
    r = cosim("run", str(p), "--out", str(folder / "run"), "--no-progress", cwd=folder / "elsewhere")
    assert r.returncode == 0, r.stderr
    doc = json.loads((folder / "run" / "run.json").read_text())
    import hashlib

    blocks = doc["blocks"]
    assert list(blocks) == ["ctrl"]
    src = folder / "study" / "lib" / "my_blocks.py"
    assert blocks["ctrl"]["sha256"] == hashlib.sha256(src.read_bytes()).hexdigest()
    assert blocks["ctrl"]["class"] == "my_blocks:FixedGain"
    from importlib import metadata

    assert doc["project"]["version"] == metadata.version("jitter-cosim")
    assert len(doc["project"]["git_commit"]) == 40  # the tests run from a checkout


@pytest.mark.process
def test_without_the_path_the_message_says_how(folder: Path) -> None:
    p = write(folder, scenario("my_blocks:FixedGain").replace('python_path = ["lib"]', ""))
    r = cosim("validate", str(p), cwd=folder / "elsewhere")
    assert r.returncode == 2
    assert "cannot import module 'my_blocks'" in r.stderr and "python_path" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.process
@pytest.mark.parametrize(
    ("cls", "record_u", "expect"),
    [
        ("ReturnsFloat", True, "ReturnsFloat.output(t, u) must return a sequence of 1 float(s), got float"),
        ("ReturnsTwo", True, "must return 1 value(s), one per output, got 2"),
        ("GoesNaN", True, "non-finite output u (nan) from GoesNaN.output(t, u)"),
        ("NaNNotRecorded", False, "non-finite output u (inf)"),
        ("Raises", True, "Raises.update(t, u) raised RuntimeError: my own bug at 0.030"),
    ],
)
def test_block_protocol_violations_fail_the_run(folder: Path, cls: str, record_u: bool, expect: str) -> None:
    p = write(folder, scenario(f"my_blocks:{cls}", record_u=record_u))
    out = folder / "run"
    r = cosim("run", str(p), "--out", str(out), "--no-progress", cwd=folder / "elsewhere")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "component 'ctrl' at t = " in r.stderr and expect in r.stderr, r.stderr
    doc = json.loads((out / "run.json").read_text())
    assert doc["status"] == "failed" and expect in doc["message"]
    assert "block protocol" in doc["message"] or cls == "Raises"
    sig = pd.read_parquet(out / "signals.parquet")  # what was simulated up to then is readable
    if cls == "GoesNaN":  # the plant refused the NaN input: the block that made it is named
        assert sig["time"].iloc[-1] == pytest.approx(0.049) and sig["u"].notna().all()
    if cls == "Raises":
        # the last frames are the user's own file, not the master's
        assert "my_blocks.py" in r.stderr and "in helper" in r.stderr and "<cosim step plan>" not in r.stderr
        assert "at t = 0.03 s" in r.stderr


@pytest.mark.process
def test_signal_values_not_an_array_is_a_protocol_error(folder: Path) -> None:
    p = write(folder, scenario("my_blocks:BadSignals"))
    r = cosim("validate", str(p), cwd=folder / "elsewhere")
    assert r.returncode == 2 and "'signal_values' must be a float64 numpy array of 1 values" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.process
def test_a_function_is_refused_without_calling_it(folder: Path) -> None:
    marker = folder / "pwned"
    params = f'parameters = {{ command = "touch {marker}" }}'
    text = scenario("os:system").replace('block = "os:system"', f'block = "os:system"\n{params}')
    p = write(folder, text)
    for cmd in ("validate", "run"):
        r = cosim(cmd, str(p), cwd=folder / "elsewhere")
        assert r.returncode == 2, r.stderr
        assert "os:system is a builtin_function_or_method, not a class" in r.stderr
        assert not marker.exists()


@pytest.mark.process
def test_set_events_on_settable_parameters(folder: Path) -> None:
    ev = '[[events]]\ntime = 0.05\naction = "set"\ntarget = "ctrl.k"\nvalue = 0.0\n'
    p = write(folder, scenario("my_blocks:FixedGain") + ev)
    r = cosim("run", str(p), "--out", str(folder / "run"), "--no-progress", cwd=folder / "elsewhere")
    assert r.returncode == 0, r.stderr
    sig = pd.read_parquet(folder / "run" / "signals.parquet")
    assert (sig["u"][sig["time"] < 0.05].abs() > 0).any() and (sig["u"][sig["time"] > 0.0505] == 0).all()
    bad = write(folder, scenario("my_blocks:FixedGain") + ev.replace("ctrl.k", "ctrl.gain"))
    r = cosim("validate", str(bad), cwd=folder / "elsewhere")
    assert r.returncode == 2 and "block 'ctrl' cannot set 'gain'; settable: k" in r.stderr


@pytest.mark.slow
def test_set_event_on_adaptive_controller_delta0(tmp_path: Path) -> None:
    """controller.AdaptiveController's delta0 (eq. (17)) changed by a set event changes m^2 from then on."""
    from cosim.engine.model.scenario import load_scenario
    from cosim.engine.run import run_scenario

    root = Path(__file__).resolve().parents[1]
    runs = {}
    for name, events in (("plain", []), ("set", [{"time": 0.1, "action": "set", "target": "ctrl.delta0",
                                                   "value": 5.0}])):
        sc = load_scenario(root / "scenarios" / "paper_fig5.toml")
        d = sc.to_dict()
        d["run"]["stop"] = 0.2
        d["components"]["ctrl"]["parameters"].update(t_on=0.0, N=10)
        d["events"] = events
        sc = type(sc).from_dict(d, sc.source, sc.base)
        res = run_scenario(sc, out_dir=tmp_path / name)
        assert res.status == "ok", res.message
        runs[name] = pd.read_parquet(tmp_path / name / "signals.parquet")
    a, b = runs["plain"], runs["set"]
    before = a["time"] < 0.1
    assert (a["m2"][before] == b["m2"][before]).all()  # bit-identical until the event
    assert (a["m2"][a["time"] > 0.11] != b["m2"][a["time"] > 0.11]).all()
    d = load_scenario(root / "scenarios" / "paper_fig5.toml").to_dict()
    d["events"] = [{"time": 1.0, "action": "set", "target": "ctrl.gamma", "value": 1.0}]
    from cosim.engine.errors import UserError
    from cosim.engine.run import validate_scenario

    can = "settable: delta0, u_max, tau0, theta_max, sigma"
    with pytest.raises(UserError, match=f"cannot set 'gamma'; {can}"):
        validate_scenario(type(sc).from_dict(d, sc.source, sc.base))
