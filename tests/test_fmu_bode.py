"""Frequency response measured from the BeamPlant19 FMU (sampled sine in, sampled output out)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from cosim.fmus.bode import measure_frequency_response, plot_fig2
from cosim.fmus.plants import G, beam_sections, freqresp

from cosim import fmus

#: tier: seconds of designs, long simulations or fits each (not in `make test-fast`)
pytestmark = pytest.mark.slow


def zoh_discrete_response(w, h):
    """G_d(e^{j w h}) of the exact ZOH discretization, computed here with scipy."""
    sys = G()
    A, B, C, D = (np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = A * h, B[:, 0] * h
    E = scipy.linalg.expm(M)
    return np.array([(C @ np.linalg.solve(np.exp(1j * wi * h) * np.eye(n) - E[:n, :n], E[:n, n]))[0]
                     + D[0, 0] for wi in w])


def errors(measured, reference):
    ratio = measured / reference
    return np.abs(np.abs(ratio) - 1.0), np.abs(np.degrees(np.angle(ratio)))


@pytest.fixture(scope="module")
def measured_1e4():
    w = np.logspace(0, 4, 24)
    return w, measure_frequency_response(fmus.fmu_path("BeamPlant19", 2), w, 1e-4)


def test_measured_response_matches_zoh_discrete_response(measured_1e4):
    w, m = measured_1e4
    mag, deg = errors(m, zoh_discrete_response(w, 1e-4))
    print(f"vs G_d at h=1e-4: max magnitude error {mag.max():.2e}, max phase error {deg.max():.2e} deg")
    assert mag.max() < 1e-3 and deg.max() < 0.1


def test_measured_response_matches_continuous_G_with_a_fine_step():
    """Sampled response -> G(j w) as h -> 0.

    Two sampling effects separate G_d from G: the hold lag w h / 2 of the dynamic
    part, and, because BeamPlant19 is biproper with |G(j w)| far below its
    feedthrough D = 0.0018 at low w (zero at 0.1442 rad/s), a relative error of
    about (h / 2) w D / |G(j w)| ~ 100 h there (1.7 % at h = 1e-4, checked below).
    With h <= 1e-5 and w h <= 0.003 (w h = 0.01 above 2000 rad/s) both stay
    below 0.5 %.
    """
    w = np.array([1.0, 10.0, 100.0, 300.0, 1000.0, 3000.0, 1e4])
    h = np.where(w < 2000.0, np.minimum(1e-5, 0.003 / w), 0.01 / w)
    # a smooth switch-on; far above the modes a short settle suffices
    settle, ramp = np.where(w < 2000.0, 0.3, 0.05), np.where(w < 2000.0, 0.2, 0.04)
    m = measure_frequency_response(fmus.fmu_path("BeamPlant19", 3), w, h, settle=settle, ramp=ramp,
                                   window=0.02, max_window=0.1)
    mag, deg = errors(m, freqresp(beam_sections(), w))
    print(f"vs G(jw): max magnitude error {mag.max():.2e}, max phase error {deg.max():.2e} deg")
    assert mag.max() < 5e-3 and deg.max() < 0.5


def test_sampling_effects_at_the_paper_step_are_real(measured_1e4):
    """At h = 1e-4 the FMU is a sampled system, not G(j w): 1.7 % off at low w, more near Nyquist."""
    w, m = measured_1e4
    mag, _ = errors(m, freqresp(beam_sections(), w))
    assert np.all((0.012 < mag[:5]) & (mag[:5] < 0.022))
    assert np.all(mag[w > 3000.0] > 0.05)


def test_plot_fig2_writes_a_png(tmp_path):
    out = plot_fig2(tmp_path / "fig2.png", n_freq=12)
    assert out.is_file() and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_measurement_kept_beside_the_build_is_the_measurement(tmp_path):
    """Fig. 2's markers are measured once per FMU binary: the kept numbers equal a fresh measurement bit
    for bit, a second call reads them (one file, not two), and a changed FMU or argument is measured anew."""
    from cosim.fmus.bode import measured_once
    from cosim.fmus.build import fmu_path

    src = fmu_path("NominalPlant3")
    build = tmp_path / "build" / "fmi2_cs"
    build.mkdir(parents=True)
    fmu = build / src.name
    fmu.write_bytes(src.read_bytes())
    w = np.logspace(1, 3, 4)
    h = np.minimum(1e-4, 0.05 / w)
    first = measured_once(fmu, w, h, 0.1, 0.05)
    kept = list((tmp_path / "build" / "measured").iterdir())
    assert len(kept) == 1 and np.array_equal(np.load(kept[0]), first)
    assert np.array_equal(first, measure_frequency_response(fmu, w, h, settle=0.1, ramp=0.05))
    assert np.array_equal(measured_once(fmu, w, h, 0.1, 0.05), first)
    assert len(list(kept[0].parent.iterdir())) == 1
    measured_once(fmu, w, h, 0.2, 0.05)  # another settle: another measurement
    assert len(list(kept[0].parent.iterdir())) == 2
    kept[0].write_bytes(b"not an array")  # a damaged file is measured again, not trusted
    assert np.array_equal(measured_once(fmu, w, h, 0.1, 0.05), first)
