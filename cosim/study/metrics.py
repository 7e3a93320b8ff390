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
from typing import TYPE_CHECKING, Any

import numpy as np

from cosim.engine.errors import UserError

if TYPE_CHECKING:
    import pandas as pd  # imported where a table is made: `cosim run`'s summary line needs none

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

#: Columns of every tidy metrics table (metrics.csv, compare.csv): one row per (run, window, metric,
#: frequency); ``frequency`` (rad/s) is NaN for metrics that have none, ``unit`` may be empty.
COLUMNS = ["run", "window", "t_start", "t_end", "metric", "frequency", "value", "unit"]
#: Default aliases of the signals the metrics read (the scenario's [report] table can rename them).
ROLES = {"signal": "y", "reference": "d", "noise": "v", "control": "u", "saturated": "saturated"}


@dataclass
class Run:
    """A run folder, loaded: signals, run.json and what the metrics need from them.

    ``signal`` is the alias of the output under study (y of eq. (1) by default),
    ``reference`` that of the disturbance it is compared with (d), ``noise``
    that of the noise alone (v); metrics named ``y_*`` are of ``signal``.
    ``windows`` and ``markers`` are clipped to the recorded time span.
    """

    name: str
    path: Path
    signals: pd.DataFrame
    info: dict
    windows: dict[str, tuple[float, float]] = field(default_factory=dict)
    frequencies: list[float] = field(default_factory=list)
    markers: dict[str, float] = field(default_factory=dict)
    roles: dict[str, str] = field(default_factory=lambda: dict(ROLES))
    warnings: list[str] = field(default_factory=list)

    @property
    def status(self) -> str:
        """The run's status from run.json (``ok``, ``failed``, ...)."""
        return str(self.info.get("status", "unknown"))

    @property
    def t(self) -> np.ndarray:
        """The recorded time column (s)."""
        return self.signals["time"].to_numpy()

    @property
    def start(self) -> float:
        """First recorded time (s), 0 for an empty run."""
        return float(self.t[0]) if len(self.signals) else 0.0

    @property
    def stop(self) -> float:
        """Last recorded time (s), 0 for an empty run."""
        return float(self.t[-1]) if len(self.signals) else 0.0

    @property
    def scenario(self) -> dict:
        """The resolved scenario from run.json."""
        return self.info.get("scenario", {}) or {}

    def has(self, alias: str) -> bool:
        """Whether ``alias`` (or the signal playing role ``alias``, e.g. "y") was recorded."""
        return self.alias(alias) in self.signals.columns

    def alias(self, name: str) -> str:
        """The recorded column of a role ("y" -> the [report] signal, "d" -> reference, ...)."""
        for role, default in ROLES.items():
            if name == default:
                return self.roles.get(role, default)
        return name

    def col(self, alias: str) -> np.ndarray:
        """A recorded signal by its role or alias, as float64.

        Parameters
        ----------
        alias : str
            A role (``signal``, ``reference``, ...) or a record alias.
        """
        return self.signals[self.alias(alias)].to_numpy(dtype=float)

    def unit(self, alias: str) -> str:
        """The unit of a recorded signal: Parquet field metadata, else run.json ``units``, else ""."""
        return units_of(self).get(self.alias(alias), "")


def units_of(run: Run) -> dict[str, str]:
    """Unit per recorded column, as far as the recording says (empty where it does not)."""
    units = dict(run.info.get("units", {}) or {})
    meta = run.signals.attrs.get("units", {})
    units.update(meta)
    return units


def _components(scenario: dict) -> dict:
    comps = scenario.get("components", {})
    return comps if isinstance(comps, dict) else {}


def _block_kind(comp: dict) -> str:
    return str(comp.get("block", comp.get("fmu", "")))


def _is_disturbance(kind: str) -> bool:
    return kind == "Disturbance" or Path(kind).stem == "Disturbance"


def _find_marker_defaults(scenario: dict, start: float) -> dict[str, float]:
    """Markers read off the scenario itself: controller t_on/t_freeze, its events, late sinusoids."""
    markers: dict[str, float] = {}
    for comp in _components(scenario).values():
        kind = _block_kind(comp)
        params = comp.get("parameters", {}) or {}
        if kind.endswith("Controller"):
            if "t_on" in params and float(params["t_on"]) > start:
                markers.setdefault("control_on", float(params["t_on"]))
            if params.get("t_freeze") is not None:
                markers.setdefault("freeze", float(params["t_freeze"]))
        if _is_disturbance(kind):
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
        elif action == "set":
            markers.setdefault("change", float(ev["time"]))
    return markers


def _find_frequencies(scenario: dict) -> list[float]:
    """Disturbance frequencies omega_i of eq. (2) from the Disturbance component's parameters."""
    out: list[float] = []
    for comp in _components(scenario).values():
        if not _is_disturbance(_block_kind(comp)):
            continue
        params = comp.get("parameters", {}) or {}
        for k, v in params.items():
            if k.startswith("omega_") and float(params.get("a_" + k[6:], 0.0)) != 0.0:
                out.append(float(v))
    return sorted(set(out))


def _default_windows(start: float, stop: float, markers: dict[str, float]) -> dict[str, tuple[float, float]]:
    """Windows of Section IV derived from the markers: before / transient / steady / after.

    Without markers the whole run is one window ``steady`` after a transient of
    15 % of the run (at most 1.5 s, the paper's); ``after`` starts 2 s after a change.
    """
    on = markers.get("control_on", start)
    change = markers.get("change", stop)
    settle = min(1.5, 0.15 * (stop - on)) if stop > on else 0.0
    windows = {}
    if on > start:
        windows["before"] = (start, on)
    windows["transient"] = (on, min(on + settle, stop))
    windows["steady"] = (min(on + settle, stop), min(markers.get("freeze", change), change))
    if stop > change + 2.0:
        windows["after"] = (change + 2.0, stop)
    return windows


def clip_windows(windows: dict[str, tuple[float, float]], start: float,
                 stop: float) -> dict[str, tuple[float, float]]:
    """Windows intersected with the run's time span ``[start, stop]``; empty ones dropped."""
    out = {}
    for name, (a, b) in windows.items():
        a2, b2 = max(float(a), start), min(float(b), stop)
        if b2 > a2:
            out[name] = (a2, b2)
    return out


def parse_windows(spec: Any) -> dict[str, tuple[float, float]]:
    """Windows from a dict ``{name: (a, b)}``, a list of pairs or of ``"a:b"`` strings (named "a:b")."""
    if spec is None:
        return {}
    if isinstance(spec, dict):
        items = list(spec.items())
    else:
        items = []
        for w in spec:
            if isinstance(w, str):
                a, sep, b = w.partition(":")
                try:
                    pair = (float(a), float(b))
                except ValueError:
                    raise UserError(f"window {w!r}: expected START:END in seconds, e.g. 2:10") from None
                if not sep:
                    raise UserError(f"window {w!r}: expected START:END in seconds, e.g. 2:10")
                items.append((w, pair))
            else:
                a, b = w
                items.append((f"{float(a):g}:{float(b):g}", (a, b)))
    out = {}
    for name, (a, b) in items:
        a, b = float(a), float(b)
        if not (math.isfinite(a) and math.isfinite(b) and b > a):
            raise UserError(f"window {name!r}: needs START < END, got [{a:g}, {b:g}]")
        out[str(name)] = (a, b)
    return out


def _missing_warning(run: Run) -> str | None:
    """One line saying which signals a run lacks for the metrics, and how to name them."""
    cols = [c for c in run.signals.columns if c != "time"]
    missing = []
    y = run.roles["signal"]
    if y not in cols:
        guess = [c for c in cols if c not in set(run.roles.values())]
        how = (f'[report] signal = "{guess[0]}" in the scenario (or signal="{guess[0]}" in Python, '
               f'--signal {guess[0]} on the command line)' if len(guess) == 1  # a guess only if unique
               else '[report] signal = "<alias>"')
        missing.append(f"no output signal {y!r} (its metrics are left out); name it with {how}")
    for role, key, what in (("noise", "noise", "y_rms_over_noise and convergence times"),
                            ("reference", "reference", "attenuation")):
        alias = run.roles[role]
        if alias not in cols and run.roles["signal"] in cols:
            missing.append(f"no {role} {alias!r} (so no {what}; [report] {key} = \"<alias>\" names it)")
    if not missing:
        return None
    return f"{run.name}: " + "; ".join(missing) + f"; recorded: {', '.join(cols) or 'nothing'}"


def _is_number(v: Any) -> bool:
    """A JSON number, or a string of one (run.json writes inf and nan as strings)."""
    if isinstance(v, bool):
        return False
    if isinstance(v, int | float):
        return True
    try:
        float(v)
    except (TypeError, ValueError):
        return False
    return True


def _check_run_json(meta: Path, info: Any) -> None:
    """Refuse a run.json whose parts the readers use have the wrong types (``UserError`` naming the key)."""
    def bad(key: str, want: str) -> UserError:
        return UserError(f"{meta}: {key} must be {want}; this is not a run.json written by `cosim run`")

    if not isinstance(info, dict):
        raise bad("the document", "a JSON object")
    if not isinstance(info.get("units", {}) or {}, dict):
        raise bad('"units"', "an object")
    sc = info.get("scenario", {}) or {}
    if not isinstance(sc, dict):
        raise bad('"scenario"', "an object")
    for key in ("run", "components", "report"):
        if not isinstance(sc.get(key, {}) or {}, dict):
            raise bad(f'"scenario.{key}"', "an object")
    for name, comp in (sc.get("components", {}) or {}).items():
        if not isinstance(comp, dict) or not isinstance(comp.get("parameters", {}) or {}, dict):
            raise bad(f'"scenario.components.{name}"', "an object with an object of parameters")
    if not isinstance(sc.get("events", []) or [], list) or not all(
            isinstance(e, dict) for e in sc.get("events", []) or []):
        raise bad('"scenario.events"', "a list of objects")
    rep = sc.get("report", {}) or {}
    wins = rep.get("windows", {})
    if not isinstance(wins, dict) or not all(
            isinstance(w, list) and len(w) == 2 and all(map(_is_number, w)) for w in wins.values()):
        raise bad('"scenario.report.windows"', 'an object of [start, end] pairs of seconds')
    marks = rep.get("markers", {}) or {}
    if not isinstance(marks, dict) or not all(map(_is_number, marks.values())):
        raise bad('"scenario.report.markers"', "an object of times in seconds")
    freqs = rep.get("frequencies", []) or []
    if not isinstance(freqs, list) or not all(map(_is_number, freqs)):
        raise bad('"scenario.report.frequencies"', "a list of numbers (rad/s)")


def _recover_or_refuse_running(path: Path) -> None:
    """A folder left "running" by a dead process becomes a readable one; a live run's is refused."""
    from cosim.engine.output.runfolder import is_locked, read_run_json, recover_if_dead  # noqa: PLC0415

    recover_if_dead(path)
    if read_run_json(path).get("status") == "running" and is_locked(path):
        raise UserError(f"{path}: a `cosim run` is still writing this folder; read it when that run has "
                        "ended (or stop it with Ctrl-C: what it simulated is kept)")


def read_run_info(run_dir: str | Path) -> dict:
    """A run folder's run.json, checked: what every reader does before it reads the signals.

    Raises ``UserError`` naming the folder or the file: no such folder, a live run's folder (a dead
    one's is recovered first), no ``signals.parquet``, run.json not JSON or with keys of the wrong
    type.  Needs neither pandas nor pyarrow, so the readers' commands call it for every run before
    they import those: bad input is reported in the time of the interpreter's start (issue 22).

    Parameters
    ----------
    run_dir : str or Path
        A folder written by ``cosim run``.

    Returns
    -------
    dict
        Its run.json (empty when the folder has none).
    """
    path = Path(run_dir)
    meta = path / "run.json"
    if not path.is_dir():
        raise UserError(f"{path}: no such run folder (give a folder written by `cosim run`)")
    _recover_or_refuse_running(path)
    if not (path / "signals.parquet").is_file():
        raise UserError(f"{path}: no signals.parquet here; give a run folder written by `cosim run`")
    info: dict = {}
    if meta.is_file():
        try:
            info = json.loads(meta.read_text())
        except json.JSONDecodeError as exc:
            raise UserError(f"{meta}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
        _check_run_json(meta, info)
    return info


def load_run(
    run_dir: str | Path,
    signal: str | None = None,
    windows: Any = None,
    reference: str | None = None,
) -> Run:
    """Read a run folder; raise ``UserError`` naming the folder when it is not one.

    Parameters
    ----------
    run_dir
        A folder written by ``cosim run`` (signals.parquet, run.json).
    signal, reference
        Aliases of the output under study and of the disturbance it is compared with; default: the
        scenario's ``[report] signal`` / ``reference``, else ``y`` and ``d``.
    windows
        Time windows (see :func:`parse_windows`); default: the scenario's ``[report] windows``, else
        derived from its markers and events.  Clipped to the run either way.
    """
    path = Path(run_dir)
    sig = path / "signals.parquet"
    info = read_run_info(path)
    try:
        import pyarrow.parquet as pq  # noqa: PLC0415

        table = pq.read_table(sig)
    except Exception as exc:  # pyarrow raises several types for a damaged file
        raise UserError(f"{sig}: cannot be read as Parquet ({exc})") from None
    return run_of(path, table, info, signal, windows, reference)


def run_of(path: Path, table: Any, info: dict, signal: str | None = None, windows: Any = None,
           reference: str | None = None) -> Run:
    """A :class:`Run` from a run folder's signals as an Arrow table and its run.json (``load_run``'s end).

    Also what ``cosim plot --follow`` builds each second from the rows a live run has written.

    Parameters
    ----------
    path : Path
        The run folder (named in messages).
    table : pyarrow.Table
        Its signals: ``time`` and the recorded aliases (units in the fields' metadata).
    info : dict
        Its run.json.
    signal, windows, reference
        As for :func:`load_run`.
    """
    sig = path / "signals.parquet"
    try:
        signals = table.to_pandas()
        units = {f.name: f.metadata[b"unit"].decode() for f in table.schema
                 if f.metadata and b"unit" in f.metadata}
        if units:
            signals.attrs["units"] = units
    except Exception as exc:  # pyarrow raises several types for a damaged file
        raise UserError(f"{sig}: cannot be read as Parquet ({exc})") from None
    if "time" not in signals.columns:
        raise UserError(f"{sig}: has no 'time' column (columns: {', '.join(signals.columns)})")
    roles, markers, wins, freqs = _layout(info, signals["time"].to_numpy(), signal, windows, reference)
    run = Run(path.name, path, signals, info, wins, freqs, markers, roles)
    warning = _missing_warning(run)
    if warning:
        run.warnings.append(warning)
    return run


def _layout(
    info: dict, t: np.ndarray, signal: str | None, windows: Any, reference: str | None
) -> tuple[dict[str, str], dict[str, float], dict[str, tuple[float, float]], list[float]]:
    """A run's roles, markers, windows and frequencies from its run.json and time column."""
    scenario = info.get("scenario", {}) or {}
    start = float(t[0]) if t.size else 0.0
    stop = float(t[-1]) if t.size else 0.0
    hints = scenario.get("report", {}) or {}
    roles = dict(ROLES)
    for role in ROLES:
        if isinstance(hints.get(role), str):
            roles[role] = hints[role]
    if signal:
        roles["signal"] = signal
    if reference:
        roles["reference"] = reference
    markers = _find_marker_defaults(scenario, start)
    markers.update({k: float(v) for k, v in (hints.get("markers", {}) or {}).items()})
    markers = {k: v for k, v in markers.items() if start < v <= stop}
    if windows is not None:
        wins = parse_windows(windows)
    elif "windows" in hints:
        wins = {k: (float(a), float(b)) for k, (a, b) in hints["windows"].items()}
    else:
        wins = _default_windows(start, stop, markers)
    wins = clip_windows(wins, start, stop)  # [a, b): a window cut at the run's end leaves its last point
    freqs = [float(w) for w in hints.get("frequencies", [])] or _find_frequencies(scenario)
    return roles, markers, wins, freqs


def last_window_rms(run_dir: str | Path) -> tuple[str, str, float, float, float] | None:
    """(signal alias, window name, a, b, RMS) of the run's output over its last window, or None.

    What ``cosim run`` prints after a run: read with pyarrow alone (no pandas), with the windows
    :func:`load_run` would find, in bounded memory: the run's first and last times from the first
    and last row groups, then the window's rows one row group at a time (reading the two columns
    whole took the parent of a 1e8-step run to 8.7 GB, issue 24 item 16).
    """
    import pyarrow.parquet as pq  # noqa: PLC0415

    from cosim.engine.output.recorder import column_values  # noqa: PLC0415

    path = Path(run_dir)
    try:
        info = json.loads((path / "run.json").read_text())
        roles = _layout(info, np.zeros(0), None, None, None)[0]
        alias = roles["signal"]
        with pq.ParquetFile(path / "signals.parquet") as f:  # not read_table: its dataset layer loads pandas
            groups = f.metadata.num_row_groups
            if alias not in f.schema_arrow.names or not f.metadata.num_rows:
                return None

            def times(i: int) -> np.ndarray:
                return column_values(f.read_row_group(i, columns=["time"]).column("time"))

            ends = np.array([times(0)[0], times(groups - 1)[-1]])
            _, _, wins, _ = _layout(info, ends, None, None, None)
            if not wins:
                return None
            name, (a, b) = list(wins.items())[-1]
            total, count = 0.0, 0  # sum of squares and count of the rows in [a, b)
            for i in range(groups):
                stats = f.metadata.row_group(i).column(0).statistics  # the time column's min and max
                if stats is not None and stats.has_min_max and (stats.max < a or stats.min >= b):
                    continue
                table = f.read_row_group(i, columns=["time", alias])
                t = column_values(table.column("time"))
                sel = (t >= a) & (t < b)
                if sel.any():
                    x = np.asarray(column_values(table.column(alias)), float)[sel]
                    total, count = total + float(np.sum(x * x)), count + x.size  # one group: rms(x) exactly
    except (OSError, ValueError, KeyError):
        return None
    except Exception:  # noqa: BLE001 - pyarrow raises several types for a missing column or damaged file
        return None
    if not count:
        return None
    return alias, name, a, b, float(np.sqrt(total / count))


def _window_slice(run: Run, a: float, b: float) -> np.ndarray:
    t = run.t
    return (t >= a) & (t < b)


def attenuation_metric(w: float) -> str:
    """Former wide name of the attenuation at ``w`` (rad/s), ``atten_dB[37.3]``: the sweep table's columns.

    In the tidy tables the metric is ``atten_dB`` and ``w`` sits in the ``frequency`` column.
    """
    return f"atten_dB[{w:g}]"


#: metric -> unit (a signal's unit where the recording gives one: "{y}", "{u}", "{v}")
UNITS = {
    "y_rms": "{y}", "y_peak": "{y}", "u_rms": "{u}", "u_peak": "{u}", "noise_rms": "{v}",
    "y_rms_over_noise": "", "saturation_time": "s", "atten_dB": "dB",
    "convergence_after_control_on": "s", "convergence_after_change": "s",
}


def window_metrics(run: Run, a: float, b: float) -> list[tuple[str, float, float]]:
    """Metrics of one run over the time window ``[a, b)``: (metric, frequency or NaN, value).

    Every ratio uses the noise RMS of the *same* window.
    """
    sel = _window_slice(run, a, b)
    t = run.t[sel]
    nan = math.nan
    out: list[tuple[str, float, float]] = []
    if t.size == 0:
        return out
    noise = rms(run.col("v")[sel]) if run.has("v") else nan
    if run.has("y"):
        y = run.col("y")[sel]
        out += [("y_rms", nan, rms(y)), ("y_peak", nan, peak(y))]
        if np.isfinite(noise) and noise > 0:
            out.append(("y_rms_over_noise", nan, rms(y) / noise))
    if run.has("u"):
        u = run.col("u")[sel]
        out += [("u_rms", nan, rms(u)), ("u_peak", nan, peak(u))]
    if np.isfinite(noise):
        out.append(("noise_rms", nan, noise))
    if run.has("saturated"):
        out.append(("saturation_time", nan, time_in_saturation(t, run.col("saturated")[sel])))
    if run.has("y") and run.has("d") and run.frequencies and t.size > 2 * len(run.frequencies) + 1:
        att = attenuation_db(t, run.col("y")[sel], run.col("d")[sel], run.frequencies)
        out += [("atten_dB", float(w), float(v)) for w, v in zip(run.frequencies, att, strict=True)]
    return out


def _run_level_metrics(run: Run) -> list[tuple[str, float, float]]:
    """Whole-run metrics: noise RMS, convergence time after each onset, time in saturation."""
    nan = math.nan
    out: list[tuple[str, float, float]] = []
    if run.has("v"):
        out.append(("noise_rms", nan, rms(run.col("v"))))
    if run.has("y") and run.has("v"):
        t = run.t
        onsets = sorted((run.markers[k], k) for k in ONSET_MARKERS if k in run.markers)
        for i, (t0, name) in enumerate(onsets):
            until = onsets[i + 1][0] if i + 1 < len(onsets) else None
            # the threshold: the noise level over the same span the convergence is judged on
            sel = (t >= t0) & (t <= (until if until is not None else t[-1]))
            noise = rms(run.col("v")[sel])
            out.append((f"convergence_after_{name}", nan, convergence_time(
                t, run.col("y"), t0, CONVERGENCE_FACTOR * noise, until=until)))
    if run.has("saturated"):
        out.append(("saturation_time", nan, time_in_saturation(run.t, run.col("saturated"))))
    return out


def _unit(run: Run, metric: str) -> str:
    u = UNITS.get(metric, "")
    if u.startswith("{"):
        return run.unit(u[1:-1])
    return u


def metrics_of(run: Run, extra: dict[str, float] | None = None) -> pd.DataFrame:
    """Tidy metrics of a loaded run (columns :data:`COLUMNS`); see :func:`run_metrics`.

    ``extra``: more whole-run figures for window ``run``, e.g. the robustness
    figures ``cosim.study.robustness.robustness_metrics(robustness_of(run))``
    (computed there: this module does not import the robustness layer built on it).
    """
    rows = [(run.name, RUN_WINDOW, run.start, run.stop, m, f, v, _unit(run, m))
            for m, f, v in _run_level_metrics(run)]
    rows += [(run.name, RUN_WINDOW, run.start, run.stop, m, math.nan, float(v), "")
             for m, v in (extra or {}).items()]
    for wname, (a, b) in run.windows.items():
        rows += [(run.name, wname, a, b, m, f, v, _unit(run, m)) for m, f, v in window_metrics(run, a, b)]
    import pandas as pd  # noqa: PLC0415

    return pd.DataFrame(rows, columns=COLUMNS)


def run_metrics(run_dir: str | Path, **load: Any) -> pd.DataFrame:
    """Tidy metrics table of one run folder: columns :data:`COLUMNS`, one row per metric and frequency.

    Windows come from the scenario's ``[report].windows`` (default: derived
    from its markers and events: before control, transient, steady state,
    after a change), clipped to the run, plus the pseudo-window ``run`` for
    whole-run figures (noise RMS, convergence times after each onset).
    ``load`` goes to :func:`load_run` (``signal``, ``windows``,
    ``reference``).  The robustness figures, which cost a convex design of a
    few seconds, are ``cosim.study.robustness``'s:
    ``metrics_of(run, robustness_metrics(robustness_of(run)))``.

    A wide table without string parsing::

        m = run_metrics("runs/paper_fig5")
        m.pivot_table(index=["run", "window"], columns=["metric", "frequency"], values="value",
                      dropna=False)
    """
    return metrics_of(load_run(run_dir, **load))
