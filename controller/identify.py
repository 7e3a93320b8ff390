"""Identification of a nominal model G0 from input/output data (no FMU or file knowledge).

The paper's G0(s), eq. (20), is "a reduced-order model for a 19th-order transfer
function G(s) obtained by applying an identification algorithm to input-output
data from the full-order plant".  This module is that algorithm, in four steps:

1. **Excitation** (:func:`multisine`, :func:`chirp`): a periodic signal of
   ``M`` samples at the communication step ``h``, so every excited frequency
   is a bin ``k`` of the period's DFT grid ``w_k = 2 pi k / (M h)``.  Periodic
   excitation of an LTI plant gives, after the transient, a periodic output:
   the DFT of one period gives the response at each excited line *without
   leakage*.
2. **Frequency-response estimate** (:func:`estimate_frf`): the ratio of output
   to input DFT per period, its mean over ``P`` periods and the standard error
   from their spread.
3. **Low-order fit** (:func:`fit_model`): a continuous-time ``B(s)/A(s)`` of
   chosen order by Sanathanan-Koerner iterations, polished by a variable-
   projection Gauss-Newton step on the relative error, with the denominator
   parameterized as a cascade of first/second-order factors with positive
   coefficients (stable by construction).  All polynomials are in the scaled
   variable ``x = s / w_s`` with ``w_s`` the geometric centre of the band, so
   no raw high-degree polynomial in ``s`` is ever formed.
4. **Robustness check** (:func:`robustness_check`): the measured multiplicative
   uncertainty ``Delta_m = G_measured / G0 - 1`` of eq. (1) over the whole
   measured band, ``|G0 K Delta_m|`` of conditions (3)/(8), and condition (19).

The zero-order hold, exactly
----------------------------
The master holds ``u`` constant over each communication step and samples ``y``
at the step boundaries, so what the experiment measures is *not* ``G(j w)`` but
the ZOH-equivalent discrete transfer function ``G_d(e^{j w h})`` with
``G_d(z) = C (zI - A_d)^{-1} B_d + D``, ``A_d = e^{A h}``,
``B_d = int_0^h e^{A t} dt B``.  For ``w h << 1`` the difference is essentially
the hold's half-step lag on the strictly proper part, ``e^{-j w h/2}``: at
600 rad/s and ``h = 1e-4`` that is 1.7 degrees (3 % of a complex relative
error), far above the 1 % fit target.  The fit therefore minimizes the misfit of
the continuous model's *own exact ZOH discretization* to the data:

    min over stable A(s), B(s):  sum_i |W_i (G_fit,d(e^{j w_i h}) - G_d,measured(w_i))|^2 .

For fixed poles, ``G_fit,d(z) = C (zI - A_d)^{-1} B_d + D`` is *linear* in (C, D)
(the hold does not mix the numerator into the poles), so this is again a
variable-projection problem over the poles only (:func:`_fit_zoh_exact`); the
relative degree is a linear constraint on (C, D).  Starting points come from linear
(Sanathanan-Koerner) fits, none from an iteration whose path depends on rounding: ``G_d``
as a rational function of the bilinear variable ``q = (2/h)(z-1)/(z+1)`` (degree n in
``q``; exact for an exact-order plant at any step, :func:`_warped_start`), and
continuous-time fits to the data as is and with the half-step lag ``e^{j w h/2}``
removed.  Each is polished, the smallest misfit wins.  For an exact-order plant
(NominalPlant3) the true G0 is the global optimum, recovered to round-off at any
step (1e-4 s and 1e-3 s are tested).  (An earlier start, a fixed point on the hold
correction ``c(w) = G_fit(j w) / G_fit,d(e^{j w h})``, diverged at h = 1e-3 and made
the answer depend on the BLAS kernel: issue 29.)

Reproducibility: a fit without warnings moves by at most ``FIT_RTOL`` = 1e-6
(relative, poles, zeros and gain) for a relative change ``DATA_RTOL`` = 1e-12 of
the data; the measured condition (:func:`_diagnose`), a rival local optimum with a
similar misfit, a pole or zero over 100 times above the band's top (which the data in the
band cannot place), or a fit error above 10 % put a warning into ``FitResult.warnings``.

For a plant with dynamics beyond the Nyquist frequency (BeamPlant19: a 40 us read-out
delay, 0.4 h, and modes up to 2.3 kHz) the sampled response is *not* the
continuous one with a hold lag: a delay of a fraction of a step turns the direct
feedthrough into a blend of two samples.  No low-order continuous model then
matches ``G(j w)`` and ``G_d`` at once; we match ``G_d`` (what the controller, also
running at h, sees).  The identified model differs from the true ``G(j w)`` by
~2 % at 600 rad/s for that reason, while matching the measured ``G_d`` within 0.2 %.
The robustness check compares like with like: the measured
``G_d`` against the ZOH discretization of ``G0`` at the same ``h``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from cosim.controller.lti import zoh
from cosim.controller.sections import Section, cascade
from cosim.controller.sections import freqresp as sections_freqresp

if TYPE_CHECKING:   # python-control and pandas load where a model or a table is asked for (issue 22)
    import control
    import pandas as pd

# ----------------------------------------------------------------------------------------------------
# 1. Excitation
# ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Excitation:
    """One period of a periodic excitation sampled at the communication step ``h``.

    Attributes
    ----------
    u
        The ``M`` samples of one period (``u[n]`` is held over ``[n h, (n+1) h)``).
    h
        Communication step (s).
    lines
        DFT bins ``k`` that carry excitation; frequencies ``w = 2 pi k / (M h)``.
    kind
        ``"multisine"`` or ``"chirp"``.
    """

    u: np.ndarray
    h: float
    lines: np.ndarray
    kind: str = "multisine"

    @property
    def M(self) -> int:
        """Samples per period."""
        return int(self.u.size)

    @property
    def period(self) -> float:
        """Period in s (M h)."""
        return self.M * self.h

    @property
    def w(self) -> np.ndarray:
        """Excited angular frequencies (rad/s)."""
        return 2 * np.pi * self.lines / self.period

    @property
    def crest_factor(self) -> float:
        """Peak over RMS; sqrt(2) for a single sine, the smaller the better."""
        return float(np.abs(self.u).max() / np.sqrt(np.mean(self.u**2)))

    def signal(self, n: np.ndarray | int) -> np.ndarray:
        """Samples at step indices ``n`` (periodic extension)."""
        return self.u[np.asarray(n) % self.M]


def period_samples(h: float, w_min: float) -> int:
    """Samples per period so that the first DFT line is at (or just below) ``w_min``."""
    if h <= 0 or w_min <= 0:
        raise ValueError("need h > 0 and w_min > 0")
    return int(np.ceil(2 * np.pi / (h * w_min)))


def _select_lines(M: int, h: float, band: tuple[float, float], n_lines: int | None,
                  spacing: str) -> np.ndarray:
    w0 = 2 * np.pi / (M * h)
    lo, hi = band
    if not 0 < lo < hi:
        raise ValueError(f"band must be 0 < low < high, got {band}")
    if hi >= np.pi / h:
        raise ValueError(f"band upper edge {hi} rad/s is above the Nyquist frequency pi/h = {np.pi / h:.6g}")
    k_lo = max(1, int(np.floor(lo / w0 + 1e-9)))
    k_hi = int(np.floor(hi / w0 + 1e-9))
    if k_hi < k_lo:
        raise ValueError(f"no DFT line in band {band}: lengthen the period (line spacing {w0:.4g} rad/s)")
    if n_lines is None or n_lines >= k_hi - k_lo + 1:
        return np.arange(k_lo, k_hi + 1)
    if spacing == "lin":
        k = np.round(np.linspace(k_lo, k_hi, n_lines))
    elif spacing == "log":
        # rounding merges lines at the low end (where every bin is taken); ask for more until n_lines remain
        m = n_lines
        k = np.unique(np.round(np.geomspace(k_lo, k_hi, m)))
        while k.size < n_lines:
            m = int(m * 1.1) + 1
            k = np.unique(np.round(np.geomspace(k_lo, k_hi, m)))
    else:
        raise ValueError(f"spacing must be 'log' or 'lin', got {spacing!r}")
    return np.unique(k.astype(int))


def multisine(
    h: float,
    band: tuple[float, float],
    *,
    w_min: float | None = None,
    n_lines: int | None = 100,
    spacing: str = "log",
    rms: float = 1.0,
    amplitudes: np.ndarray | None = None,
    crest_iterations: int = 100,
) -> Excitation:
    """A multisine with low crest factor on the period's frequency grid.

    Phases start from Schroeder's formula ``phi_i = -pi i (i - 1) / F`` (flat
    spectrum, low crest factor) and are then improved by iterative clipping
    (clip the time signal, keep the phases of its spectrum at the excited lines,
    restore the amplitudes), which keeps the spectrum exactly as designed.

    Parameters
    ----------
    h
        Communication step (s); the period has ``M = ceil(2 pi / (h w_min))`` samples.
    band
        (low, high) excited band in rad/s.
    w_min
        Frequency resolution (first DFT line), default ``band[0]``.
    n_lines
        Number of excited lines (``None``: every bin in the band).
    spacing
        ``"log"`` or ``"lin"`` spacing of the lines (rounded onto the grid).
    rms
        RMS value of the signal.
    amplitudes
        Optional relative amplitude per line (default flat).
    crest_iterations
        Iterations of the clipping phase optimization (0: plain Schroeder).
    """
    M = period_samples(h, w_min or band[0])
    lines = _select_lines(M, h, band, n_lines, spacing)
    F = lines.size
    amp = np.ones(F) if amplitudes is None else np.asarray(amplitudes, float)
    if amp.shape != (F,):
        raise ValueError(f"amplitudes must have one value per line ({F})")
    i = np.arange(1, F + 1)
    phase = -np.pi * i * (i - 1) / F

    def synth(ph: np.ndarray) -> np.ndarray:
        X = np.zeros(M // 2 + 1, complex)
        X[lines] = amp * np.exp(1j * ph)
        return np.fft.irfft(X, n=M)

    u = synth(phase)
    best, best_cf = u, np.abs(u).max() / np.sqrt(np.mean(u**2))
    for _ in range(crest_iterations):
        # clip hard at 1.5 x RMS; the re-synthesis restores the designed amplitudes, the phases move
        level = 1.5 * np.sqrt(np.mean(u**2))
        clipped = np.clip(u, -level, level)
        phase = np.angle(np.fft.rfft(clipped)[lines])
        u = synth(phase)
        cf = np.abs(u).max() / np.sqrt(np.mean(u**2))
        if cf < best_cf:
            best, best_cf = u, cf
    u = best * (rms / np.sqrt(np.mean(best**2)))
    return Excitation(u=u, h=h, lines=lines, kind="multisine")


def chirp(
    h: float,
    band: tuple[float, float],
    *,
    w_min: float | None = None,
    rms: float = 1.0,
    n_lines: int | None = 200,
) -> Excitation:
    """A periodic logarithmic swept sine from ``band[0]`` to ``band[1]`` over one period.

    The sweep is repeated every period, so the DFT of one steady-state period is
    still leakage-free; the lines used are the bins in the band (thinned
    log-spaced to ``n_lines``) where the sweep puts at least 1 % of its peak
    spectral amplitude.
    """
    M = period_samples(h, w_min or band[0])
    T = M * h
    t = np.arange(M) * h
    lo, hi = band
    rate = np.log(hi / lo) / T
    u = np.sin(lo * (np.exp(rate * t) - 1) / rate)
    u *= rms / np.sqrt(np.mean(u**2))
    cand = _select_lines(M, h, band, n_lines, "log")
    U = np.abs(np.fft.rfft(u))
    lines = cand[U[cand] >= 0.01 * U[cand].max()]
    return Excitation(u=u, h=h, lines=lines, kind="chirp")


# ----------------------------------------------------------------------------------------------------
# 2. Frequency-response estimate
# ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FRF:
    """Measured frequency response at the excited lines.

    ``G`` is the ZOH-sampled response ``G_d(e^{j w h})`` (see module docstring),
    the mean over periods; ``sigma`` its standard error (0 with one period).
    """

    w: np.ndarray
    G: np.ndarray
    sigma: np.ndarray
    h: float
    periods: int
    growth: float       # RMS(y) of the last period / RMS(y) of the first analysed period
    drift: float        # |y_last - y_first| / |y_last| over the analysed periods (0 in exact steady state)
    snr: np.ndarray     # |Y| / std(Y) per line (inf without noise)
    line_power_fraction: float  # share of y's AC power on the excited lines (~1: responds linearly)

    def table(self) -> pd.DataFrame:
        """The measured response as a DataFrame: w, mag, phase_deg, sigma, snr."""
        import pandas as pd  # noqa: PLC0415

        return pd.DataFrame({"w": self.w, "mag": np.abs(self.G), "phase_deg": np.degrees(np.angle(self.G)),
                             "sigma": self.sigma, "snr": self.snr})


def estimate_frf(u: np.ndarray, y: np.ndarray, excitation: Excitation, periods: int) -> FRF:
    """Per-line response from the last ``periods`` full periods of ``u`` and ``y``.

    The ratio ``Y_p[k] / U_p[k]`` is formed per period ``p`` with the *applied*
    ``u`` (so any factor in the connection is measured, not assumed), then
    averaged; the standard error is ``std_p / sqrt(P)``.
    """
    M = excitation.M
    u = np.asarray(u, float)
    y = np.asarray(y, float)
    if u.shape != y.shape:
        raise ValueError("u and y must have the same length")
    if periods < 1 or periods * M > y.size:
        raise ValueError(f"need {periods} periods of {M} samples, have {y.size} samples")
    seg = slice(y.size - periods * M, y.size)
    up = u[seg].reshape(periods, M)
    yp = y[seg].reshape(periods, M)
    k = excitation.lines
    U = np.fft.rfft(up, axis=1)[:, k]
    Y = np.fft.rfft(yp, axis=1)[:, k]
    Gp = Y / U
    G = Gp.mean(axis=0)
    if periods > 1:
        sigma = Gp.std(axis=0, ddof=1) / np.sqrt(periods)
        ystd = Y.std(axis=0, ddof=1)
    else:
        sigma = np.zeros(k.size)
        ystd = np.zeros(k.size)
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = np.where(ystd > 0, np.abs(Y.mean(axis=0)) / ystd, np.inf)
    rms = np.sqrt(np.mean(yp**2, axis=1))
    growth = float(rms[-1] / rms[0]) if rms[0] > 0 else (np.inf if rms[-1] > 0 else 1.0)
    norm_last = np.linalg.norm(yp[-1])
    drift = float(np.linalg.norm(yp[-1] - yp[0]) / norm_last) if norm_last > 0 else 0.0
    # AC power of the averaged period on the bins the input excites (the lines of a multisine, the whole
    # sweep of a chirp) vs in total (Parseval on the rfft bins): ~1 for a plant that responds linearly
    Ym = np.fft.rfft(yp.mean(axis=0))[1:]
    Um = np.abs(np.fft.rfft(up.mean(axis=0))[1:])
    pw = np.abs(Ym) ** 2
    total = pw.sum()
    frac = float(pw[Um > 1e-3 * Um.max()].sum() / total) if total > 0 else 0.0
    return FRF(w=excitation.w, G=G, sigma=sigma, h=excitation.h, periods=periods, growth=growth,
               drift=drift, snr=snr, line_power_fraction=frac)


# ----------------------------------------------------------------------------------------------------
# Exact ZOH response of a continuous-time model
# ----------------------------------------------------------------------------------------------------


def zoh_freqresp(sys: control.StateSpace | list[Section], w: np.ndarray, h: float) -> np.ndarray:
    """``G_d(e^{j w h})`` of the exact zero-order-hold discretization of ``sys`` at step ``h``.

    ``sys`` is a StateSpace or a list of sections (realized as a cascade, never
    an expanded polynomial).  ``A_d, B_d`` come from one matrix exponential of
    the augmented matrix ``[[A, B], [0, 0]] h`` (Van Loan).
    """
    ss = cascade(sys) if isinstance(sys, list) else sys
    A, B, C, D = (np.asarray(m, float) for m in (ss.A, ss.B, ss.C, ss.D))
    n = A.shape[0]
    Ad, Bd = zoh(A, B, h)
    z = np.exp(1j * np.asarray(w, float) * h)
    out = np.empty(z.shape, complex)
    eye = np.eye(n)
    for i, zi in enumerate(z.ravel()):
        out.flat[i] = (C @ np.linalg.solve(zi * eye - Ad, Bd))[0, 0] + D[0, 0]
    return out


# ----------------------------------------------------------------------------------------------------
# 3. Low-order fit
# ----------------------------------------------------------------------------------------------------


@dataclass
class FitResult:
    """An identified continuous-time model ``G(s) = gain * prod(s - zeros) / prod(s - poles)``."""

    poles: np.ndarray
    zeros: np.ndarray
    gain: float
    sections: list[Section]
    order: int
    rel_degree: int
    band: tuple[float, float]
    w: np.ndarray                 # fit frequencies (rad/s)
    G_target: np.ndarray          # continuous-time equivalent of the data at w (after the hold correction)
    G_fit: np.ndarray             # model at j w
    rel_error: np.ndarray         # |G_fit / G_target - 1| per frequency
    iterations: int
    h: float | None
    w_scale: float
    info: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)  # why the data may not determine this model

    @property
    def fit_error(self) -> float:
        """Max relative error over the fit band."""
        return float(self.rel_error.max())

    def freqresp(self, w: np.ndarray) -> np.ndarray:
        """The fitted model's frequency response.

        Parameters
        ----------
        w : numpy.ndarray
            Frequencies (rad/s).
        """
        return sections_freqresp(self.sections, w)

    def ss(self) -> control.StateSpace:
        """The fitted model as a python-control state space (the cascade of its sections)."""
        return cascade(self.sections)

    def table(self) -> pd.DataFrame:
        """Fit quality per frequency."""
        import pandas as pd  # noqa: PLC0415

        return pd.DataFrame({
            "w": self.w,
            "mag_target": np.abs(self.G_target), "mag_fit": np.abs(self.G_fit),
            "phase_target_deg": np.degrees(np.angle(self.G_target)),
            "phase_fit_deg": np.degrees(np.angle(self.G_fit)),
            "rel_error": self.rel_error,
        })

    def to_dict(self) -> dict:
        """JSON-ready model: sections (as ``controller.sections.Section``) plus metadata."""
        def cplx(v: np.ndarray) -> list:
            return [[float(x.real), float(x.imag)] for x in v]

        return {
            "sections": [{"num": list(map(float, s.num)), "den": list(map(float, s.den)), "name": s.name}
                         for s in self.sections],
            "poles": cplx(self.poles),
            "zeros": cplx(self.zeros),
            "gain": float(self.gain),
            "band": [float(self.band[0]), float(self.band[1])],
            "order": int(self.order),
            "rel_degree": int(self.rel_degree),
            "fit_error": self.fit_error,
            "iterations": int(self.iterations),
            "h": self.h,
            "condition": float(self.info.get("condition", np.nan)),
            "warnings": list(self.warnings),
        }


def _poly_factors(n: int) -> list[int]:
    """Degrees of the stable factors of a degree-n denominator: quadratics, one linear if n is odd."""
    return [2] * (n // 2) + [1] * (n % 2)


def _factors_from_roots(roots: np.ndarray, n: int) -> np.ndarray:
    """Initial log-coefficients of the stable factors from (scaled) root estimates."""
    r = np.asarray(roots, complex).copy()
    r = -np.abs(r.real) + 1j * r.imag          # reflect into the left half plane
    r = np.where(np.abs(r.real) < 1e-6, -1e-6 + 1j * r.imag, r)
    cplx = sorted([x for x in r if x.imag > 1e-12 * max(1.0, abs(x))], key=abs)
    real = sorted([x.real for x in r if abs(x.imag) <= 1e-12 * max(1.0, abs(x))])
    quads: list[tuple[float, float]] = [(-2 * c.real, abs(c) ** 2) for c in cplx]
    while len(real) >= 2 and len(quads) < n // 2:
        a, b = real.pop(0), real.pop(0)
        quads.append((-(a + b), a * b))
    params = []
    for a1, a0 in quads:
        params += [np.log(a1), np.log(a0)]
    if n % 2:
        params.append(np.log(-real[0]) if real else 0.0)
    return np.array(params)


def _den_eval(params: np.ndarray, n: int, x: np.ndarray) -> np.ndarray:
    """A(x) = prod of factors ``x^2 + e^p1 x + e^p2`` and ``x + e^p`` (Hurwitz by construction)."""
    A = np.ones_like(x)
    i = 0
    for d in _poly_factors(n):
        if d == 2:
            A = A * (x * x + np.exp(params[i]) * x + np.exp(params[i + 1]))
            i += 2
        else:
            A = A * (x + np.exp(params[i]))
            i += 1
    return A


def _den_roots(params: np.ndarray, n: int) -> np.ndarray:
    roots: list[complex] = []
    i = 0
    for d in _poly_factors(n):
        if d == 2:
            roots += list(np.roots([1.0, np.exp(params[i]), np.exp(params[i + 1])]))
            i += 2
        else:
            roots.append(-np.exp(params[i]))
            i += 1
    return np.array(roots, complex)


def _num_ls(x: np.ndarray, A: np.ndarray, G: np.ndarray, wt: np.ndarray,
            m: int) -> tuple[np.ndarray, np.ndarray]:
    """Best numerator (degree m, coefficients low power first) for fixed A: weighted linear LS."""
    cols = np.stack([x**j / A for j in range(m + 1)], axis=1) * wt[:, None]
    M = np.vstack([cols.real, cols.imag])
    rhs = np.concatenate([(wt * G).real, (wt * G).imag])
    scale = np.linalg.norm(M, axis=0)
    scale[scale == 0] = 1.0
    b = np.linalg.lstsq(M / scale, rhs, rcond=None)[0] / scale
    resid = (cols @ b) - wt * G
    return b, resid


def _sk(x: np.ndarray, G: np.ndarray, wt: np.ndarray, n: int, m: int,
        max_iter: int) -> tuple[np.ndarray, int]:
    """Sanathanan-Koerner iterations: min sum |wt (A G - B)|^2 / |A_prev|^2, A monic; returns roots of A."""
    A_prev = np.ones_like(x)
    a = np.zeros(n)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - iteration count reported
        v = wt / A_prev
        # unknowns: a_0..a_{n-1} (A = x^n + sum a_j x^j), b_0..b_m
        cols = [v * G * x**j for j in range(n)] + [-v * x**j for j in range(m + 1)]
        Mc = np.stack(cols, axis=1)
        rhs = -v * G * x**n
        Mr = np.vstack([Mc.real, Mc.imag])
        rr = np.concatenate([rhs.real, rhs.imag])
        scale = np.linalg.norm(Mr, axis=0)
        scale[scale == 0] = 1.0
        sol = np.linalg.lstsq(Mr / scale, rr, rcond=None)[0] / scale
        a_new = sol[:n]
        A_prev = np.polyval(np.r_[1.0, a_new[::-1]], x)
        if np.allclose(a_new, a, rtol=1e-12, atol=1e-14):
            a = a_new
            break
        a = a_new
    return np.roots(np.r_[1.0, a[::-1]]), it


def _fit_fixed(x: np.ndarray, G: np.ndarray, wt: np.ndarray, n: int, m: int, max_iter: int,
               p_init: np.ndarray | None = None):
    """SK start (or ``p_init``, the previous hold-correction round's optimum), then variable projection."""
    if p_init is None:
        roots, it = _sk(x, G, wt, n, m, max_iter)
        p0 = _factors_from_roots(roots, n)
    else:
        p0, it = p_init, 0

    def resid(p: np.ndarray) -> np.ndarray:
        if not np.all(np.isfinite(p)) or np.abs(p).max() > 50:
            return np.full(2 * x.size, 1e10)     # far outside any sensible pole (e^50 w_s): reject the step
        A = _den_eval(p, n, x)
        _, r = _num_ls(x, A, G, wt, m)
        return np.concatenate([r.real, r.imag])

    import scipy.optimize  # noqa: PLC0415 - the fit only: designing and checking an experiment needs none

    sol = scipy.optimize.least_squares(resid, p0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15,
                                       max_nfev=200 * (n + 1))
    p = sol.x if np.sum(sol.fun**2) <= np.sum(resid(p0) ** 2) else p0
    A = _den_eval(p, n, x)
    b, r = _num_ls(x, A, G, wt, m)
    return p, b, float(np.sqrt(np.mean(np.abs(r) ** 2))), it


def _sections_from(params: np.ndarray, b: np.ndarray, n: int, m: int,
                   w_s: float) -> tuple[list[Section], np.ndarray, np.ndarray, float]:
    """Split the scaled model B(x)/A(x) into proper order-1/2 sections in s = w_s x."""
    poles = _den_roots(params, n) * w_s
    bb = b[::-1]  # highest power first
    nz = np.flatnonzero(np.abs(bb) > 0)
    bb = bb[nz[0]:] if nz.size else np.array([0.0])
    zx = np.roots(bb) if bb.size > 1 else np.array([], complex)
    zeros = zx * w_s
    # gain in s: B(x)/A(x) with x = s/w_s  ->  b_lead * w_s^(n - deg B) prod(s - z) / prod(s - p)
    deg_b = bb.size - 1
    gain = float(bb[0]) * w_s ** (n - deg_b)
    # numerator factors (highest power first, in s), complex pairs first
    zc = sorted([z for z in zeros if z.imag > 1e-9 * max(1.0, abs(z))], key=abs)
    zr = sorted([z.real for z in zeros if abs(z.imag) <= 1e-9 * max(1.0, abs(z))], key=abs)
    num_factors: list[np.ndarray] = [np.array([1.0, -2 * z.real, abs(z) ** 2]) for z in zc]
    num_factors += [np.array([1.0, -z]) for z in zr]
    # denominator factors in s, from the stable parameterization
    dens: list[np.ndarray] = []
    i = 0
    for d in _poly_factors(n):
        if d == 2:
            dens.append(np.array([1.0, np.exp(params[i]) * w_s, np.exp(params[i + 1]) * w_s**2]))
            i += 2
        else:
            dens.append(np.array([1.0, np.exp(params[i]) * w_s]))
            i += 1
    # linear denominator first (like fmus.plants.nominal_sections), then quadratics by frequency
    dens.sort(key=lambda d: (len(d), d[-1]))
    # assign numerator factors: quadratic zeros to quadratic sections, linear ones to free slots
    slots = [len(d) - 1 for d in dens]
    nums: list[np.ndarray] = [np.array([1.0]) for _ in dens]
    for f in sorted(num_factors, key=len, reverse=True):
        deg = len(f) - 1
        for j in range(len(dens)):
            if slots[j] >= deg:
                nums[j] = np.polymul(nums[j], f)
                slots[j] -= deg
                break
        else:  # pragma: no cover - cannot happen with deg B <= n
            raise RuntimeError("numerator degree exceeds denominator degree")
    sections = []
    ref = 1j * w_s
    total = gain
    for j, (nu, de) in enumerate(zip(nums, dens, strict=True)):
        # factors without a full set of zeros get unit gain at the band centre, the rest goes to section 0
        if j > 0 and len(nu) < len(de):
            g = 1.0 / abs(np.polyval(nu, ref) / np.polyval(de, ref))
            total /= g
            nu = nu * g
        nums[j] = nu
    nums[0] = nums[0] * total
    for j, (nu, de) in enumerate(zip(nums, dens, strict=True)):
        nu = np.r_[np.zeros(len(de) - len(nu)), nu]
        sections.append(Section(tuple(map(float, nu)), tuple(map(float, de)), f"G0_{j + 1}"))
    return sections, poles, zeros, gain


def _den_realization(params: np.ndarray, n: int, w_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the all-pole cascade 1/A(s), A(s) = w_s^n A(s / w_s) from the stable factors.

    Each factor is realized in the scaled form of ``controller.sections.Section``; the
    cascade of all-pole sections is controllable, so ``C (sI - A)^-1 B + D``
    spans every numerator of degree <= n as (C, D) varies: linearly.
    """
    secs = []
    i = 0
    for d in _poly_factors(n):
        if d == 2:
            a1, a0 = np.exp(params[i]) * w_s, np.exp(params[i + 1]) * w_s**2
            secs.append(Section((0.0, 0.0, a0), (1.0, a1, a0)))
            i += 2
        else:
            a = np.exp(params[i]) * w_s
            secs.append(Section((0.0, a), (1.0, a)))
            i += 1
    ss = cascade(secs)
    return np.asarray(ss.A, float), np.asarray(ss.B, float)


def _zoh_basis(params: np.ndarray, n: int, r: int, w_s: float, wf: np.ndarray, h: float):
    """Columns phi(z) whose combinations are exactly the ZOH responses of all models with these poles.

    ``G_d(z) = C (zI - A_d)^-1 B_d + D``: linear in (C, D) for fixed (A, B).  The
    relative degree r is imposed linearly: D = 0 for r >= 1, and C A^k B = 0 for
    k < r - 1 (the first Markov parameters vanish), via a null-space basis of C.
    """
    A, B = _den_realization(params, n, w_s)
    Ad, Bd = zoh(A, B, h)
    z = np.exp(1j * wf * h)
    M = z[:, None, None] * np.eye(n)[None] - Ad[None]
    Phi = np.linalg.solve(M, np.broadcast_to(Bd.astype(complex), (z.size, n, 1)))[:, :, 0]
    T = np.eye(n)
    if r >= 2:
        markov = np.stack([np.linalg.matrix_power(A, k) @ B[:, 0] for k in range(r - 1)])
        _, sv, vt = np.linalg.svd(markov)
        T = vt[r - 1:].T                     # C = T c keeps C A^k B = 0, k < r - 1
    cols = Phi @ T
    if r == 0:
        cols = np.hstack([cols, np.ones((z.size, 1))])
    return A, B, T, cols


def _fit_zoh_exact(wf: np.ndarray, Gd: np.ndarray, wt: np.ndarray, n: int, r: int, w_s: float, h: float,
                   p0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Variable projection on the *discrete* misfit sum |wt (G_fit,d - G_d)|^2: exact ZOH, poles stable.

    Returns the denominator parameters and the numerator coefficients in x = s / w_s (low power first).
    """
    def solve(p: np.ndarray):
        A, B, T, cols = _zoh_basis(p, n, r, w_s, wf, h)
        Mw = cols * wt[:, None]
        Mr = np.vstack([Mw.real, Mw.imag])
        rhs = np.concatenate([(wt * Gd).real, (wt * Gd).imag])
        scale = np.linalg.norm(Mr, axis=0)
        scale[scale == 0] = 1.0
        c = np.linalg.lstsq(Mr / scale, rhs, rcond=None)[0] / scale
        return A, B, T, c, cols @ c - Gd

    def resid(p: np.ndarray) -> np.ndarray:
        if not np.all(np.isfinite(p)) or np.abs(p).max() > 50:
            return np.full(2 * wf.size, 1e10)
        res = wt * solve(p)[4]
        return np.concatenate([res.real, res.imag])

    import scipy.optimize  # noqa: PLC0415 - the fit only: designing and checking an experiment needs none

    sol = scipy.optimize.least_squares(resid, p0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15,
                                       max_nfev=200 * (n + 1))
    p = sol.x if np.sum(sol.fun**2) <= np.sum(resid(p0) ** 2) else p0
    A, B, T, c, _ = solve(p)
    C = T @ c[:T.shape[1]]
    D = c[-1] if r == 0 else 0.0
    # numerator B(x) = G(s) A(x) is a polynomial of degree <= n: recover its coefficients exactly from
    # n + 1 points on the circle |x| = 1 (a DFT, perfectly conditioned), never by expanding in s
    K = n + 1
    xk = np.exp(2j * np.pi * np.arange(K) / K)
    sk = w_s * xk
    Gk = np.array([C @ np.linalg.solve(si * np.eye(n) - A, B[:, 0]) + D for si in sk])
    vals = Gk * _den_eval(p, n, xk)
    b = np.real(np.fft.fft(vals) / K)        # b_j = (1/K) sum_k vals_k x_k^-j
    b[n - r + 1:] = 0.0                      # exactly zero by the constraints on (C, D); drop the round-off
    return p, b


def _s_from_z(z: np.ndarray, h: float) -> np.ndarray:
    """Continuous poles ``s = log(z) / h`` of discrete poles (principal branch; a real ``z`` stays real)."""
    z = np.asarray(z, complex)
    real = np.abs(z.imag) <= 1e-12 * np.maximum(1.0, np.abs(z))
    mag = np.maximum(np.abs(z), 1e-300)
    return np.where(real, np.log(mag) + 0j, np.log(np.where(real, 1.0, z))) / h


def _warped_start(wf: np.ndarray, Gd: np.ndarray, wt: np.ndarray, n: int, max_iter: int, h: float,
                  w_s: float) -> tuple[np.ndarray, int]:
    """Start for the exact ZOH fit: the poles of ``G_d`` fitted in the bilinear variable ``q``.

    ``q = (2/h) (z - 1) / (z + 1)`` maps the unit circle onto the imaginary axis,
    ``q = j (2/h) tan(w h / 2)``, and is a Moebius map, so ``G_d(z)`` of an order-n
    model is a rational function of degree n in ``q`` (numerator degree n as
    well).  The continuous-time fit (SK start, variable projection over stable
    factors, scaled variable) at the warped frequencies therefore fits the
    sampled data of an exact-order plant exactly, at any ``h``: a linear start
    in a well-conditioned basis instead of an iteration on the hold correction.
    Its stable ``q``-poles map to ``|z| < 1`` and to ``s = log(z) / h``.
    Returns the log-factor parameters of those ``s``-poles in ``x = s / w_s``.
    """
    wq = (2.0 / h) * np.tan(0.5 * wf * h)
    w_q = float(np.sqrt(wq.min() * wq.max()))
    pq, _, _, it = _fit_fixed(1j * wq / w_q, Gd, wt, n, n, max_iter)
    q = _den_roots(pq, n) * w_q
    z = (1.0 + 0.5 * h * q) / (1.0 - 0.5 * h * q)
    return _factors_from_roots(_s_from_z(z, h) / w_s, n), it


# Reproducibility contract of fit_model: a fit without warnings moves by at most FIT_RTOL (relative, in
# poles, zeros and gain) when the measured response changes by DATA_RTOL relative (rounding-level
# differences between machines, BLAS kernels or integrators); beyond that it says so in FitResult.warnings.
FIT_RTOL = 1e-6
DATA_RTOL = 1e-12
_PROBE = 1e-9          # relative size of the seeded data perturbation that measures the sensitivity
_RIVAL_RATIO = 2.0     # another local optimum with a misfit within this factor of the best: not unique
_ERROR_WARN = 0.1      # max relative fit error above which the order does not represent the data
_FAR = 100.0           # a pole or zero this many times above the band's top: the data do not place it


def _root_distance(est: np.ndarray, ref: np.ndarray, floor: float) -> float:
    """Max over ``ref`` of the distance to the nearest root of ``est``, relative to ``max(|ref|, floor)``."""
    est, ref = np.asarray(est, complex), np.asarray(ref, complex)
    if ref.size == 0 or est.size == 0:
        return 0.0 if ref.size == est.size else np.inf
    d = np.abs(est[None, :] - ref[:, None]).min(axis=1)
    return float(np.max(d / np.maximum(np.abs(ref), floor)))


def model_distance(a: FitResult, b: FitResult) -> float:
    """Largest relative difference of poles, zeros and gain between two fits (the FIT_RTOL measure)."""
    floor = 1e-6 * a.w_scale
    return max(_root_distance(a.poles, b.poles, floor), _root_distance(b.poles, a.poles, floor),
               _root_distance(a.zeros, b.zeros, floor), _root_distance(b.zeros, a.zeros, floor),
               abs(a.gain / b.gain - 1) if b.gain else np.inf)


def _diagnose(fit: FitResult, Gd: np.ndarray, refit, score: float,
              rivals: list[tuple[float, np.ndarray]]) -> None:
    """Condition, uniqueness and residual checks; fills ``fit.info`` and ``fit.warnings``.

    The condition number is measured, not estimated from a Jacobian: the chosen
    optimum is re-polished on the data times ``1 + _PROBE e`` (``e`` a seeded complex
    Gaussian vector) and ``condition = model_distance / _PROBE``, the relative change of
    poles, zeros and gain per relative change of the data (it includes the root
    finding, where a Jacobian in the coefficients would not).
    """
    e = np.random.default_rng(0).standard_normal((2, Gd.size))
    p2, b2 = refit(Gd * (1.0 + _PROBE * (e[0] + 1j * e[1]) / np.sqrt(2.0)))
    m = fit.order - fit.rel_degree
    try:
        _, poles2, zeros2, gain2 = _sections_from(p2, b2, fit.order, m, fit.w_scale)
        other = FitResult(poles=poles2, zeros=zeros2, gain=gain2, sections=[], order=fit.order,
                          rel_degree=fit.rel_degree, band=fit.band, w=fit.w, G_target=Gd, G_fit=Gd,
                          rel_error=fit.rel_error, iterations=0, h=fit.h, w_scale=fit.w_scale)
        cond = model_distance(fit, other) / _PROBE
    except (ValueError, np.linalg.LinAlgError, ZeroDivisionError):
        cond = np.inf
    fit.info.update({"condition": cond, "misfit": score, "rival_misfits": [float(s) for s, _ in rivals]})
    band = f"{fit.band[0]:g}-{fit.band[1]:g} rad/s"
    if not cond * DATA_RTOL <= FIT_RTOL:
        fit.warnings.append(
            f"ill-conditioned fit: a relative change of {DATA_RTOL:g} in the measured response moves the "
            f"poles/zeros/gain by up to {cond * DATA_RTOL:.2g} (condition {cond:.3g}); the data do not "
            f"determine an order-{fit.order} model over {band}: lower the order or the relative degree, "
            "or widen the band")
    floor = 1e-6 * fit.w_scale
    for s_, poles_ in rivals:
        # a rival within a factor of the best misfit, or one that also matches the data to FIT_RTOL (a
        # pole-zero pair the data cannot place): either way the data do not single out one model
        tie = s_ <= _RIVAL_RATIO * score + Gd.size * FIT_RTOL**2
        if tie and _root_distance(poles_, fit.poles, floor) > 1e-3:
            where = ", ".join(f"{q:.5g}" for q in poles_)
            fit.warnings.append(
                f"not unique: another start reaches different poles ({where}) "
                f"with a misfit {s_ / score if score > 0 else np.inf:.3g} x the best; the answer may differ "
                "between machines: lower the order, or add lines / periods")
            break
    far = [(kind, r) for kind, roots in (("pole", fit.poles), ("zero", fit.zeros)) for r in roots
           if abs(r) > _FAR * fit.band[1]]
    if far:  # over the band such a root is a constant factor: any other far one fits as well (issue 24)
        where = ", ".join(f"{kind} {r:.5g}" for kind, r in far)
        fit.warnings.append(
            f"beyond the band: {where} rad/s, over {_FAR:g} x the top of {band}, where the data say nothing "
            "about them (any other such value fits as well): the order or relative degree is too high for "
            "this band; lower them, or give a --band that covers the plant's dynamics")
    if fit.fit_error > _ERROR_WARN:
        fit.warnings.append(
            f"order {fit.order} does not represent the data: max relative fit error {fit.fit_error:.3g} "
            f"over {band}; raise the order or narrow the band")


def fit_model(
    w: np.ndarray,
    G: np.ndarray,
    *,
    order: int = 3,
    rel_degree: int | None = 0,
    band: tuple[float, float] | None = None,
    h: float | None = None,
    sigma: np.ndarray | None = None,
    max_iter: int = 50,
) -> FitResult:
    """Fit ``B(s)/A(s)``, ``deg A = order``, ``deg B = order - rel_degree``, stable, to a frequency response.

    Parameters
    ----------
    w, G
        Frequencies (rad/s) and measured response.  With ``h`` given, ``G`` is
        the ZOH-sampled ``G_d(e^{j w h})`` and the model's exact ZOH discretization
        is fitted to it (module docstring); with ``h=None`` it is taken as ``G(j w)``.
    order
        Denominator degree n (1..8).
    rel_degree
        n - deg B; ``None`` tries 0..n-1 and keeps the smallest error (a higher
        relative degree wins unless its error is more than 10 % larger).
    band
        (low, high) rad/s; the data outside are not fitted (default: all).
    sigma
        Standard error of ``G``; when given, the weight is
        ``1 / sqrt(|G|^2 rtol^2 + sigma^2)`` with ``rtol = 1e-3``, otherwise the
        relative weight ``1 / |G|``.

    Returns
    -------
    FitResult
        Poles, zeros, gain, the sections of ``controller.sections.Section``, the fit
        quality per frequency.
    """
    w = np.asarray(w, float)
    G = np.asarray(G, complex)
    if not 1 <= order <= 8:
        raise ValueError(f"order must be 1..8, got {order}")
    lo, hi = band if band is not None else (w.min(), w.max())
    sel = (w >= lo * (1 - 1e-9)) & (w <= hi * (1 + 1e-9))
    if sel.sum() < order + 2:
        raise ValueError(f"too few frequencies in band {lo}..{hi} rad/s for order {order}")
    wf, Gd = w[sel], G[sel]
    sig = None if sigma is None else np.asarray(sigma, float)[sel]
    if np.any(~np.isfinite(Gd)) or np.any(Gd == 0):
        raise ValueError("the response has zero or non-finite values in the band")
    w_s = float(np.sqrt(wf.min() * wf.max()))
    x = 1j * wf / w_s
    rels = range(order) if rel_degree is None else [rel_degree]
    for r in rels:
        if not 0 <= r <= order:
            raise ValueError(f"rel_degree must be 0..{order}, got {r}")

    def weights(target: np.ndarray) -> np.ndarray:
        if sig is None:
            return 1.0 / np.abs(target)
        return 1.0 / np.sqrt((1e-3 * np.abs(target)) ** 2 + sig**2)

    best = None
    for r in rels:
        m = order - r
        it_sk = 0
        rivals: list[tuple[float, np.ndarray]] = []
        if not h:
            p, b, err, it_sk = _fit_fixed(x, Gd, weights(Gd), order, m, max_iter)
            corr = np.ones_like(Gd)
        else:
            wd = weights(Gd)

            def misfit(p_: np.ndarray, b_: np.ndarray, m_: int = m, wd_: np.ndarray = wd) -> float:
                secs_ = _sections_from(p_, b_, order, m_, w_s)[0]
                e = wd_ * (zoh_freqresp(secs_, wf, h) - Gd)
                return float(np.sum(np.abs(e) ** 2)) if np.all(np.isfinite(e)) else np.inf

            # starts for the exact fit, each from a linear (Sanathanan-Koerner) fit, no iteration whose
            # path depends on rounding: (a) G_d as a rational function of the bilinear variable (exact for
            # an exact-order plant, any h); continuous fits to the data (b) as is and (c) with the hold's
            # half-step lag removed (close to the answer when w h << 1)
            p_w, it_w = _warped_start(wf, Gd, wd, order, max_iter, h, w_s)
            starts = [p_w]
            it_sk = it_w
            for corr0 in (np.ones_like(Gd), np.exp(0.5j * wf * h)):
                target = Gd * corr0
                p, b, err, it = _fit_fixed(x, target, weights(target), order, m, max_iter)
                it_sk = max(it_sk, it)
                starts.append(p)
            # the answer: the optimum of the exact discrete misfit (ZOH of the continuous model vs data),
            # polished from every start (local minima exist); the others are kept to see whether they tie
            polished = [_fit_zoh_exact(wf, Gd, wd, order, r, w_s, h, p0) for p0 in starts]
            scores = [misfit(*pb) for pb in polished]
            ibest = int(np.argmin(scores))
            p, b = polished[ibest]
            rivals = [(scores[i], _den_roots(pb[0], order) * w_s)
                      for i, pb in enumerate(polished) if i != ibest]
            secs = _sections_from(p, b, order, m, w_s)[0]
            corr = sections_freqresp(secs, wf) / zoh_freqresp(secs, wf, h)
        target = Gd * corr
        secs, poles, zeros, gain = _sections_from(p, b, order, m, w_s)
        Gfit = sections_freqresp(secs, wf)
        rel = np.abs(Gfit / target - 1)
        score = misfit(p, b) if h else float(np.sum(np.abs(weights(Gd) * (Gfit - Gd)) ** 2))
        cand = (float(rel.max()), r, secs, poles, zeros, gain, target, Gfit, rel, it_sk, p, b, score, rivals)
        if best is None or cand[0] < best[0] / 1.1 or (rel_degree is None and cand[0] <= 1.1 * best[0]):
            best = cand
    err, r, secs, poles, zeros, gain, target, Gfit, rel, it, p, b, score, rivals = best
    fit = FitResult(poles=poles, zeros=zeros, gain=gain, sections=secs, order=order, rel_degree=r,
                    band=(float(lo), float(hi)), w=wf, G_target=target, G_fit=Gfit, rel_error=rel,
                    iterations=it, h=h, w_scale=w_s)

    def refit(G_: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # the chosen optimum re-polished on other data, from where it is (the sensitivity, not the start)
        if h:
            return _fit_zoh_exact(wf, G_, weights(Gd), order, r, w_s, h, p)
        return _fit_fixed(x, G_, weights(Gd), order, order - r, max_iter, p_init=p)[:2]

    _diagnose(fit, Gd, refit, score, rivals)
    return fit


# ----------------------------------------------------------------------------------------------------
# 4. Robustness check
# ----------------------------------------------------------------------------------------------------


def delta_m_measured(frf: FRF, G0: control.StateSpace | list[Section]) -> np.ndarray:
    """``Delta_m = G_measured / G0 - 1`` of eq. (1), hold-consistent: both sides ZOH-sampled at ``frf.h``."""
    return frf.G / zoh_freqresp(G0, frf.w, frf.h) - 1.0


def _lti_freqresp(G0: control.LTI, w: np.ndarray) -> np.ndarray:
    """A user's python-control G0 at ``w`` (that object exists only once python-control is loaded)."""
    import control  # noqa: PLC0415

    return np.asarray(control.frequency_response(G0, w).complex).reshape(-1)


def measured_plant(frf: FRF, G0: control.StateSpace | list[Section]):
    """``w -> G0(j w) (1 + Delta_m(w))``: the measured plant as a frequency-response callable.

    ``Delta_m`` is the hold-consistent measured one (:func:`delta_m_measured`) at
    the lines, interpolated linearly in log w between them (and held beyond
    the measured band), so ``controller.robustness`` sees exactly the measured
    ``Delta_m`` at every line.
    """
    dm = delta_m_measured(frf, G0)
    lw = np.log(frf.w)
    G0f = (lambda w: sections_freqresp(G0, w)) if isinstance(G0, list) else (
        lambda w: _lti_freqresp(G0, np.asarray(w, float)))

    def G(w: np.ndarray) -> np.ndarray:
        w = np.atleast_1d(np.asarray(w, float))
        x = np.log(np.clip(w, frf.w.min(), frf.w.max()))
        d = np.interp(x, lw, dm.real) + 1j * np.interp(x, lw, dm.imag)
        return G0f(w) * (1.0 + d)

    return G


def robustness_check(
    frf: FRF,
    G0: control.StateSpace | list[Section],
    ctrl=None,
    *,
    omegas: np.ndarray | None = None,
    v0: float = 0.05,
    theta_bar_max: float | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Conditions (3)/(8) and (19) on the measured response: per frequency, and a verdict table.

    Parameters
    ----------
    frf
        The measurement (ZOH-sampled at ``frf.h``), over the whole measured band.
    G0
        The nominal model (identified or given); compared hold-consistently.
    ctrl
        The chosen controller: anything with ``basis``, ``tau0`` and ``theta``
        (``AdaptiveController``, ``FixedController``, ``controller.design.Design``),
        ``K(s) = tau0 theta^T alpha(s)`` of eq. (10); ``None``: Delta_m only.
    omegas, v0, theta_bar_max
        As ``controller.robustness.robustness_table``.

    Returns
    -------
    per_frequency, verdict
        ``per_frequency``: w, |Delta_m|, |G0 Delta_m|, |G0 K Delta_m| and whether (8)
        holds there.  ``verdict``: ``controller.robustness.robustness_table`` evaluated
        on the measured lines (``G`` = :func:`measured_plant`), with the frequencies
        where (3)/(8) fails, and condition (19) as a *lower bound*: from a frequency
        response only, ``||G0 Delta_m||_1 >= max_w |G - G0|``, so (19) can be shown to
        fail from the data, never to hold.
    """
    import pandas as pd  # noqa: PLC0415

    G0d = zoh_freqresp(G0, frf.w, frf.h)
    dm = frf.G / G0d - 1.0
    per = pd.DataFrame({"w": frf.w, "abs_Delta_m": np.abs(dm), "abs_G0_Delta_m": np.abs(frf.G - G0d),
                        "sigma_rel": frf.sigma / np.abs(frf.G)})
    cols = ["equation", "quantity", "value", "threshold", "holds", "failing_w"]
    if ctrl is None:
        row = {"equation": "(1)", "quantity": "max |Delta_m(jw)| (measured lines)",
               "value": float(np.abs(dm).max()), "threshold": np.nan, "holds": None, "failing_w": ""}
        return per, pd.DataFrame([row], columns=cols)
    from cosim.controller.robustness import laguerre_l1, robustness_table

    G0ss = cascade(G0) if isinstance(G0, list) else G0
    table = robustness_table(G0ss, measured_plant(frf, G0), ctrl, omegas=omegas, v0=v0,
                             theta_bar_max=theta_bar_max, w=frf.w)
    theta = np.asarray(ctrl.theta, float)
    K = ctrl.tau0 * (ctrl.basis.freqresp(frf.w) @ theta)
    # as robustness_table: the paper's G0(j w) K(j w) with the measured (hold-consistent) Delta_m
    G0c = sections_freqresp(G0, frf.w) if isinstance(G0, list) else _lti_freqresp(G0, frf.w)
    loop = np.abs(G0c * K * dm)
    per["abs_G0_K_Delta_m"] = loop
    per["cond_8_holds"] = loop < 1.0
    table["failing_w"] = ""
    table.loc[table["equation"] == "(3)/(8)", "failing_w"] = ", ".join(f"{x:.4g}" for x in frf.w[loop >= 1.0])
    tb = float(np.abs(theta).sum()) if theta_bar_max is None else float(theta_bar_max)
    lower = tb * ctrl.tau0 * float(laguerre_l1(ctrl.basis).max()) * float(per["abs_G0_Delta_m"].max())
    i19 = table.index[table["equation"] == "(19)"]
    table.loc[i19, "quantity"] = "theta_bar_max ||tau0 alpha||_1 ||G0 Delta_m||_1 (lower bound from the data)"
    table.loc[i19, "value"] = lower
    table.loc[i19, "holds"] = False if lower >= 1.0 else None
    # (9) needs ||S||_1, an impulse-response norm a frequency response does not give: evaluate it on the
    # identified loop (G = G0, Delta_m = 0), where S is a realization, and say so
    nominal = robustness_table(G0ss, G0ss, ctrl, v0=v0, theta_bar_max=theta_bar_max, w=frf.w)
    i9 = table.index[table["equation"] == "(9)"]
    table.loc[i9, "quantity"] = "||S||_1 v0 (bound on limsup |y|), on the identified loop (Delta_m = 0)"
    table.loc[i9, "value"] = float(nominal.loc[nominal["equation"] == "(9)", "value"].iloc[0])
    return per, table[cols]
