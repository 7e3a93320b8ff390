"""The public API (``import cosim``) end to end: real FMUs, real child processes, real files."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import cosim

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "scenarios" / "paper_fig5.toml"


def short_fig5(stop: float = 0.2) -> cosim.Scenario:
    return cosim.load_scenario(FIG5).set("run.stop", stop).set("ctrl.t_on", 0.05).set("ctrl.N", 10)


def test_set_and_add_event_validate_at_once_and_chain():
    sc0 = cosim.load_scenario(FIG5)
    sc = sc0.set("ctrl.N", 30)
    assert sc is not sc0 and sc.components["ctrl"]["parameters"]["N"] == 30
    assert sc0.components["ctrl"]["parameters"]["N"] == 50  # a new scenario; the first is unchanged
    n = len(sc.data["events"])
    sc1 = sc.add_event(time=1.0, action="freeze", target="ctrl")
    assert sc1 is not sc and len(sc.data["events"]) == n
    sc = sc1
    assert sc.data["events"][-1] == {"time": 1.0, "action": "freeze", "target": "ctrl"}
    sc = sc.add_event(time=2.0, action="set", target="dist.a_1", value=0.5)
    assert len(sc.data["events"]) == n + 2
    with pytest.raises(cosim.UserError, match=r"paper_fig5\.toml: \[\[events\]\] .*did you mean 'freeze'"):
        sc.add_event(time=1.0, action="freez", target="ctrl")
    with pytest.raises(cosim.UserError, match="outside the run"):
        sc.add_event(time=1e6, action="freeze", target="ctrl")
    with pytest.raises(cosim.UserError, match="needs a 'value'"):
        sc.add_event(time=1.0, action="set", target="dist.a_1")
    assert len(sc.data["events"]) == n + 2  # a rejected event leaves the scenario as it was
    with pytest.raises(cosim.UserError, match="did you mean 'ctrl'"):
        sc.set("ctr.N", 3)


def test_validate_raises_user_error_with_a_did_you_mean():
    sc = short_fig5()
    system = cosim.validate(sc)
    assert set(system.components) == {"plant", "dist", "meas", "ctrl"}
    sc.data["record"]["bad"] = "plant.yy"  # a variable the FMU does not have: found by validate, not set()
    with pytest.raises(cosim.UserError, match="did you mean 'y'"):
        cosim.validate(sc)


@pytest.mark.process
def test_simulate_isolated_equals_in_process_bit_for_bit(tmp_path):
    sc = short_fig5()
    iso = cosim.simulate(sc, out_dir=tmp_path / "iso")
    inproc = cosim.simulate(sc, out_dir=tmp_path / "inproc", isolated=False)
    assert isinstance(iso, cosim.RunResult) and iso.status == inproc.status == "ok"
    a, b = iso.signals(), inproc.signals()
    assert list(a.columns)[:2] == ["time", "y"] and len(a) == 2001
    assert a.equals(b)
    assert np.array_equal(cosim.read_signals(tmp_path / "iso" / "signals.parquet", ["y"])["y"], a["y"])
    html = cosim.report([iso.out_dir, inproc.out_dir], out_dir=tmp_path / "report")
    assert html.name == "report.html" and (tmp_path / "report" / "metrics.csv").is_file()


class Boom:
    """out = t, until t reaches 5 ms: then the block raises (a user block's bug)."""

    inputs = ()
    outputs = ("out",)

    def output(self, t, u):
        return (t,)

    def update(self, t, u):
        if t >= 0.005 - 1e-12:
            raise ValueError("boom")


@pytest.mark.process
def test_simulate_reports_a_failure_instead_of_raising(tmp_path):
    sc = cosim.Scenario.from_dict({
        "run": {"stop": 0.01, "step": 1e-4},
        "components": {"src": {"block": "test_api:Boom"}},
        "record": {"x": "src.out"},
    })
    res = cosim.simulate(sc, out_dir=tmp_path / "r")
    assert res.status == "failed" and "boom" in res.message, res.message
    assert res.signals()["time"].iloc[-1] == pytest.approx(0.005, abs=1.5e-4)  # results up to the failure


def test_read_signals_names_the_folder_and_column(tmp_path):
    with pytest.raises(cosim.UserError, match="no signals.parquet in this folder"):
        cosim.read_signals(tmp_path)
    with pytest.raises(cosim.UserError, match="no such file or run folder"):
        cosim.read_signals(tmp_path / "nope")
    (tmp_path / "signals.parquet").write_bytes(b"not parquet")
    with pytest.raises(cosim.UserError, match="cannot be read as Parquet"):
        cosim.read_signals(tmp_path)
    with pytest.raises(cosim.UserError, match="at least one run folder"):
        cosim.report([], out_dir=tmp_path / "rep")


@pytest.mark.process
def test_examples_copies_commented_scenarios_that_validate(tmp_path):
    out = tmp_path / "ex"
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "examples", str(out)], capture_output=True,
                       text=True, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    names = sorted(f.name for f in out.iterdir())
    assert "paper_fig5.toml" in names and "sweep_small.toml" in names and "fig5_script.py" in names
    assert (out / "paper_fig5.toml").read_text() == FIG5.read_text()  # comments and all
    assert "#" in (out / "paper_fig5.toml").read_text()
    for f in out.glob("paper_*.toml"):
        cosim.validate(f)
    sweep_base = tomllib.loads((out / "sweep_small.toml").read_text())["base"]
    assert (out / sweep_base).is_file()  # the sweep's base scenario came along
    # a second copy would overwrite the user's edits: refused (exit 2) unless --force
    (out / "paper_fig5.toml").write_text("# edited\n")
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "examples", str(out)], capture_output=True,
                       text=True, cwd=tmp_path)
    assert p.returncode == 2 and "already holds" in p.stderr and "Traceback" not in p.stderr
    assert (out / "paper_fig5.toml").read_text() == "# edited\n"
    written = cosim.examples(out, overwrite=True)
    assert out / "paper_fig5.toml" in written and (out / "paper_fig5.toml").read_text() == FIG5.read_text()
