"""controller.identify against independent computations (scipy.signal), no FMU."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
from cosim.controller import identify as ci
from cosim.fmus import plants

H = 1e-4


def _zpk_resp(z, p, k, w):
    s = 1j * np.asarray(w)
    return k * np.prod([s - zi for zi in z], axis=0) / np.prod([s - pi for pi in p], axis=0)


def _scipy_zoh_resp(z, p, k, w, h):
    """Independent exact ZOH response by partial fractions (distinct poles):

    G(s) = D + sum r_i / (s - p_i)  ->  G_d(z) = D + sum r_i (e^{p_i h} - 1) / p_i / (z - e^{p_i h}).
    """
    b, a = scipy.signal.zpk2tf(z, p, k)
    r, pp, d = scipy.signal.residue(b, a)
    zz = np.exp(1j * np.asarray(w) * h)
    out = np.full(zz.shape, d[0] if len(d) else 0.0, complex)
    for ri, pi in zip(r, pp, strict=True):
        out += ri * (np.exp(pi * h) - 1) / pi / (zz - np.exp(pi * h))
    return out


G0_Z = np.array(plants.G0_ZEROS)
G0_P = np.r_[plants.G0_REAL_POLE, np.roots([1.0, *plants.G0_QUADRATIC])]
G0_K = plants.G0_GAIN


def _match(est, ref):
    """Max relative distance between two root sets after pairing each ref root with its nearest estimate."""
    est = list(est)
    worst = 0.0
    for r in ref:
        j = int(np.argmin([abs(e - r) for e in est]))
        worst = max(worst, abs(est.pop(j) - r) / abs(r))
    return worst


def test_zoh_freqresp_matches_scipy():
    w = np.geomspace(1, 20000, 50)
    ours = ci.zoh_freqresp(plants.nominal_sections(), w, H)
    ref = _scipy_zoh_resp(G0_Z, G0_P, G0_K, w, H)
    assert np.max(np.abs(ours / ref - 1)) < 1e-8
    # and the hold is not negligible: the half-step lag is ~1.7 deg at 600 rad/s
    assert np.abs(ours / plants.freqresp(plants.nominal_sections(), w) - 1).max() > 0.01


def test_multisine_lines_and_crest_factor():
    exc = ci.multisine(H, (1.0, 600.0), n_lines=80)
    assert exc.M == int(np.ceil(2 * np.pi / (H * 1.0)))
    U = np.fft.rfft(exc.u)
    off = np.setdiff1d(np.arange(U.size), exc.lines)
    assert np.abs(U[off]).max() < 1e-9 * np.abs(U[exc.lines]).min()     # energy only on the designed lines
    assert np.allclose(np.abs(U[exc.lines]), np.abs(U[exc.lines]).mean(), rtol=1e-9)  # flat amplitudes
    assert exc.w.min() <= 1.0 and exc.w.max() <= 600.0 and exc.w.max() > 590.0
    assert np.isclose(np.sqrt(np.mean(exc.u**2)), 1.0)
    assert exc.crest_factor < 2.5            # Schroeder phases alone give ~4 for 80 log-spaced lines
    ch = ci.chirp(H, (1.0, 600.0))
    assert ch.lines.size > 50 and ch.crest_factor < 1.5


def test_frf_estimate_matches_exact_response():
    """Periodic steady state of scipy's ZOH simulation -> estimate equals G_d at the lines."""
    exc = ci.multisine(H, (5.0, 3000.0), n_lines=40)
    P = 3
    n = (P + 1) * exc.M
    u = exc.signal(np.arange(n))
    A, B, C, D = scipy.signal.zpk2ss(G0_Z, G0_P, G0_K)
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((A, B, C, D), H, method="zoh")
    _, y, _ = scipy.signal.dlsim((Ad, Bd, Cd, Dd, H), u)
    y = y[:, 0]
    frf = ci.estimate_frf(u, y, exc, P)
    ref = _scipy_zoh_resp(G0_Z, G0_P, G0_K, exc.w, H)
    assert np.max(np.abs(frf.G / ref - 1)) < 1e-8
    assert frf.sigma.max() < 1e-8 * np.abs(frf.G).min()
    assert frf.growth == pytest.approx(1.0, abs=1e-8) and frf.drift < 1e-8
    assert frf.line_power_fraction > 0.999999


def test_fit_continuous_known_tf_relative_degree_found():
    """A 4th-order TF with relative degree 1 (complex poles and zeros) recovered from exact G(jw)."""
    z = [-50.0, -200 + 900j, -200 - 900j]
    p = [-30.0, -400.0, -150 + 1200j, -150 - 1200j]
    k = 7.5
    w = np.geomspace(1, 5000, 120)
    G = _zpk_resp(z, p, k, w)
    fit = ci.fit_model(w, G, order=4, rel_degree=None)
    assert fit.rel_degree == 1
    assert fit.fit_error < 1e-8
    assert _match(fit.poles, p) < 1e-7 and _match(fit.zeros, z) < 1e-7
    assert fit.gain == pytest.approx(k, rel=1e-7)
    # sections reproduce the zpk form, and each is proper order 1/2 with monic den
    assert np.abs(plants.freqresp(fit.sections, w) / G - 1).max() < 1e-8
    assert all(s.order in (1, 2) and s.den[0] == 1.0 for s in fit.sections)


@pytest.mark.slow
@pytest.mark.parametrize("h", [1e-4, 1e-3])
def test_fit_zoh_data_recovers_continuous_G0(h):
    """Fit to exact ZOH-sampled data (scipy) recovers the continuous G0 of eq. (20), not its sampled twin."""
    w = np.geomspace(1, min(3000, 0.5 * np.pi / h), 100)
    Gd = _scipy_zoh_resp(G0_Z, G0_P, G0_K, w, h)
    fit = ci.fit_model(w, Gd, order=3, h=h)
    # the zero at 0.144 rad/s lies a factor 7 below the band: less well determined
    assert _match(fit.poles, G0_P) < 1e-8 and _match(fit.zeros, G0_Z) < 1e-5
    assert fit.gain == pytest.approx(G0_K, rel=1e-8)
    assert np.abs(ci.zoh_freqresp(fit.sections, w, h) / Gd - 1).max() < 1e-9
    naive = ci.fit_model(w, Gd, order=3, h=None)    # ignoring the hold biases the model
    assert _match(naive.poles, G0_P) > 1e-3 or _match(naive.zeros, G0_Z) > 1e-3


def _g0_lines_at_1e3() -> np.ndarray:
    # the lines of tests/test_identify_fmu.py::test_model_exchange_fmu_at_a_coarser_step (issue 29)
    return ci.multisine(1e-3, (1.0, 1500.0), w_min=1.0, n_lines=60, crest_iterations=0).w


@pytest.mark.slow
def test_fit_at_a_coarse_step_is_reproducible_under_rounding_level_changes():
    """Issue 29: at h = 1e-3 the fit must not flip with the last bits of the data (or the BLAS kernel).

    The exact ZOH response of G0 (scipy partial fractions) at the lines of the ME test, and the same data
    times 1 + 1e-12 e for four seeded complex e: every fit is G0 and they agree to 1e-6 relative (the old
    start, a fixed point on the hold correction, gave two real poles at -2051 on one machine, G0 on
    another, and either under such a perturbation)."""
    h = 1e-3
    w = _g0_lines_at_1e3()
    Gd = _scipy_zoh_resp(G0_Z, G0_P, G0_K, w, h)
    fits = [ci.fit_model(w, Gd, order=3, band=(1.0, 1000.0), h=h)]
    rng = np.random.default_rng(29)
    for _ in range(4):
        e = rng.standard_normal((2, w.size))
        fits.append(ci.fit_model(w, Gd * (1 + 1e-12 * (e[0] + 1j * e[1])), order=3, band=(1.0, 1000.0), h=h))
    for f in fits:
        assert _match(f.poles, G0_P) < 1e-8 and _match(f.zeros, G0_Z) < 1e-7
        assert f.gain == pytest.approx(G0_K, rel=1e-8)
        # the pairwise distances, the measure of the stated tolerance, independent of G0
        assert _match(f.poles, fits[0].poles) < 1e-6 and _match(f.zeros, fits[0].zeros) < 1e-6
        assert f.warnings == [] and f.info["condition"] * 1e-12 < 1e-6
    assert ci.model_distance(fits[1], fits[0]) < ci.FIT_RTOL


@pytest.mark.slow
def test_fit_warns_when_the_data_cannot_determine_the_model():
    """Issue 29: a band far below G0's poles (1-20 rad/s; poles at 162 and 890 rad/s) and an order-6 fit to
    order-3 data leave the model undetermined: the fit says so (a warning with the condition) instead of
    returning it silently, and the measured condition is what a perturbation of the data shows."""
    h = 1e-4
    w = ci.multisine(h, (1.0, 20.0), w_min=1.0, n_lines=40, crest_iterations=0).w
    Gd = _scipy_zoh_resp(G0_Z, G0_P, G0_K, w, h)
    f = ci.fit_model(w, Gd, order=3, h=h)
    assert f.info["condition"] * ci.DATA_RTOL > ci.FIT_RTOL
    assert any("ill-conditioned" in m for m in f.warnings)
    assert "ill-conditioned" in " ".join(f.to_dict()["warnings"])
    # independent of the probe inside fit_model: a fresh fit to the data changed by a seeded 1e-9 relative
    # moves the model by at least about condition * 1e-9 (the condition is the local, first-order figure;
    # here the refit even lands on another solution), far more than a well-determined fit moves
    e = np.random.default_rng(3).standard_normal((2, w.size))
    f2 = ci.fit_model(w, Gd * (1 + 1e-9 * (e[0] + 1j * e[1]) / np.sqrt(2)), order=3, h=h)
    moved = max(_match(f2.poles, f.poles), _match(f2.zeros, f.zeros), abs(f2.gain / f.gain - 1))
    assert moved > 0.1 * 1e-9 * f.info["condition"]
    # over the band that covers the poles, the same data determine G0 and there is no warning
    w = ci.multisine(h, (1.0, 3000.0), w_min=1.0, n_lines=60, crest_iterations=0).w
    g = ci.fit_model(w, _scipy_zoh_resp(G0_Z, G0_P, G0_K, w, h), order=3, h=h)
    assert g.warnings == [] and g.info["condition"] < 1e3


def test_fit_zoh_relative_degree_two():
    """Relative degree 2 imposed in the exact discrete fit (C A^k B = 0 constraints), from scipy ZOH data."""
    z = [-50.0]
    p = [-30.0, -150 + 1200j, -150 - 1200j]
    w = np.geomspace(1, 5000, 80)
    Gd = _scipy_zoh_resp(z, p, 2e5, w, H)
    fit = ci.fit_model(w, Gd, order=3, rel_degree=2, h=H)
    assert fit.rel_degree == 2 and fit.zeros.size == 1
    assert _match(fit.poles, p) < 1e-7 and _match(fit.zeros, z) < 1e-7
    assert fit.gain == pytest.approx(2e5, rel=1e-7)


def test_fit_is_stable_for_unstable_data():
    """Stable by construction: data of an unstable system still give Hurwitz poles."""
    p = [20.0, -100 + 300j, -100 - 300j]
    w = np.geomspace(1, 2000, 60)
    G = _zpk_resp([-10.0], p, 1e3, w)
    fit = ci.fit_model(w, G, order=3, rel_degree=2)
    assert np.all(fit.poles.real < 0)


def test_robustness_check_measured_delta_m():
    """Delta_m of BeamPlant19's sampled response vs G0 equals G/G0 - 1 up to the hold's effect; the loop
    figure |G0 K Delta_m| is recomputed independently from the Laguerre filter."""
    from cosim.controller.basis import LaguerreBasis

    w = np.geomspace(1, 6000, 300)
    Gd = ci.zoh_freqresp(plants.beam_sections(), w, H)
    frf = ci.FRF(w=w, G=Gd, sigma=np.zeros_like(w), h=H, periods=1, growth=1.0, drift=0.0,
                 snr=np.full(w.shape, np.inf), line_power_fraction=1.0)

    class Ctrl:  # K(s) = tau0 theta^T alpha(s), eq. (10): a crude 3-parameter filter
        basis = LaguerreBasis(2, 300.0)
        tau0 = 1 / plants.G0_GAIN
        theta = np.array([1.5, 0.5, 0.2])

    per, verdict = ci.robustness_check(frf, plants.nominal_sections(), Ctrl())
    dm_true = plants.delta_m(w)
    low = w < 300
    assert np.allclose(per["abs_Delta_m"][low], np.abs(dm_true[low]), atol=0.02)
    K = Ctrl.tau0 * (Ctrl.basis.freqresp(w) @ Ctrl.theta)
    ref = np.abs(plants.freqresp(plants.nominal_sections(), w) * K * dm_true)
    assert np.allclose(per["abs_G0_K_Delta_m"], ref, rtol=0.05, atol=0.02)
    row8 = verdict[verdict["equation"] == "(3)/(8)"].iloc[0]
    assert row8["value"] == pytest.approx(per["abs_G0_K_Delta_m"].max(), rel=1e-6)
    assert row8["holds"] == (row8["value"] < 1)
    if not row8["holds"]:
        assert row8["failing_w"]
    assert (verdict["equation"] == "(19)").any()
