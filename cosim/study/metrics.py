"""Metrics of run folders: signal metrics (numpy only) and the tidy table of one run.

A run folder (see ARCHITECTURE.md) holds ``signals.parquet`` (a ``time``
column and one column per recorded alias) and ``run.json``.  This module reads
only those two files, so it works on any run, ours or a user's.

Signals it looks for, by alias: ``y`` (the measured output of eq. (1),
y = G[u] + d), ``u``, ``d`` (= d_s + v of eq. (2)), ``v`` (the noise alone),
and the controller's internal signals ``theta_norm``, ``lambda_min_P``,
``saturated``.  Any of them may be missing; metrics that need it are then
left out (never invented).

Public API
----------
run_metrics(run_dir) -> DataFrame
    tidy table (``run``, ``window``, ``metric``, ``value``) for one run.
load_run(run_dir) -> Run
    the run folder, loaded, with its windows, markers and disturbance frequencies.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from cosim.engine.errors import UserError

#: Width of the sliding RMS window used for the convergence time (s).
CONVERGENCE_WIDTH = 0.5
#: y has converged when its sliding RMS stays below this multiple of the noise RMS.
CONVERGENCE_FACTOR = 1.5
#: Window "run" holds whole-run metrics (noise level, convergence times, robustness figures).
RUN_WINDOW = "run"
#: Markers that start a transient, after which a convergence time is measured.
ONSET_MARKERS = ("control_on", "change")


# --------------------------------------------------------------------------------------------------
# Signal metrics: plain numpy, no knowledge of run folders
# --------------------------------------------------------------------------------------------------


def rms(x: np.ndarray) -> float:
    """Root mean square of the samples ``x`` (NaN for an empty window)."""
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def peak(x: np.ndarray) -> float:
    """Largest absolute value of the samples ``x`` (NaN for an empty window)."""
    x = np.asarray(x, float)
    return float(np.max(np.abs(x))) if x.size else math.nan


def fit_sinusoids(t: np.ndarray, x: np.ndarray, omegas) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares fit of ``c + sum_i a_i sin(omega_i t + phi_i)`` at known frequencies.

    This is a multi-frequency lock-in: with the frequencies known, the
    amplitudes and phases enter linearly through ``a sin(w t + phi) =
    a cos(phi) sin(w t) + a sin(phi) cos(w t)``, so one linear least-squares
    problem gives all of them jointly (no leakage between close frequencies,
    unlike a single windowed DFT bin).  Time is centred on the window before
    building the regressors, which keeps the columns well conditioned; the
    returned phases refer to the absolute time ``t``.

    Parameters
    ----------
    t, x : arrays of the same length
        Sample times (s) and samples.
    omegas : sequence of float
        Frequencies (rad/s), distinct and nonzero.

    Returns
    -------
    amplitude, phase : ndarray
        ``a_i >= 0`` and ``phi_i`` (rad, in (-pi, pi]) per frequency.
    residual_rms : float
        RMS of what the fit leaves unexplained (noise and other components).
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    w = np.asarray(omegas, float)
    if t.shape != x.shape or t.ndim != 1:
        raise ValueError("fit_sinusoids: t and x must be 1-D arrays of the same length")
    if w.size == 0:
        return np.zeros(0), np.zeros(0), rms(x - x.mean()) if x.size else math.nan
    if t.size < 2 * w.size + 1:
        raise ValueError(f"fit_sinusoids: {t.size} samples cannot determine {w.size} sinusoids")
    tc = t.mean()
    arg = np.outer(t - tc, w)
    regressors = np.hstack([np.ones((t.size, 1)), np.sin(arg), np.cos(arg)])
    coef, *_ = np.linalg.lstsq(regressors, x, rcond=None)
    s, c = coef[1 : 1 + w.size], coef[1 + w.size :]
    amplitude = np.hypot(s, c)
    # a sin(w (t - tc) + p) = a sin(w t + p - w tc): shift the phase back to absolute time
    phase = np.angle(np.exp(1j * (np.arctan2(c, s) - w * tc)))
    residual = x - regressors @ coef
    return amplitude, phase, rms(residual)


def attenuation_db(t: np.ndarray, y: np.ndarray, d: np.ndarray, omegas) -> np.ndarray:
    """Attenuation ``20 log10(|D(w)| / |Y(w)|)`` in dB at each known frequency.

    ``D`` and ``Y`` are the amplitudes fitted by :func:`fit_sinusoids` on the
    same window; positive numbers mean y holds less of that sinusoid than the
    disturbance d.  Where d does not contain the frequency in this window
    (its fitted amplitude is within 10 standard errors of zero, e.g. a
    sinusoid that is only switched on later) the entry is NaN.
    """
    a_d, _, res_d = fit_sinusoids(t, d, omegas)
    a_y, _, _ = fit_sinusoids(t, y, omegas)
    # Standard error of one amplitude estimate for white residuals: res * sqrt(2 / n).
    floor = 10.0 * res_d * math.sqrt(2.0 / max(len(t), 1))
    out = np.full(a_d.shape, math.nan)
    present = a_d > max(floor, 1e-12)
    with np.errstate(divide="ignore"):
        out[present] = 20.0 * np.log10(a_d[present] / a_y[present])
    return out


def sliding_rms(t: np.ndarray, x: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
    """RMS of ``x`` over each window ``[t_k, t_k + width)`` that fits in the record.

    Returns the window start times and their RMS values; computed from a
    cumulative sum of squares, so it costs O(n) for any width.
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    if t.size < 2:
        return np.zeros(0), np.zeros(0)
    dt = float(np.median(np.diff(t)))
    m = max(int(round(width / dt)), 1)
    if t.size < m:
        return np.zeros(0), np.zeros(0)
    c = np.concatenate([[0.0], np.cumsum(x * x)])
    ms = (c[m:] - c[:-m]) / m
    return t[: t.size - m + 1], np.sqrt(np.maximum(ms, 0.0))


def convergence_time(
    t: np.ndarray,
    y: np.ndarray,
    onset: float,
    threshold: float,
    width: float = CONVERGENCE_WIDTH,
    until: float | None = None,
) -> float:
    """Seconds after ``onset`` from which the sliding RMS of y stays below ``threshold``.

    The sliding RMS at ``t_k`` is taken over ``[t_k, t_k + width)``; "stays
    below" is checked for every window that starts in ``[onset, until]`` and
    ends by ``until`` (default: the end of the record).  Returns 0.0 when y is
    already below the threshold at the onset, NaN when it never settles.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    end = t[-1] if until is None else min(until, t[-1])
    sel = (t >= onset) & (t <= end + 0.5 * (t[1] - t[0] if t.size > 1 else 0.0))
    starts, r = sliding_rms(t[sel], y[sel], width)
    if r.size == 0 or not np.isfinite(threshold):
        return math.nan
    above = np.flatnonzero(~(r < threshold))
    if above.size == 0:
        return float(starts[0] - onset) if starts[0] > onset else 0.0
    k = above[-1] + 1
    if k >= r.size:
        return math.nan
    return float(starts[k] - onset)


def time_in_saturation(t: np.ndarray, saturated: np.ndarray) -> float:
    """Time (s) during which the saturation flag is set (> 0.5), ZOH between samples."""
    t = np.asarray(t, float)
    s = np.asarray(saturated, float)
    if t.size < 2:
        return 0.0
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2]))
    return float(np.sum(dt[s > 0.5]))


# --------------------------------------------------------------------------------------------------
# Run folders
# --------------------------------------------------------------------------------------------------


@dataclass
class Run:
    """A run folder, loaded: signals, run.json and what the report needs from them."""

    name: str
    path: Path
    signals: pd.DataFrame
    info: dict
    windows: dict[str, tuple[float, float]] = field(default_factory=dict)
    frequencies: list[float] = field(default_factory=list)
    markers: dict[str, float] = field(default_factory=dict)

    @property
    def status(self) -> str:
        return str(self.info.get("status", "unknown"))

    @property
    def t(self) -> np.ndarray:
        return self.signals["time"].to_numpy()

    def has(self, alias: str) -> bool:
        return alias in self.signals.columns

    def col(self, alias: str) -> np.ndarray:
        return self.signals[alias].to_numpy(dtype=float)


def _components(scenario: dict) -> dict:
    comps = scenario.get("components", {})
    return comps if isinstance(comps, dict) else {}


def _block_kind(comp: dict) -> str:
    return str(comp.get("block", comp.get("fmu", "")))


def _find_marker_defaults(scenario: dict, start: float) -> dict[str, float]:
    """Markers read off the scenario itself: controller t_on/t_freeze, freeze events, late sinusoids."""
    markers: dict[str, float] = {}
    for comp in _components(scenario).values():
        kind = _block_kind(comp)
        params = comp.get("parameters", {}) or {}
        if kind.endswith("Controller"):
            if "t_on" in params and float(params["t_on"]) > start:
                markers.setdefault("control_on", float(params["t_on"]))
            if params.get("t_freeze") is not None:
                markers.setdefault("freeze", float(params["t_freeze"]))
        if Path(kind).stem == "Disturbance" or kind == "Disturbance":
            late = [
                float(v)
                for k, v in params.items()
                if k.startswith("t_on_") and float(v) > start and float(params.get("a_" + k[5:], 1.0)) != 0.0
            ]
            if late:
                markers.setdefault("change", min(late))
    for ev in scenario.get("events", []) or []:
        action = ev.get("action")
        if action == "freeze":
            markers.setdefault("freeze", float(ev["time"]))
        elif action == "enable":
            markers.setdefault("control_on", float(ev["time"]))
    return markers


def _find_frequencies(scenario: dict) -> list[float]:
    """Disturbance frequencies omega_i of eq. (2) from the Disturbance component's parameters."""
    out: list[float] = []
    for comp in _components(scenario).values():
        kind = _block_kind(comp)
        if not (kind == "Disturbance" or Path(kind).stem == "Disturbance"):
            continue
        params = comp.get("parameters", {}) or {}
        for k, v in params.items():
            if k.startswith("omega_") and float(params.get("a_" + k[6:], 0.0)) != 0.0:
                out.append(float(v))
    return sorted(set(out))


def _default_windows(start: float, stop: float, markers: dict[str, float]) -> dict[str, tuple[float, float]]:
    """Windows of Section IV when the scenario gives none: before / transient / steady / after."""
    on = markers.get("control_on", start)
    change = markers.get("change", 20.0 if stop > 20.0 else stop)
    windows = {}
    if on > start:
        windows["before"] = (start, on)
    windows["transient"] = (on, min(on + 1.5, stop))
    windows["steady"] = (min(on + 1.5, stop), min(markers.get("freeze", change), change))
    if stop > change + 2.0:
        windows["after"] = (change + 2.0, stop)
    return windows


def load_run(run_dir: str | Path) -> Run:
    """Read a run folder; raise ``UserError`` naming the folder when it is not one."""
    path = Path(run_dir)
    sig = path / "signals.parquet"
    meta = path / "run.json"
    if not path.is_dir():
        raise UserError(f"{path}: no such run folder (give a folder written by `cosim run`)")
    if not sig.is_file():
        raise UserError(f"{path}: no signals.parquet here; give a run folder written by `cosim run`")
    info: dict = {}
    if meta.is_file():
        try:
            info = json.loads(meta.read_text())
        except json.JSONDecodeError as exc:
            raise UserError(f"{meta}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    try:
        signals = pd.read_parquet(sig)
    except Exception as exc:  # pyarrow raises several types for a damaged file
        raise UserError(f"{sig}: cannot be read as Parquet ({exc})") from None
    if "time" not in signals.columns:
        raise UserError(f"{sig}: has no 'time' column (columns: {', '.join(signals.columns)})")
    scenario = info.get("scenario", {}) or {}
    t = signals["time"].to_numpy()
    start = float(t[0]) if t.size else 0.0
    stop = float(t[-1]) if t.size else 0.0
    hints = scenario.get("report", {}) or {}
    markers = _find_marker_defaults(scenario, start)
    markers.update({k: float(v) for k, v in (hints.get("markers", {}) or {}).items()})
    if "windows" in hints:
        windows = {k: (float(a), float(b)) for k, (a, b) in hints["windows"].items()}
    else:
        windows = _default_windows(start, stop, markers)
    freqs = [float(w) for w in hints.get("frequencies", [])] or _find_frequencies(scenario)
    return Run(path.name, path, signals, info, windows, freqs, markers)


def _window_slice(run: Run, a: float, b: float) -> np.ndarray:
    t = run.t
    return (t >= a) & (t < b)


def attenuation_metric(w: float) -> str:
    """Name of the attenuation metric at frequency ``w`` (rad/s), e.g. ``atten_dB[37.3]``."""
    return f"atten_dB[{w:g}]"


def window_metrics(run: Run, a: float, b: float, noise_rms: float) -> dict[str, float]:
    """Metrics of one run over the time window ``[a, b)``."""
    sel = _window_slice(run, a, b)
    t = run.t[sel]
    out: dict[str, float] = {"t_start": a, "t_end": b}
    if t.size == 0:
        return out
    if run.has("y"):
        y = run.col("y")[sel]
        out["y_rms"] = rms(y)
        out["y_peak"] = peak(y)
        if np.isfinite(noise_rms) and noise_rms > 0:
            out["y_rms_over_noise"] = out["y_rms"] / noise_rms
    if run.has("u"):
        u = run.col("u")[sel]
        out["u_rms"] = rms(u)
        out["u_peak"] = peak(u)
    if run.has("v"):
        out["noise_rms"] = rms(run.col("v")[sel])
    if run.has("saturated"):
        out["saturation_time"] = time_in_saturation(t, run.col("saturated")[sel])
    if run.has("y") and run.has("d") and run.frequencies and t.size > 2 * len(run.frequencies) + 1:
        att = attenuation_db(t, run.col("y")[sel], run.col("d")[sel], run.frequencies)
        for w, val in zip(run.frequencies, att, strict=True):
            out[attenuation_metric(w)] = float(val)
    return out



def _run_level_metrics(run: Run) -> dict[str, float]:
    out: dict[str, float] = {}
    noise = rms(run.col("v")) if run.has("v") else math.nan
    if np.isfinite(noise):
        out["noise_rms"] = noise
    out["wall_time"] = float(run.info.get("wall_time", math.nan) or math.nan)
    out["steps"] = float(run.info.get("steps", math.nan) or math.nan)
    if run.has("y") and np.isfinite(noise):
        onsets = sorted((run.markers[k], k) for k in ONSET_MARKERS if k in run.markers)
        for i, (t0, name) in enumerate(onsets):
            until = onsets[i + 1][0] if i + 1 < len(onsets) else None
            out[f"convergence_after_{name}"] = convergence_time(
                run.t, run.col("y"), t0, CONVERGENCE_FACTOR * noise, until=until
            )
    if run.has("saturated"):
        out["saturation_time"] = time_in_saturation(run.t, run.col("saturated"))
    return out


def metrics_of(run: Run, extra: dict[str, float] | None = None) -> pd.DataFrame:
    """Tidy metrics (run, window, metric, value) of a loaded run; see :func:`run_metrics`.

    ``extra``: more whole-run figures for window ``run``, e.g. the robustness
    figures ``cosim.study.robustness.robustness_metrics(robustness_of(run))``
    (computed there: this module does not import the robustness layer built on it).
    """
    whole = _run_level_metrics(run)
    if extra:
        whole.update(extra)
    noise = whole.get("noise_rms", math.nan)
    rows = [(run.name, RUN_WINDOW, k, v) for k, v in whole.items()]
    for wname, (a, b) in run.windows.items():
        rows += [(run.name, wname, k, v) for k, v in window_metrics(run, a, b, noise).items()]
    return pd.DataFrame(rows, columns=["run", "window", "metric", "value"])


def run_metrics(run_dir: str | Path) -> pd.DataFrame:
    """Tidy metrics table of one run folder: columns ``run``, ``window``, ``metric``, ``value``.

    Windows come from the scenario's ``[report].windows`` (default: before
    control, transient, steady state, after the change at 20 s) plus the
    pseudo-window ``run`` for whole-run figures (noise RMS, convergence
    times after each onset).  The robustness figures, which cost a convex
    design of a few seconds, are ``cosim.study.robustness``'s:
    ``metrics_of(run, robustness_metrics(robustness_of(run)))``.
    """
    return metrics_of(load_run(run_dir))

