"""Frequency response measured from a plant FMU, and the Fig. 2 Bode plot (G vs G0).

The measurement treats the FMU as a black box, as a test engineer would:
a sampled sine u_k = sin(w t_k), held over each communication step h, goes in
through the FMI API; the sampled output y_k comes out.  After the switch-on
transient has decayed, y_k = Im(G_d e^{j w t_k}) exactly, where
G_d = G_d(e^{j w h}) is the response of the ZOH-equivalent discrete plant; a
least-squares fit of a sin + b cos over a window gives G_d = a + j b.
For w h -> 0, G_d -> G(j w) (the hold adds a lag of w h / 2).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave


class _RawSlave:
    """Minimal-overhead stepping of a Co-Simulation FMU (FMI 2 or 3) through its C API.

    fmpy loads and instantiates; the hot loop calls the C functions directly so a
    measurement of many thousand steps per frequency takes milliseconds.
    """

    def __init__(self, path: str | Path, input_name: str = "u", output_name: str = "y"):
        self.md = read_model_description(str(path))
        self.version = int(self.md.fmiVersion[0])
        vr = {v.name: v.valueReference for v in self.md.modelVariables}
        if input_name not in vr or output_name not in vr:
            raise ValueError(f"{path}: needs variables {input_name!r} and {output_name!r}")
        self._unzip = extract(str(path))
        cls = FMU2Slave if self.version == 2 else FMU3Slave
        token = self.md.guid if self.version == 2 else self.md.instantiationToken
        self.fmu = cls(guid=token, unzipDirectory=self._unzip,
                       modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="bode")
        self.fmu.instantiate()
        self._vr_u = (ctypes.c_uint32 * 1)(vr[input_name])
        self._vr_y = (ctypes.c_uint32 * 1)(vr[output_name])
        self._u = (ctypes.c_double * 1)()
        self._y = (ctypes.c_double * 1)()
        lib, p = self.fmu.dll, ctypes.c_void_p
        if self.version == 2:
            self._set, self._get, self._step = lib.fmi2SetReal, lib.fmi2GetReal, lib.fmi2DoStep
            self._set.argtypes = self._get.argtypes = [p, p, ctypes.c_size_t, p]
            self._step.argtypes = [p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        else:
            self._set, self._get, self._step = lib.fmi3SetFloat64, lib.fmi3GetFloat64, lib.fmi3DoStep
            self._set.argtypes = self._get.argtypes = [p, p, ctypes.c_size_t, p, ctypes.c_size_t]
            self._step.argtypes = [p, ctypes.c_double, ctypes.c_double, ctypes.c_bool, p, p, p, p]
            self._flags = [ctypes.c_bool() for _ in range(3)]
            self._last = ctypes.c_double()
        for f in (self._set, self._get, self._step):
            f.restype = ctypes.c_int

    def start(self) -> None:
        f = self.fmu
        if self.version == 2:
            f.setupExperiment(startTime=0.0)
            f.enterInitializationMode()
        else:
            f.enterInitializationMode(startTime=0.0)
        f.exitInitializationMode()

    def run(self, u: np.ndarray, h: float) -> np.ndarray:
        """y_k for inputs u_k held over [k h, (k + 1) h); the FMU starts from its current state at t = 0."""
        c = self.fmu.component
        y = np.empty(len(u))
        uval, yval = self._u, self._y
        set_, get, step = self._set, self._get, self._step
        extra = (1,) if self.version == 3 else ()
        tail = ((True, *[ctypes.byref(x) for x in self._flags], ctypes.byref(self._last))
                if self.version == 3 else (1,))
        for k in range(len(u)):
            uval[0] = u[k]
            if set_(c, self._vr_u, 1, uval, *extra) or get(c, self._vr_y, 1, yval, *extra):
                raise RuntimeError(f"FMI get/set failed at step {k}")
            y[k] = yval[0]
            if step(c, k * h, h, *tail):
                raise RuntimeError(f"doStep failed at t = {k * h}")
        return y

    def reset(self) -> None:
        self.fmu.reset()

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def _fit(y: np.ndarray, theta: np.ndarray) -> complex:
    """Least-squares a, b of y = a sin(theta) + b cos(theta): G_d = a + j b."""
    X = np.column_stack([np.sin(theta), np.cos(theta)])
    (a, b), *_ = np.linalg.lstsq(X, y, rcond=None)
    return complex(a, b)


def measure_frequency_response(fmu_path: str | Path, w: np.ndarray | float, h: np.ndarray | float = 1e-4,
                               settle: np.ndarray | float = 0.6, window: float = 0.1,
                               ramp: np.ndarray | float = 0.0,
                               max_window: float = 1.0, input_name: str = "u",
                               output_name: str = "y") -> np.ndarray:
    """Measured G_d(e^{j w h}) of a SISO Co-Simulation FMU at the frequencies ``w`` (rad/s).

    Parameters
    ----------
    fmu_path
        Plant FMU (FMI 2.0 or 3.0 Co-Simulation) with input ``input_name``, output ``output_name``.
    w
        Frequencies in rad/s, each below its Nyquist frequency pi/h.
    h
        Communication step (scalar, or one per frequency): the sine is sampled and held at it.
    settle
        Time for the switch-on transient to decay before the fit window, in s (scalar or one
        per frequency; about 10 / slowest decay rate: 0.6 s suits BeamPlant19's 180 Hz mode).
    window
        Least-squares window in s; extended to two periods of w, up to ``max_window``.
    ramp
        Duration of a raised-cosine switch-on of the sine within ``settle`` (0: sudden start);
        a smooth start excites the lightly damped modes less, allowing a shorter settle.
    max_window
        Longest least-squares window in s.
    input_name, output_name
        The FMU's input and output variables (default ``u``, ``y``).

    Returns
    -------
    Complex response G_d(e^{j w h}), one per frequency.
    """
    w = np.atleast_1d(np.asarray(w, float))
    hs, settles, ramps = (np.broadcast_to(np.asarray(x, float), w.shape) for x in (h, settle, ramp))
    if np.any(w <= 0) or np.any(hs <= 0) or np.any(w * hs >= np.pi):
        raise ValueError("need w > 0, h > 0 and w h < pi (below the Nyquist frequency)")
    sim = _RawSlave(fmu_path, input_name, output_name)
    out = np.empty(len(w), complex)
    try:
        for i, (wi, hi, settle_i, ramp_i) in enumerate(zip(w, hs, settles, ramps, strict=True)):
            n_settle = int(np.ceil(settle_i / hi))
            n_win = int(np.ceil(max(window, min(4 * np.pi / wi, max_window)) / hi))
            theta = wi * hi * np.arange(n_settle + n_win)
            u = np.sin(theta)
            if ramp_i > 0:
                # a smooth (raised-cosine) switch-on excites the lightly damped modes far less
                # than a sudden start, so the transient is gone after a much shorter settle
                n_ramp = min(int(np.ceil(ramp_i / hi)), n_settle)
                u[:n_ramp] *= 0.5 - 0.5 * np.cos(np.pi * np.arange(n_ramp) / n_ramp)
            if i:
                sim.reset()
            sim.start()
            y = sim.run(u, hi)
            out[i] = _fit(y[n_settle:], theta[n_settle:])
    finally:
        sim.close()
    return out


def measure_frequency_response_matrix(fmu_path: str | Path, w: np.ndarray | float, inputs: list[str],
                                      outputs: list[str], **kwargs) -> np.ndarray:
    """Measured p x m response matrix of a MIMO Co-Simulation FMU, shape (len(w), p, m).

    Each input in turn carries the sampled sine (the others stay at their start value 0);
    every output is fitted, as in :func:`measure_frequency_response` (same keyword arguments).
    """
    w = np.atleast_1d(np.asarray(w, float))
    out = np.empty((w.size, len(outputs), len(inputs)), complex)
    for j, u in enumerate(inputs):
        for i, y in enumerate(outputs):
            out[:, i, j] = measure_frequency_response(fmu_path, w, input_name=u, output_name=y, **kwargs)
    return out


def plot_bode_2x2(out_png: str | Path, n_freq: int = 13) -> Path:
    """Fig. 2 for the tip/tilt plant: the 2 x 2 Bode magnitudes of BeamPlant2x2 (default c).

    Lines: analytic (``fmus.plants.freqresp2x2``).  Markers: measured from the FMU with a
    sampled sine on one input at a time, h = min(1e-4, 0.05 / w).

    Parameters
    ----------
    out_png : str or path-like
        The PNG to write (its path is returned).
    n_freq : int
        Number of measured frequencies.
    """
    from matplotlib.figure import Figure

    from .build import fmu_path
    from .plants import AXES, freqresp2x2

    w_line = np.logspace(0, 4, 800)
    w_meas = np.logspace(0, 4, n_freq)
    h = np.minimum(1e-4, 0.05 / w_meas)
    names_u, names_y = [f"u_{a}" for a in AXES], [f"y_{a}" for a in AXES]
    g = freqresp2x2(w_line)
    m = measure_frequency_response_matrix(fmu_path("BeamPlant2x2"), w_meas, names_u, names_y, h=h,
                                          settle=0.3, ramp=0.2)
    fig = Figure(figsize=(8, 6))
    axes = fig.subplots(2, 2, sharex=True, sharey=True)
    for i in range(2):
        for j in range(2):
            ax = axes[i, j]
            ax.semilogx(w_line, 20 * np.log10(np.abs(g[:, i, j])), label="analytic")
            ax.semilogx(w_meas, 20 * np.log10(np.abs(m[:, i, j])), "o", mfc="none", label="FMU, measured")
            ax.set_title(f"{names_u[j]} -> {names_y[i]}", fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
    axes[1, 0].set_xlabel("frequency (rad/s)")
    axes[1, 1].set_xlabel("frequency (rad/s)")
    axes[0, 0].set_ylabel("magnitude (dB)")
    axes[1, 0].set_ylabel("magnitude (dB)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("BeamPlant2x2: Bode magnitude matrix (diagonal: each axis; off-diagonal: coupling c)")
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    return out


def zoh_response(sections_or_ss, w: np.ndarray, h: float) -> np.ndarray:
    """Analytic G_d(e^{j w h}) = C (z I - Phi)^{-1} Gamma + D of the exact ZOH discretization."""
    import scipy.linalg

    from .lti import state_space

    A, B, C, D = state_space(sections_or_ss)
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = A * h, B * h
    E = scipy.linalg.expm(M)
    Phi, Gam = E[:n, :n], E[:n, n]
    return np.array([C @ np.linalg.solve(np.exp(1j * wi * h) * np.eye(n) - Phi, Gam) + D
                     for wi in np.atleast_1d(w)])


def _measurement_file(fmu: Path, w: np.ndarray, h: np.ndarray, settle: float, ramp: float) -> Path:
    """Where :func:`measured_once` keeps this measurement: beside the build, keyed by what decides it.

    Parameters
    ----------
    fmu : path-like
        The built FMU archive.
    w, h : ndarray
        Frequencies (rad/s) and their sample steps (s).
    settle, ramp : float
        As :func:`measure_frequency_response`.

    Returns
    -------
    Path
        ``<build>/measured/<FMU>_<hash>.npy`` (it may not exist yet).
    """
    digest = hashlib.sha256(Path(fmu).read_bytes())
    digest.update(Path(__file__).read_bytes())
    for x in (w, h, settle, ramp):
        digest.update(np.ascontiguousarray(x, float).tobytes())
    return Path(fmu).parent.parent / "measured" / f"{Path(fmu).stem}_{digest.hexdigest()[:24]}.npy"


def measured_once(fmu: Path, w: np.ndarray, h: np.ndarray, settle: float, ramp: float,
                  measure: Callable[..., np.ndarray] = measure_frequency_response) -> np.ndarray:
    """:func:`measure_frequency_response` of a built FMU, kept beside the build for the next report.

    The key is the FMU archive's bytes, this module's source and the arguments: the same binary
    measured by the same code at the same points gives the same numbers (the measurement is
    deterministic), so every report after the first draws Fig. 2 without stepping the FMUs again
    (2.4 s of each report of the Fig. 5 plant pair here).  An unwritable build folder only means
    no reuse.  ``measure`` (same arguments as :func:`measure_frequency_response`) does a missing
    measurement: a study passes one that runs it in a supervised child.
    """
    path = _measurement_file(fmu, w, h, settle, ramp)
    try:
        return np.load(path)
    except (OSError, ValueError):
        pass
    m = measure(fmu, w, h, settle=settle, ramp=ramp)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.npy")
        np.save(tmp, m)
        os.replace(tmp, path)  # whole or absent: a reader never loads a half-written file
    except OSError:
        pass
    return m


def plot_fig2(out_png: str | Path, n_freq: int = 25,
              measure: Callable[..., np.ndarray] | None = None) -> Path:
    """Fig. 2: Bode plot of G (BeamPlant19) and G0 (NominalPlant3, eq. (20)).

    Lines: analytic responses (``fmus.plants.freqresp``).  Markers: measured from
    the FMUs with a sampled sine, h = min(1e-4, 0.05 / w) so the hold lag stays
    below 1.5 degrees.  Takes a few seconds the first time (``measured_once``).

    Parameters
    ----------
    out_png : str or path-like
        The PNG to write (its path is returned).
    n_freq : int
        Number of measured frequencies.
    measure : callable, optional
        What ``measured_once`` calls for a measurement it has not kept (default
        :func:`measure_frequency_response`, in this process; a study runs it in a supervised child).
    """
    measure = measure_frequency_response if measure is None else measure
    from matplotlib.figure import Figure  # no pyplot: no global backend or figure state touched

    from .build import fmu_path
    from .plants import beam_sections, freqresp, nominal_sections

    w_line = np.logspace(0, 4, 800)
    w_meas = np.logspace(0, 4, n_freq)
    h = np.minimum(1e-4, 0.05 / w_meas)
    curves = [("G (BeamPlant19, order 19)", beam_sections(), "BeamPlant19", 0.3, "C0"),
              ("G0 (NominalPlant3, eq. (20))", nominal_sections(), "NominalPlant3", 0.1, "C1")]
    fig = Figure(figsize=(7, 6))
    ax_m, ax_p = fig.subplots(2, 1, sharex=True)
    for label, sections, name, settle, color in curves:
        g = freqresp(sections, w_line)
        m = measured_once(fmu_path(name), w_meas, h, settle, settle * 2 / 3, measure=measure)
        ax_m.semilogx(w_line, 20 * np.log10(np.abs(g)), color=color, label=f"{label}, analytic")
        ax_m.semilogx(w_meas, 20 * np.log10(np.abs(m)), "o", color=color, mfc="none",
                      label=f"{name} FMU, measured")
        ax_p.semilogx(w_line, np.degrees(np.unwrap(np.angle(g))), color=color)
        ph = np.degrees(np.unwrap(np.angle(m)))
        # put the measured phase on the same branch as the analytic curve
        ref = np.degrees(np.unwrap(np.angle(freqresp(sections, w_meas))))
        ph += 360.0 * np.round((ref - ph) / 360.0)
        ax_p.semilogx(w_meas, ph, "o", color=color, mfc="none")
    ax_m.set_ylabel("magnitude (dB)")
    ax_p.set_ylabel("phase (deg)")
    ax_p.set_xlabel("frequency (rad/s)")
    ax_m.legend(fontsize=8)
    ax_m.set_title("Fig. 2: Bode plot of the full-order G(s) and the nominal G0(s)")
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    return out
