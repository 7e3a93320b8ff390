"""FMUs as other tools write them (issue 23): tolerances, FMI 2 Co-Simulation termination, messages.

Test FMUs: Stiff (fmus/c/test_stiff.c: its result depends on the tolerance the master gives, and it
reports that tolerance as output ``tol``), StepSizes (fmus/c/test_steps.c: ``stop_at`` ends the
simulation the way the Reference FMU Stair does, FMI 2 as fmi2Discard + fmi2Terminated) and the
pythonfmu FaultyPlant (tests/bad_scenarios/faulty_plant.py: its do_step returns False).  Every
result is checked against ``fmpy.simulate_fmu`` on the same grid.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import testfmus
from fmpy import simulate_fmu

from cosim.engine.errors import UserError
from cosim.engine.fmi.archive import check_fmu_archive
from cosim.engine.model.scenario import Scenario
from cosim.engine.run import run_scenario

ROOT = Path(__file__).resolve().parent.parent
STOP, H = 0.05, 0.01  # Stiff's DefaultExperiment


def _run(tmp_path: Path, comp: dict, run: dict | None = None, record: dict | None = None, name: str = "r"):
    sc = Scenario.from_dict({
        "run": {"name": name, "stop": STOP, "step": H, "output": str(tmp_path / name), **(run or {})},
        "components": {"p": comp},
        "record": record or {"y": "p.y", "tol": "p.tol"},
    })
    res = run_scenario(sc)
    return res, json.loads((tmp_path / name / "run.json").read_text())


@pytest.mark.parametrize("fmi", [2, 3])
def test_default_experiment_tolerance_reaches_a_co_simulation_fmu_as_in_fmpy(tmp_path, fmi):
    """The DefaultExperiment tolerance (1e-4) goes to fmi2SetupExperiment / fmi3EnterInitializationMode:
    the FMU sees it, its internal steps follow from it, and the samples are fmpy's, bit for bit
    (before: toleranceDefined = false, one internal step, y off by 10 %)."""
    fmu = testfmus.stiff_fmu(fmi, "cs")
    res, doc = _run(tmp_path, {"fmu": str(fmu)})
    assert res.status == "ok", res.message
    df = res.signals()
    ref = simulate_fmu(str(fmu), stop_time=STOP, output_interval=H, output=["y", "tol"])
    np.testing.assert_array_equal(df["time"].to_numpy(), ref["time"])
    np.testing.assert_array_equal(df["tol"].to_numpy()[1:], testfmus.STIFF_TOLERANCE)
    np.testing.assert_array_equal(df["y"].to_numpy(), ref["y"])
    assert doc["fmus"]["p"]["tolerance"] == testfmus.STIFF_TOLERANCE
    assert doc["fmus"]["p"]["tolerance_from"] == "DefaultExperiment"


@pytest.mark.parametrize("where", ["run", "component"])
def test_scenario_tolerance_overrides_the_default_experiment(tmp_path, where):
    fmu = testfmus.stiff_fmu(2, "cs")
    comp, run = {"fmu": str(fmu)}, {}
    (comp if where == "component" else run)["tolerance"] = 1e-6
    if where == "component":
        run["tolerance"] = 1e-2  # the component's own wins
    res, doc = _run(tmp_path, comp, run)
    assert res.status == "ok", res.message
    df = res.signals()
    ref = simulate_fmu(str(fmu), stop_time=STOP, output_interval=H, output=["y", "tol"],
                       relative_tolerance=1e-6)
    np.testing.assert_array_equal(df["tol"].to_numpy()[1:], 1e-6)
    # 100 internal steps from the communication point: fmpy's and cosim's time differ by an ulp there
    np.testing.assert_allclose(df["y"].to_numpy(), ref["y"], rtol=1e-14, atol=0)
    default = _run(tmp_path, {"fmu": str(fmu)}, name="d")[0].signals()["y"].to_numpy()
    assert abs(df["y"].to_numpy()[1] - default[1]) > 1e-3  # the result depends on the tolerance
    assert doc["fmus"]["p"]["tolerance"] == 1e-6
    assert ("[components.p]" if where == "component" else "[run]") in doc["fmus"]["p"]["tolerance_from"]


def test_a_bad_tolerance_is_refused_with_its_key(tmp_path):
    with pytest.raises(UserError, match=r"\[components.p\] key 'tolerance': the relative tolerance must be"):
        _run(tmp_path, {"fmu": str(testfmus.stiff_fmu(2, "cs")), "tolerance": 0.0})


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("tol", [1e-3, 1e-6])
def test_model_exchange_integrates_with_the_tolerance_as_fmpy(tmp_path, fmi, tol):
    """ME: the tolerance is CVode's relative tolerance and reaches the FMU; the samples are fmpy's
    (CVode at the same relative tolerance) within that tolerance, and depend on it."""
    fmu = testfmus.stiff_fmu(fmi, "me")
    res, doc = _run(tmp_path, {"fmu": str(fmu)}, {"tolerance": tol})
    assert res.status == "ok", res.message
    df = res.signals()
    ref = simulate_fmu(str(fmu), stop_time=STOP, output_interval=H, output=["y"],
                       relative_tolerance=tol)
    np.testing.assert_array_equal(df["time"].to_numpy(), ref["time"])
    np.testing.assert_array_equal(df["tol"].to_numpy(), tol)
    # CVode bounds the local error by tol; fmpy's global error (abstol = tol, ours 1e-4 tol) reaches
    # 1.4 tol right after the stiff transient: the two agree to 2 tol, each within 2 tol of the exact x
    err = np.abs(df["y"].to_numpy() - ref["y"])
    assert err.max() <= 2 * tol, err.max()
    assert doc["fmus"]["p"]["cvode_rtol"] == tol
    # exact: x = (lambda^2 cos t + lambda sin t - lambda^2 e^(-lambda t)) / (lambda^2 + 1)
    t, lam = df["time"].to_numpy(), 1000.0
    exact = (lam**2 * np.cos(t) + lam * np.sin(t) - lam**2 * np.exp(-lam * t)) / (lam**2 + 1)
    assert np.abs(df["y"].to_numpy() - exact).max() <= 2 * tol


def test_model_exchange_without_a_tolerance_keeps_cosim_default(tmp_path):
    """An FMU without a DefaultExperiment tolerance: toleranceDefined = false (as fmpy), CVode at ME_RTOL."""
    from cosim.engine.fmi.fmu import ME_RTOL

    fmu = testfmus.staircase_fmu(2)
    res, doc = _run(tmp_path, {"fmu": str(fmu)}, {"stop": 0.5}, {"y": "p.y"})
    assert res.status == "ok", res.message
    assert doc["fmus"]["p"]["tolerance"] is None and doc["fmus"]["p"]["cvode_rtol"] == ME_RTOL


# --- FMI 2 Co-Simulation termination ---------------------------------------------------------------

# the run itself against fmpy, both engines: test_cosim_me_events.py::
# test_co_simulation_terminate_simulation_is_terminated_too[fmi 2]


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


@pytest.mark.process
def test_fmi2_termination_through_the_cli_exits_0_with_the_reason(tmp_path):
    fmu = testfmus.steps_fmu(2)
    (tmp_path / "t.toml").write_text(
        f'[run]\nstop = 1.0\nstep = 0.1\n[components.p]\nfmu = "{fmu}"\n'
        'parameters = { u = 2.0, stop_at = 0.5 }\n[record]\ny = "p.y"\n')
    p = _cli("run", "t.toml", cwd=tmp_path)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "requested terminateSimulation in its step from t = 0.4 s" in p.stdout
    doc = json.loads((tmp_path / "runs" / "t" / "run.json").read_text())
    assert doc["status"] == "terminated"


@pytest.mark.parametrize("engine", ["native", "python"])
def test_fmi2_discard_without_terminated_fails_saying_the_step_was_refused(tmp_path, engine):
    """Stiff with discard_at = 0.03: Discard, fmi2Terminated false -> a failure, rows up to 0.02 s kept."""
    res, doc = _run(tmp_path, {"fmu": str(testfmus.stiff_fmu(2, "cs")), "parameters": {"discard_at": 0.025}},
                    {"engine": engine})
    assert res.status == "failed"
    assert "fmi2DoStep returned Discard: the FMU refused to complete the step" in res.message
    assert "fmi2Terminated) is false" in res.message and "past discard_at" in res.message
    np.testing.assert_allclose(res.signals()["time"].to_numpy(), [0.0, 0.01, 0.02], atol=1e-15)


@pytest.mark.process
def test_pythonfmu_do_step_false_still_fails_with_a_clear_message(tmp_path):
    """pythonfmu answers fmi2Terminated true after a do_step that returned False: still a failure."""
    sys.path.insert(0, str(ROOT / "scenarios" / "thirdparty"))
    try:
        from build import build_pythonfmu
    finally:
        sys.path.pop(0)
    fmu = build_pythonfmu(ROOT / "tests" / "bad_scenarios" / "faulty_plant.py", tmp_path, "faulty")
    sc = Scenario.from_dict({
        "run": {"name": "pf", "stop": 0.05, "step": 1e-3, "output": str(tmp_path / "pf")},
        "components": {"p": {"fmu": str(fmu), "parameters": {"mode": 1, "fail_at": 0.02}}},
        "record": {"y": "p.y"},
    })
    # in a child process: a pythonfmu FMU loaded here would shadow pythonfmu's builder (test_native_loop)
    code = ("import sys, json; from cosim.engine.run import run_scenario; "
            "from cosim.engine.model.scenario import Scenario; "
            "r = run_scenario(Scenario.from_dict(json.loads(sys.argv[1]))); "
            "print(r.status); print(r.message)")
    p = subprocess.run([sys.executable, "-c", code, json.dumps(sc.to_dict())], capture_output=True, text=True,
                       timeout=300)
    status, message = p.stdout.splitlines()[:2]
    assert status == "failed", p.stdout + p.stderr
    assert "fmi2DoStep returned Discard: the pythonfmu FMU's do_step returned False" in message
    assert "FaultyPlant: solver diverged" in message


# --- messages --------------------------------------------------------------------------------------

def test_missing_binary_message_names_a_shared_library_once(tmp_path):
    """CS and ME with one modelIdentifier: 'expected binaries/linux64/X.so', not 'X.so or X.so'."""
    src = testfmus.stiff_fmu(2, "cs")
    out = tmp_path / "both.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            if item.filename.startswith("binaries/"):
                continue
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                xml = data.decode()
                me = '<ModelExchange modelIdentifier="Stiff"/>'
                xml = re.sub(r"(<CoSimulation\b[^>]*?/?>)", me + r"\1", xml)
                data = xml.encode()
            zout.writestr(item, data)
        zout.writestr("binaries/win64/Stiff.dll", b"MZ")
    with pytest.raises(UserError) as e:
        check_fmu_archive(out)
    msg = str(e.value)
    assert re.search(r"expected binaries/linux64/Stiff\.so, the archive", msg), msg
