"""The Disturbance FMU: d = ds + v of eq. (2), checked against an independent Python formula and hash."""

from __future__ import annotations

import numpy as np
import pytest

from cosim import fmus

M64 = (1 << 64) - 1


def splitmix64(z: int) -> int:
    z = (z + 0x9E3779B97F4A7C15) & M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
    return z ^ (z >> 31)


def noise_ref(t: float, v0: float, period: float, seed: int) -> float:
    """v(t) = v0 (2 U(seed, k) - 1), U = top 53 bits of splitmix64(splitmix64(seed) ^ k)."""
    k = int(np.floor(t / period + 1e-6))
    h = splitmix64(splitmix64(seed & M64) ^ (k & M64))
    return v0 * (2.0 * ((h >> 11) * 2.0**-53) - 1.0)


def sinusoids_ref(t, slots):
    ds = 0.0
    for a, w, phi, t_on, t_off, drift in slots:
        if t_on <= t < t_off:
            ds += a * np.sin(phi + w * t + 0.5 * drift * t * t)
    return ds


def slot_params(slots):
    p = {}
    for i, (a, w, phi, t_on, t_off, drift) in enumerate(slots, 1):
        p.update({f"a_{i}": a, f"omega_{i}": w, f"phi_{i}": phi, f"t_on_{i}": t_on, f"t_off_{i}": t_off,
                  f"drift_{i}": drift})
    return p


def sample(inst, h, n, names=("d", "ds", "v")):
    out = np.empty((n + 1, len(names)))
    out[0] = inst.get(*names)   # outputs are valid right after initialization
    for k in range(n):
        inst.step(k * h, h)
        out[k + 1] = inst.get(*names)
    return out


# the paper's four sinusoids of Sec. IV plus three that appear at t = 0.02 and a drifting one
SLOTS = [(1.0, 37.3, 0.0, 0.0, 1e30, 0.0), (0.5, 75.6, 0.3, 0.0, 1e30, 0.0),
         (0.8, 111.9, -1.0, 0.0, 1e30, 0.0), (0.3, 303.5, 2.0, 0.0, 0.035, 0.0),
         (0.7, 53.0, 0.0, 0.02, 1e30, 0.0), (0.4, 203.0, 0.1, 0.02, 1e30, 0.0),
         (0.2, 507.0, 0.0, 0.02, 1e30, 0.0), (0.6, 100.0, 0.5, 0.0, 1e30, 4000.0)]


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_sinusoids_match_formula(open_fmu, fmi_version):
    inst = open_fmu(fmus.fmu_path("Disturbance", fmi_version), parameters=slot_params(SLOTS))
    h, n = 1e-4, 500
    ds = sample(inst, h, n, ("ds",))[:, 0]
    ref = np.array([sinusoids_ref(k * h, SLOTS) for k in range(n + 1)])
    assert np.max(np.abs(ds - ref)) < 1e-12
    # on/off: slot 4 is gone from t = 0.035 on, slots 5-7 are present from t = 0.02 on
    t = np.arange(n + 1) * h
    assert np.all(ds[t < 0.02 - 1e-9] == pytest.approx(
        [sinusoids_ref(tt, SLOTS[:4] + SLOTS[7:]) for tt in t[t < 0.02 - 1e-9]], abs=1e-12))


def test_drift_is_a_chirp_with_continuous_phase(open_fmu):
    """Slot with drift: instantaneous frequency omega + drift t; the sampled signal has no phase jumps."""
    w0, drift = 50.0, 2.0e4
    inst = open_fmu(fmus.fmu_path("Disturbance", 2),
                    parameters={"a_1": 1.0, "omega_1": w0, "drift_1": drift})
    h, n = 1e-5, 5000
    ds = sample(inst, h, n, ("ds",))[:, 0]
    t = np.arange(n + 1) * h
    np.testing.assert_allclose(ds, np.sin(w0 * t + 0.5 * drift * t**2), atol=1e-12, rtol=0)
    # the largest sample-to-sample change is bounded by the instantaneous frequency: no jumps
    w_inst = w0 + drift * t[1:]
    assert np.all(np.abs(np.diff(ds)) <= w_inst * h * 1.0001 + 1e-12)


def test_on_off_times_are_half_open(open_fmu):
    """A slot is on for t_on <= t < t_off: on exactly at t_on, off exactly at t_off."""
    inst = open_fmu(fmus.fmu_path("Disturbance", 2),
                    parameters={"a_1": 2.0, "omega_1": 0.0, "phi_1": np.pi / 2,
                                "t_on_1": 0.001, "t_off_1": 0.002})
    ds = sample(inst, 0.001, 3, ("ds",))[:, 0]   # times 0, 0.001, 0.002, 0.003 exactly (doubling is exact)
    np.testing.assert_array_equal(ds, [0.0, 2.0, 0.0, 0.0])
    inst = open_fmu(fmus.fmu_path("Disturbance", 2), name="fine",
                    parameters={"a_1": 1.0, "omega_1": 300.0, "t_on_1": 0.01055, "t_off_1": 0.03055})
    ds = sample(inst, 1e-4, 400, ("ds",))[:, 0]
    t = np.arange(401) * 1e-4
    np.testing.assert_array_equal(ds != 0.0, (t > 0.01055) & (t < 0.03055))


@pytest.mark.parametrize("seed", [0, 1, 12345, -7])
def test_noise_bounded_reproducible_and_step_size_independent(open_fmu, seed):
    v0, period = 0.05, 1e-4
    params = {"v0": v0, "noise_period": period, "seed": seed}
    path = fmus.fmu_path("Disturbance", 2)
    v1 = sample(open_fmu(path, parameters=params), 1e-4, 2000, ("v",))[:, 0]
    v2 = sample(open_fmu(path, parameters=params), 5e-5, 4000, ("v",))[:, 0]
    assert np.all(np.abs(v1) <= v0) and np.all(np.abs(v2) <= v0)
    np.testing.assert_array_equal(v1, v2[::2])           # same seed, other communication step
    np.testing.assert_array_equal(v2[1::2], v2[0:-1:2])  # held over the noise period
    ref = np.array([noise_ref(k * 1e-4, v0, period, seed) for k in range(2001)])
    np.testing.assert_array_equal(v1, ref)                # independent re-implementation of the hash
    assert np.std(v1) > 0.5 * v0 / np.sqrt(3)             # it is noise, spread over [-v0, v0)
    assert abs(np.mean(v1)) < 0.1 * v0


def test_different_seeds_differ_and_d_is_the_sum(open_fmu):
    path = fmus.fmu_path("Disturbance", 3)
    a = sample(open_fmu(path, parameters={"v0": 1.0, "seed": 1, **slot_params(SLOTS[:2])}), 1e-4, 300)
    b = sample(open_fmu(path, parameters={"v0": 1.0, "seed": 2, **slot_params(SLOTS[:2])}), 1e-4, 300)
    assert np.mean(a[:, 2] == b[:, 2]) < 0.05
    np.testing.assert_array_equal(a[:, 0], a[:, 1] + a[:, 2])


def test_tunable_parameters_take_effect_at_the_current_time(open_fmu):
    """The master changes a parameter between steps (an event): outputs change at once."""
    inst = open_fmu(fmus.fmu_path("Disturbance", 2), parameters={"a_1": 1.0, "omega_1": 10.0})
    for k in range(100):
        inst.step(k * 1e-4, 1e-4)
    t = 100 * 1e-4
    assert inst.get("ds")[0] == pytest.approx(np.sin(10.0 * t), abs=1e-15)
    inst.set(a_5=0.7, omega_5=203.0)
    assert inst.get("ds")[0] == pytest.approx(np.sin(10.0 * t) + 0.7 * np.sin(203.0 * t), abs=1e-14)


@pytest.mark.parametrize("name", ["d", "ds", "v"])
def test_fmi2_and_fmi3_identical(open_fmu, name):
    params = {"v0": 0.05, "seed": 3, **slot_params(SLOTS)}
    a = sample(open_fmu(fmus.fmu_path("Disturbance", 2), parameters=params), 1e-4, 400, (name,))
    b = sample(open_fmu(fmus.fmu_path("Disturbance", 3), parameters=params), 1e-4, 400, (name,))
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_outputs_are_valid_at_a_nonzero_start_time(open_fmu, fmi_version):
    t0 = 12.3456
    inst = open_fmu(fmus.fmu_path("Disturbance", fmi_version), start_time=t0,
                    parameters={"v0": 0.2, "seed": 9, **slot_params(SLOTS)})
    d, ds, v = inst.get("d", "ds", "v")
    assert ds == pytest.approx(sinusoids_ref(t0, SLOTS), abs=1e-12)
    assert v == noise_ref(t0, 0.2, 1e-4, 9) and d == ds + v
    inst.step(t0, 1e-4)
    assert inst.get("ds")[0] == pytest.approx(sinusoids_ref(t0 + 1e-4, SLOTS), abs=1e-12)
