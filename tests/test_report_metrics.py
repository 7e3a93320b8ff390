"""The report's signal metrics on synthetic signals whose answers are known independently."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.study.report import (
    attenuation_db,
    convergence_time,
    fit_sinusoids,
    peak,
    rms,
    sliding_rms,
    time_in_saturation,
)

H = 1e-4
W = np.array([37.3, 75.6, 111.9, 303.5])
A = np.array([1.0, 0.8, 0.6, 0.4])
PHI = np.array([0.0, 0.5, 1.0, 2.0])


def sinusoids(t, a=A, w=W, phi=PHI):
    return np.sum(a[:, None] * np.sin(np.outer(w, t) + phi[:, None]), axis=0)


def test_rms_and_peak_of_a_sinusoid():
    # over whole periods the RMS of a sin is a / sqrt(2), exactly up to rounding
    t = np.arange(0, 2 * math.pi / 37.3 * 20, H)
    t = t[: int(round(20 * 2 * math.pi / 37.3 / H))]
    x = 0.7 * np.sin(2 * math.pi * np.arange(t.size) / (t.size / 20))
    assert rms(x) == pytest.approx(0.7 / math.sqrt(2), rel=1e-12)
    assert peak(-3.0 * np.ones(5)) == 3.0
    assert math.isnan(rms(np.zeros(0))) and math.isnan(peak(np.zeros(0)))


def test_fit_sinusoids_exact_without_noise():
    t = np.arange(6.5, 15.0, H)
    x = 0.3 + sinusoids(t)
    amp, phase, res = fit_sinusoids(t, x, W)
    np.testing.assert_allclose(amp, A, atol=1e-10)
    np.testing.assert_allclose(np.angle(np.exp(1j * (phase - PHI))), 0.0, atol=1e-9)
    assert res < 1e-10


def test_fit_sinusoids_matches_a_single_bin_dft_over_whole_periods():
    # Independent answer: for one sinusoid over an integer number of periods, the DFT bin at its
    # frequency gives the amplitude exactly, 2/n |sum x e^{-j w t}|.
    n_per, periods = 2000, 37
    n = n_per * periods
    w = 2 * math.pi / (n_per * H)
    t = np.arange(n) * H + 3.0
    x = 0.42 * np.sin(w * t + 1.1)
    dft_amp = 2.0 / n * abs(np.sum(x * np.exp(-1j * w * t)))
    amp, phase, _ = fit_sinusoids(t, x, [w])
    assert amp[0] == pytest.approx(dft_amp, rel=1e-9)
    assert amp[0] == pytest.approx(0.42, rel=1e-9)
    assert phase[0] == pytest.approx(1.1, abs=1e-9)


def test_fit_sinusoids_with_uniform_noise_is_within_its_standard_error():
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 10.0, H)
    v = 0.05 * (2 * rng.random(t.size) - 1)
    amp, _, res = fit_sinusoids(t, sinusoids(t) + v, W)
    sigma = 0.05 / math.sqrt(3)          # RMS of uniform noise on [-0.05, 0.05]
    se = sigma * math.sqrt(2 / t.size)   # standard error of one amplitude
    assert np.all(np.abs(amp - A) < 5 * se)
    assert res == pytest.approx(sigma, rel=0.02)


def test_fit_sinusoids_rejects_bad_input():
    with pytest.raises(ValueError, match="same length"):
        fit_sinusoids(np.arange(5.0), np.arange(4.0), [1.0])
    with pytest.raises(ValueError, match="cannot determine"):
        fit_sinusoids(np.arange(4.0), np.arange(4.0), [1.0, 2.0])


def test_attenuation_db_of_a_known_gain_per_frequency():
    rng = np.random.default_rng(3)
    t = np.arange(10.0, 20.0, H)
    v = 0.05 * (2 * rng.random(t.size) - 1)
    d = sinusoids(t) + v
    gains = np.array([1e-2, 1e-1, 1.0, 1e-3])  # 40, 20, 0, 60 dB
    y = sinusoids(t, a=A * gains, phi=PHI + 0.3) + 0.1 * v
    att = attenuation_db(t, y, d, W)
    # tolerance: 4 standard errors of the fitted amplitudes (uniform noise, RMS v0/sqrt(3))
    se = 0.05 / math.sqrt(3) * math.sqrt(2 / t.size)
    tol = 20 * np.log10(1 + 4 * se * (1 / (A * gains) * 0.1 + 1 / A))
    assert np.all(np.abs(att - [40.0, 20.0, 0.0, 60.0]) < tol)


def test_attenuation_is_nan_where_the_disturbance_has_no_such_component():
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 5.0, H)
    d = sinusoids(t) + 0.05 * (2 * rng.random(t.size) - 1)
    att = attenuation_db(t, d, d, np.r_[W, 53.0])
    np.testing.assert_allclose(att[:4], 0.0, atol=1e-9)
    assert math.isnan(att[4])


def test_sliding_rms_matches_brute_force():
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 0.3, 1e-3)
    x = rng.standard_normal(t.size)
    starts, r = sliding_rms(t, x, 0.05)
    m = 50
    brute = [math.sqrt(np.mean(x[k : k + m] ** 2)) for k in range(t.size - m + 1)]
    np.testing.assert_allclose(r, brute, rtol=1e-10)
    np.testing.assert_array_equal(starts, t[: t.size - m + 1])


def test_convergence_time_of_a_step_down():
    # y = 1 until t = 6.2 s, then 0.01: the 0.5 s window RMS falls below 0.1 once fewer than 1 %
    # of its samples are ones, i.e. for windows starting after 6.2 - 0.005 s.
    t = np.arange(0.0, 12.0, H)
    y = np.where(t < 6.2, 1.0, 0.01)
    tc = convergence_time(t, y, onset=5.0, threshold=0.1)
    assert tc == pytest.approx(1.2 - 0.005, abs=2 * H)


def test_convergence_time_needs_y_to_stay_below():
    t = np.arange(0.0, 12.0, H)
    y = np.where(t < 6.2, 1.0, 0.01)
    y[(t >= 9.0) & (t < 9.3)] = 1.0          # a late burst: settling only counts after it
    assert convergence_time(t, y, 5.0, 0.1) == pytest.approx(9.3 - 5.0 - 0.005, abs=2 * H)
    # ... unless the search stops before the burst (the next onset)
    assert convergence_time(t, y, 5.0, 0.1, until=8.9) == pytest.approx(1.195, abs=2 * H)
    assert convergence_time(t, np.full(t.size, 0.01), 5.0, 0.1) == 0.0
    assert math.isnan(convergence_time(t, np.ones(t.size), 5.0, 0.1))


def test_time_in_saturation_counts_flagged_samples():
    t = np.arange(0.0, 2.0, H)
    flag = ((t >= 0.5) & (t < 0.8)).astype(float)
    assert time_in_saturation(t, flag) == pytest.approx(0.3, abs=1.5 * H)
    assert time_in_saturation(t, np.zeros(t.size)) == 0.0
