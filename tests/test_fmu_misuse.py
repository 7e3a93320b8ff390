"""Misuse gets an FMI error status and a logged message, never a crash or a silently wrong answer."""

from __future__ import annotations

import math

import pytest
from fmpy.fmi1 import FMICallException

from cosim import fmus

VERSIONS = [2, 3]


@pytest.mark.parametrize("fmi_version", VERSIONS)
@pytest.mark.parametrize("name", ["BeamPlant19", "Disturbance"])
def test_wrong_guid_or_instantiation_token(open_fmu, name, fmi_version):
    logs: list = []
    with pytest.raises(Exception, match="(?i)instantiate"):
        open_fmu(fmus.fmu_path(name, fmi_version), token="{wrong-100%-token}", initialize=False, logs=logs)
    assert any(s == 3 and "does not match" in m and "{wrong-100%-token}" in m for s, _, m in logs), logs


def expect_error(inst, call, *needles):
    n = len(inst.logs)
    with pytest.raises(FMICallException):
        call()
    new = [m for s, _, m in inst.logs[n:] if s >= 3]
    assert new, "no error was logged"
    for needle in needles:
        assert any(needle in m for m in new), (needle, new)


@pytest.mark.parametrize("fmi_version", VERSIONS)
@pytest.mark.parametrize("h", [0.0, -1e-4, math.nan, math.inf])
def test_bad_step_size(open_fmu, fmi_version, h):
    inst = open_fmu(fmus.fmu_path("BeamPlant19", fmi_version))
    expect_error(inst, lambda: inst.step(0.0, h), "communicationStepSize")


@pytest.mark.parametrize("fmi_version", VERSIONS)
@pytest.mark.parametrize("t", [1e-4, -1e-4, 0.5])
def test_step_from_the_wrong_time(open_fmu, fmi_version, t):
    inst = open_fmu(fmus.fmu_path("Disturbance", fmi_version))
    expect_error(inst, lambda: inst.step(t, 1e-4), "does not match the FMU's time")


def test_master_rounding_of_time_is_accepted(open_fmu):
    """k*h vs a running sum of h differ by rounding only: that must not be an error."""
    inst = open_fmu(fmus.fmu_path("NominalPlant3", 2))
    for k in range(1000):
        inst.step(k * 1e-4, 1e-4)
    assert inst.errors() == []


@pytest.mark.parametrize("fmi_version", VERSIONS)
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_input(open_fmu, fmi_version, value):
    inst = open_fmu(fmus.fmu_path("BeamPlant19", fmi_version))
    expect_error(inst, lambda: inst.set(u=value), "not finite")


@pytest.mark.parametrize("fmi_version", VERSIONS)
@pytest.mark.parametrize("param, value, needle", [
    ("v0", -0.01, "v0"), ("omega_3", -5.0, "omega_3"), ("noise_period", 0.0, "noise_period"),
    ("noise_period", -1e-4, "noise_period"), ("a_2", math.nan, "not finite"),
    ("t_off_1", math.inf, "not finite"),
])
def test_parameter_out_of_range(open_fmu, fmi_version, param, value, needle):
    inst = open_fmu(fmus.fmu_path("Disturbance", fmi_version))
    expect_error(inst, lambda: inst.set(**{param: value}), needle)


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_parameter_out_of_range_before_initialization(open_fmu, fmi_version):
    inst = open_fmu(fmus.fmu_path("Disturbance", fmi_version), initialize=False)
    expect_error(inst, lambda: inst.set(v0=-1.0), "v0")


def test_outputs_cannot_be_set(open_fmu):
    inst = open_fmu(fmus.fmu_path("BeamPlant19", 2))
    expect_error(inst, lambda: inst.set(y=1.0), "not an input")
    dist = open_fmu(fmus.fmu_path("Disturbance", 2))
    expect_error(dist, lambda: dist.set(d=1.0), "output")


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_after_an_error_the_instance_refuses_until_reset(open_fmu, fmi_version):
    inst = open_fmu(fmus.fmu_path("NominalPlant3", fmi_version))
    inst.set(u=1.0)
    inst.step(0.0, 1e-4)
    expect_error(inst, lambda: inst.step(0.0, 0.0), "communicationStepSize")
    expect_error(inst, lambda: inst.step(1e-4, 1e-4), "error state")
    inst.fmu.reset()
    inst.initialize()
    inst.set(u=1.0)
    inst.step(0.0, 1e-4)
    fresh = open_fmu(fmus.fmu_path("NominalPlant3", fmi_version), name="fresh")
    fresh.set(u=1.0)
    fresh.step(0.0, 1e-4)
    assert inst.get("y") == fresh.get("y")


def test_outputs_stay_readable_and_unchanged_after_an_error(open_fmu):
    inst = open_fmu(fmus.fmu_path("BeamPlant19", 2))
    for k in range(10):
        inst.set(u=1.0)
        inst.step(k * 1e-4, 1e-4)
    y = inst.get("y")
    expect_error(inst, lambda: inst.set(u=math.nan), "not finite")
    assert inst.get("y", "u") == [y[0], 1.0]   # the rejected value was not stored
