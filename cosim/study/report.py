"""Metrics of run folders and the report that compares them.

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
write_report(run_dirs, out_dir) -> Path
    metrics.csv, summary.md, report.html (standalone) and figures/*.png.
"""

from __future__ import annotations

import base64
import functools
import html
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


@dataclass
class Robustness:
    """The robustness figures of one (plant, G0, theta) combination and the runs it describes."""

    key: tuple
    label: str
    table: pd.DataFrame
    runs: list[str] = field(default_factory=list)


_ROBUSTNESS_CACHE: dict[tuple, Robustness] = {}


def _robustness_inputs(run: Run) -> tuple | None:
    """(plant, G0, controller kind, N, lam, frequencies, v0, h) when the figures are computable, else None.

    Computable means: the plant is one of ours (``fmus.plants.PLANTS``, so G is
    known exactly) and so is the controller's G0.  The frequencies are the
    controller's design frequencies (theta* block) or, for an adaptive
    controller, the disturbance frequencies present from the start: the theta*
    whose existence Theorem 2 assumes.
    """
    from fmus import plants  # noqa: PLC0415

    scenario = run.info.get("scenario", {}) or {}
    comps = _components(scenario)
    plant = next((c.get("fmu") for c in comps.values() if c.get("fmu") in plants.PLANTS), None)
    ctrl = next((c for c in comps.values() if _block_kind(c).endswith("Controller")), None)
    if plant is None or ctrl is None:
        return None
    kind = _block_kind(ctrl).rpartition(":")[2]
    params = ctrl.get("parameters", {}) or {}
    g0 = params.get("G0", "NominalPlant3")
    if g0 not in plants.PLANTS or kind not in ("AdaptiveController", "FixedController"):
        return None
    dist = next((c for c in comps.values() if _block_kind(c) == "Disturbance"), {})
    dp = dist.get("parameters", {}) or {}
    on = run.markers.get("control_on", 0.0)
    if kind == "FixedController":
        freqs = tuple(float(w) for w in params.get("omegas", ()))
    else:
        freqs = tuple(sorted(
            float(v) for k, v in dp.items()
            if k.startswith("omega_") and float(dp.get("a_" + k[6:], 0.0)) != 0.0
            and float(dp.get("t_on_" + k[6:], 0.0)) <= on
        ))
    if not freqs:
        return None
    h = float((scenario.get("run", {}) or {}).get("step", 1e-4))
    return (plant, g0, kind, int(params.get("N", 50)), params.get("lam"), params.get("rho"), freqs,
            float(dp.get("v0", 0.0)), h)


def robustness_of(run: Run) -> Robustness | None:
    """Robustness figures (``controller.robustness.robustness_table``) for a run, or None.

    For a theta* controller (``FixedController`` with ``omegas``) they describe
    the controller that ran.  For an adaptive run they describe the reference
    theta* of the run's initial frequencies (the final theta-hat is not in the
    run folder, which records |theta-hat| only).  Cached: runs that share plant,
    G0 and design share one computation (a convex program of a few seconds).
    """
    key = _robustness_inputs(run)
    if key is None:
        return None
    if key not in _ROBUSTNESS_CACHE:
        plant, g0, kind, N, lam, rho, freqs, v0, h = key
        table, shift = _robustness_table(plant, g0, N, lam, rho, freqs, v0, h)
        design = (f"eq. (7) design for w = {', '.join(f'{w:g}' for w in freqs)} rad/s, N = {N}; "
                  f"plant {plant}, G0 = {g0}; continuous-time figures")
        if kind == "FixedController":
            label = (f"theta* of this controller: {design} (the run uses theta* moved onto the sampled "
                     f"loop's constraints at h = {h:g} s, |dtheta|/|theta| = {shift:.2g})")
        else:
            label = (f"reference theta* whose existence Theorem 2 assumes (not the run's final theta-hat, "
                     f"which the run folder does not hold): {design}")
        _ROBUSTNESS_CACHE[key] = Robustness(key, label, table)
    return _ROBUSTNESS_CACHE[key]


@functools.lru_cache(maxsize=16)
def _robustness_table(plant, g0, N, lam, rho, freqs, v0, h) -> tuple[pd.DataFrame, float]:
    """theta* design (``controller.design.FixedController``) and its table, shared by the runs needing it."""
    import warnings  # noqa: PLC0415

    from controller.design import FixedController  # noqa: PLC0415
    from controller.robustness import robustness_table  # noqa: PLC0415
    from fmus import plants  # noqa: PLC0415

    G0 = plants.cascade(plants.PLANTS[g0]())
    G = plants.cascade(plants.PLANTS[plant]())
    kw = {} if lam is None else {"lam": lam}
    if rho is not None:
        kw.update(G=G, rho=rho)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # solver's "may be inaccurate": the table re-checks the result
        ctrl = FixedController(G0, h, omegas=list(freqs), N=N, **kw)
        # continuous-time figures of the continuous design (the sampled theta differs by O(w h))
        table = robustness_table(G0, G, ctrl.design, omegas=list(freqs), v0=v0)
    shift = np.linalg.norm(ctrl.theta - ctrl.design.theta) / np.linalg.norm(ctrl.design.theta)
    return table, float(shift)


def robustness_metrics(rob: Robustness) -> dict[str, float]:
    """The table's values as tidy metrics ``robust (eq) quantity``."""
    return {f"robust {r.equation} {r.quantity}": float(r.value) for r in rob.table.itertuples()}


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


def metrics_of(run: Run, rob: Robustness | None = None) -> pd.DataFrame:
    """Tidy metrics (run, window, metric, value) of a loaded run; see :func:`run_metrics`."""
    whole = _run_level_metrics(run)
    if rob is not None:
        whole.update(robustness_metrics(rob))
    noise = whole.get("noise_rms", math.nan)
    rows = [(run.name, RUN_WINDOW, k, v) for k, v in whole.items()]
    for wname, (a, b) in run.windows.items():
        rows += [(run.name, wname, k, v) for k, v in window_metrics(run, a, b, noise).items()]
    return pd.DataFrame(rows, columns=["run", "window", "metric", "value"])


def run_metrics(run_dir: str | Path, robustness: bool = False) -> pd.DataFrame:
    """Tidy metrics table of one run folder: columns ``run``, ``window``, ``metric``, ``value``.

    Windows come from the scenario's ``[report].windows`` (default: before
    control, transient, steady state, after the change at 20 s) plus the
    pseudo-window ``run`` for whole-run figures (noise RMS, convergence times
    after each onset and, with ``robustness=True``, the figures of
    :func:`robustness_of`, which cost a convex design of a few seconds).
    """
    run = load_run(run_dir)
    return metrics_of(run, robustness_of(run) if robustness else None)


# --------------------------------------------------------------------------------------------------
# Tables for people
# --------------------------------------------------------------------------------------------------

#: (column title, window, metric) of the headline table; the acceptance figures of Section IV.
HEADLINE = (
    ("noise RMS", RUN_WINDOW, "noise_rms"),
    ("RMS(y) before", "before", "y_rms"),
    ("RMS(y)/noise steady", "steady", "y_rms_over_noise"),
    ("RMS(y)/noise after", "after", "y_rms_over_noise"),
    ("RMS(y) after", "after", "y_rms"),
    ("conv. after on (s)", RUN_WINDOW, "convergence_after_control_on"),
    ("conv. after change (s)", RUN_WINDOW, "convergence_after_change"),
    ("min atten. steady (dB)", "steady", "min_atten"),
    ("peak u", RUN_WINDOW, "u_peak_max"),
)


def headline_table(metrics: pd.DataFrame, statuses: dict[str, str] | None = None) -> pd.DataFrame:
    """One row per run: the figures the paper's claims are checked against."""
    rows = []
    runs = list(dict.fromkeys(metrics["run"])) if not metrics.empty else []
    for name in list(runs) + [n for n in (statuses or {}) if n not in runs]:
        m = metrics[metrics["run"] == name]
        row: dict[str, object] = {"run": name, "status": (statuses or {}).get(name, "ok")}
        for title, window, metric in HEADLINE:
            mw = m[m["window"] == window]
            if metric == "min_atten":
                vals = mw[mw["metric"].str.startswith("atten_dB[")]["value"].dropna()
                row[title] = float(vals.min()) if len(vals) else math.nan
            elif metric == "u_peak_max":
                vals = m[m["metric"] == "u_peak"]["value"].dropna()
                row[title] = float(vals.max()) if len(vals) else math.nan
            else:
                vals = mw[mw["metric"] == metric]["value"]
                row[title] = float(vals.iloc[0]) if len(vals) else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def read_headline(report_dir: str | Path, statuses: dict[str, str] | None = None) -> pd.DataFrame:
    """The headline table of a written report, read back from its metrics.csv."""
    return headline_table(pd.read_csv(Path(report_dir) / "metrics.csv"), statuses)


def format_headline(table: pd.DataFrame) -> str:
    """The headline table as fixed-width text for the terminal."""
    return table.to_string(index=False, na_rep="-", float_format=lambda v: f"{v:.4g}")


def pivot_window(metrics: pd.DataFrame, window: str) -> pd.DataFrame:
    """Runs as rows, metrics as columns, for one window (first-seen metric order kept)."""
    m = metrics[metrics["window"] == window]
    if m.empty:
        return pd.DataFrame()
    order = list(dict.fromkeys(m["metric"]))
    table = m.pivot_table(index="run", columns="metric", values="value", aggfunc="first", dropna=False)
    runs = list(dict.fromkeys(m["run"]))
    return table.reindex(index=runs, columns=order)


def _fmt(v: object) -> str:
    if isinstance(v, float | np.floating):
        if not np.isfinite(v):
            return "—" if math.isnan(v) else str(v)
        a = abs(float(v))
        return f"{v:.4g}" if a == 0 or 1e-3 <= a < 1e5 else f"{v:.3e}"
    return str(v)


def markdown_table(df: pd.DataFrame, index: bool = True) -> str:
    """A GitHub-flavoured Markdown table (pandas' to_markdown needs tabulate, which we do not ship)."""
    if df.empty:
        return "_(no data)_\n"
    cols = ([df.index.name or ""] if index else []) + [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for idx, row in df.iterrows():
        cells = ([str(idx)] if index else []) + [_fmt(v).replace("|", "\\|") for v in row.to_numpy()]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _html_table(df: pd.DataFrame, index: bool = True) -> str:
    if df.empty:
        return "<p><em>(no data)</em></p>"
    return df.to_html(index=index, na_rep="—", float_format=_fmt, border=0, classes="metrics")


# --------------------------------------------------------------------------------------------------
# The report
# --------------------------------------------------------------------------------------------------

_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
table.metrics { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0 1.5em; }
table.metrics th, table.metrics td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: right; }
table.metrics th { background: #f3f3f3; }
.failed { color: #b00; font-weight: bold; }
figure { margin: 1em 0 2em; } figure img { max-width: 100%; } figcaption { font-size: 0.9em; color: #444; }
code { background: #f5f5f5; padding: 0 0.2em; }
"""


def _unique_names(runs: list[Run]) -> None:
    seen: dict[str, int] = {}
    for run in runs:
        if run.name in seen:
            seen[run.name] += 1
            run.name = f"{run.name}#{seen[run.name]}"
        else:
            seen[run.name] = 1


def write_report(run_dirs, out_dir: str | Path, failures: dict[str, str] | None = None) -> Path:
    """Write the report comparing ``run_dirs`` into ``out_dir``; return the path of report.html.

    Files: ``metrics.csv`` (tidy: run, window, metric, value), ``summary.md``
    (Markdown pivot tables), ``report.html`` (one standalone page, figures
    embedded as base64 PNG) and ``figures/*.png``.

    A run folder whose run.json says ``failed`` is still reported (its
    signals up to the failure are on disk); ``failures`` names runs that left
    no readable folder at all, with their error message, so the report lists
    them instead of silently dropping them.
    """
    from cosim.study import figures  # noqa: PLC0415 - matplotlib only when a report is written

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    failures = dict(failures or {})
    runs: list[Run] = []
    for d in run_dirs:
        try:
            runs.append(load_run(d))
        except UserError as exc:
            failures[Path(d).name] = str(exc)
    if not runs and not failures:
        raise UserError("cosim report: no run folders given")
    _unique_names(runs)

    frames = []
    robust: list[Robustness] = []
    notes: list[str] = []
    for run in runs:
        try:
            rob = robustness_of(run)
        except Exception as exc:  # a figure we cannot compute is left out and said so, never faked
            rob = None
            notes.append(f"{run.name}: robustness figures not computed ({type(exc).__name__}: {exc})")
        if rob is not None:
            if all(r is not rob for r in robust):
                rob.runs = []
                robust.append(rob)
            rob.runs.append(run.name)
        elif not any(n.startswith(run.name + ":") for n in notes):
            notes.append(f"{run.name}: no robustness figures (they need a plant and a G0 of fmus.plants "
                         "and an adaptive or theta* controller)")
        try:
            frames.append(metrics_of(run, rob))
        except Exception as exc:  # one bad run must not take the whole report down
            failures[run.name] = f"metrics failed: {exc}"
    metrics = (
        pd.concat(frames, ignore_index=True)
        if frames
        else pd.DataFrame(columns=["run", "window", "metric", "value"])
    )
    metrics.to_csv(out / "metrics.csv", index=False, float_format="%.10g")

    statuses = {r.name: r.status for r in runs}
    messages = {r.name: str(r.info.get("message", "") or "") for r in runs}
    for name, msg in failures.items():
        statuses[name] = "failed"
        messages[name] = msg
    runs_table = pd.DataFrame(
        [
            {
                "run": name,
                "status": statuses[name],
                "wall time (s)": next((r.info.get("wall_time") for r in runs if r.name == name), None),
                "steps": next((r.info.get("steps") for r in runs if r.name == name), None),
                "message": messages[name],
            }
            for name in statuses
        ]
    )
    headline = headline_table(metrics, statuses)
    windows = [w for w in dict.fromkeys(metrics["window"]) if w != RUN_WINDOW]

    fig_dir = out / "figures"
    fig_dir.mkdir(exist_ok=True)
    figs = figures.make_figures(runs, fig_dir)

    summary = _summary_md(runs_table, headline, metrics, windows, figs, out, robust, notes)
    (out / "summary.md").write_text(summary)
    html_path = out / "report.html"
    html_path.write_text(_report_html(runs_table, headline, metrics, windows, figs, robust, notes))
    return html_path


def _robustness_frame(rob: Robustness) -> pd.DataFrame:
    t = rob.table.copy()
    t["holds"] = t["holds"].map({True: "yes", False: "NO"}).fillna("")
    return t


def _summary_md(runs_table, headline, metrics, windows, figs, out: Path, robust, notes) -> str:
    parts = ["# Jitter-suppression report\n", "## Runs\n", markdown_table(runs_table, index=False)]
    parts += ["\n## Headline metrics\n", markdown_table(headline, index=False)]
    parts += ["\n## Whole run\n", markdown_table(pivot_window(metrics, RUN_WINDOW))]
    for w in windows:
        parts += [f"\n## Window `{w}`\n", markdown_table(pivot_window(metrics, w))]
    parts.append("\n## Robustness figures (controller.robustness)\n")
    for rob in robust:
        parts += [f"\n**{rob.label}** (runs: {', '.join(rob.runs)})\n\n",
                  markdown_table(_robustness_frame(rob), index=False)]
    parts += [f"\n- {n}\n" for n in notes]
    parts.append("\n## Figures\n")
    for fig in figs:
        parts.append(f"\n![{fig.caption}]({fig.path.relative_to(out).as_posix()})\n\n{fig.caption}\n")
    parts.append("\n" + _NOTES_MD)
    return "".join(parts)


_NOTES_MD = (
    "## How the figures are measured\n\n"
    "- RMS and peak over each window `[t_start, t_end)`; `noise_rms` is the RMS of the recorded noise v "
    "of eq. (2).\n"
    "- `atten_dB[w]`: 20 log10(|D(w)|/|Y(w)|), amplitudes from a joint least-squares sinusoid fit "
    "(lock-in) of d and y at the known frequencies over the window; empty where d has no such component.\n"
    "- `convergence_after_X`: seconds after marker X from which the RMS of y over every following 0.5 s "
    f"window stays below {CONVERGENCE_FACTOR} x noise RMS (until the next onset); empty if never.\n"
)


def _embed_png(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _report_html(runs_table, headline, metrics, windows, figs, robust, notes) -> str:
    esc = html.escape
    body = ["<h1>Jitter-suppression report</h1>", "<h2>Runs</h2>"]
    rt = runs_table.copy()
    body.append(_html_table(rt, index=False).replace("<td>failed</td>", '<td class="failed">failed</td>'))
    body += ["<h2>Headline metrics</h2>", _html_table(headline, index=False)]
    body += ["<h2>Whole run</h2>", _html_table(pivot_window(metrics, RUN_WINDOW))]
    for w in windows:
        body += [f"<h2>Window <code>{esc(w)}</code></h2>", _html_table(pivot_window(metrics, w))]
    body.append("<h2>Robustness figures (<code>controller.robustness</code>)</h2>")
    for rob in robust:
        body += [f"<p><strong>{esc(rob.label)}</strong> (runs: {esc(', '.join(rob.runs))})</p>",
                 _html_table(_robustness_frame(rob), index=False)]
    if notes:
        body.append("<ul>" + "".join(f"<li>{esc(n)}</li>" for n in notes) + "</ul>")
    body.append("<h2>Figures</h2>")
    for fig in figs:
        body.append(
            f'<figure><img alt="{esc(fig.caption)}" src="{_embed_png(fig.path)}">'
            f"<figcaption>{esc(fig.caption)}</figcaption></figure>"
        )
    notes = "".join(f"<li>{esc(line[2:])}</li>" for line in _NOTES_MD.splitlines() if line.startswith("- "))
    body.append(f"<h2>How the figures are measured</h2><ul>{notes}</ul>")
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        "<title>Jitter-suppression report</title>"
        f"<style>{_CSS}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )
