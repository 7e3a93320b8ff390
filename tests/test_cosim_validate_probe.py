"""``validate`` is ok if and only if the run gets past its first step (issue 12, item 5).

For each test FMU setup, ``validate_scenario`` (which probes a throw-away twin of every FMU: its
parameters, the ports the run reads, one step of its own size) is compared with the run itself
started without that probe: both fail, or both get past t = start.
"""

from __future__ import annotations

import faults
import pytest
import testfmus

from cosim.engine import run as engine_run
from cosim.engine.errors import UserError
from cosim.engine.model.scenario import Scenario
from cosim.engine.model.system import build_system
from cosim.engine.run import validate_scenario


def _cases():
    t2, t3 = str(testfmus.types_fmu(2)), str(testfmus.types_fmu(3))
    s2, f2 = str(testfmus.steps_fmu(2)), str(testfmus.steps_fmu(2, 0.1))
    stiff = {"u": 1.0, "max_step": 1e-5}
    return [
        ("types2 only y", {"fmu": t2}, 0.1, {"y": "p.y"}, True),
        ("types3 every type", {"fmu": t3}, 0.1, {"c": "p.count", "s": "p.label", "f": "p.f32_out"}, True),
        ("stiff at 1e-4", {"fmu": s2, "parameters": stiff}, 1e-4, {"y": "p.y"}, False),
        ("stiff sub-stepped", {"fmu": s2, "parameters": stiff, "step": 1e-5}, 1e-4, {"y": "p.y"}, True),
        ("fixed 0.1 (FMI 2) at 0.01", {"fmu": f2}, 0.01, {"y": "p.y"}, False),
        ("fixed 0.1 (FMI 2) with step", {"fmu": f2, "step": 0.1}, 0.01, {"y": "p.y"}, True),
        ("ME plant", {"fmu": "NominalPlant3", "kind": "me"}, 1e-4, {"y": "p.y"}, True),
    ] + _builtin_cases() + _faulty_cases() + _array_cases()


def _array_cases():
    """ArraySS (FMI 3 arrays, structural parameters): the FMU itself refuses n > 64 and a NaN start.

    Bad input that the scenario check already refuses (a wrong shape, y[0], a size mismatch) is in
    tests/test_cosim_arrays.py: validate and run both exit 2 there."""
    a = str(testfmus.array_ss_fmu())
    n = testfmus.ARRAY_SS_NMAX
    return [
        ("ArraySS whole y", {"fmu": a}, 0.01, {"y": "p.y"}, True),
        ("ArraySS n = 6, m = r = 1", {"fmu": a, "parameters": {"n": 6, "m": 1, "r": 1}}, 0.01,
         {"y": "p.y[1]"}, True),
        (f"ArraySS n = {n + 1}", {"fmu": a, "parameters": {"n": n + 1}}, 0.01, {"y": "p.y"}, False),
        ("ArraySS NaN in x0", {"fmu": a, "parameters": {"x0": [0.0, float("nan"), 0.0]}}, 0.01, {"y": "p.y"},
         False),
    ]


def _builtin_cases():
    """Every FMU the project ships, as CS (both FMI versions) and ME where it has one."""
    cases = []
    outputs = (("BeamPlant19", "y"), ("Disturbance", "d"), ("Sum2", "out"), ("BeamPlant2x2", "y_x"))
    for fmi in (2, 3):
        for name, out in outputs:
            plant = {"fmu": name, "fmi_version": fmi}
            cases.append((f"{name} FMI {fmi}", plant, 1e-4, {"y": f"p.{out}"}, True))
        cases.append((f"BeamPlant19 ME FMI {fmi}", {"fmu": "BeamPlant19", "fmi_version": fmi, "kind": "me"},
                      1e-4, {"y": "p.y"}, True))
        # the controller FMU needs its design parameters: without them initialization fails
        cases.append((f"AdaptiveController bare FMI {fmi}", {"fmu": "AdaptiveController", "fmi_version": fmi},
                      1e-4, {"u": "p.u"}, False))
    return cases


def _faulty_cases():
    """Native faults that are safe in this process: a non-finite output at the first or a later step."""
    fz = str(faults.faulty_fmu(testfmus.BUILD / "faulty", 2))
    at_first, at_6th = {"mode": 3, "at": 0.0}, {"mode": 3, "at": 5e-4}
    return [
        ("faulty well-behaved", {"fmu": fz}, 1e-4, {"y": "p.y"}, True),
        ("faulty inf at the first step", {"fmu": fz, "parameters": at_first}, 1e-4, {"y": "p.y"}, False),
        ("faulty inf at step 6", {"fmu": fz, "parameters": at_6th}, 1e-4, {"y": "p.y"}, True),
    ]


@pytest.mark.parametrize("case", _cases(), ids=lambda c: c[0])
def test_validate_ok_iff_the_first_step_passes(tmp_path, case):
    _, plant, h, record, expected = case

    def sc(out):
        return Scenario.from_dict({"run": {"stop": 10 * h, "step": h, "output": str(out)},
                                   "components": {"p": plant}, "record": record})

    try:
        validate_scenario(sc(tmp_path / "v"))
        valid = True
    except UserError:
        valid = False
    system = build_system(sc(tmp_path / "r"))
    (tmp_path / "r").mkdir()
    res = engine_run._simulate(system, tmp_path / "r", False, {})  # no probe: the run itself
    assert valid == expected
    # a failure found after step k leaves k rows: past the first step means ok, or failed later
    past_first_step = res.status == "ok" or res.steps > 1
    assert valid == past_first_step, (res.status, res.steps, res.message)
