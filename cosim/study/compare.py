"""Compare any runs in pandas: one tidy table of metrics, with the parameters that differ as columns.

``compare(runs)`` loads each run folder (``cosim.study.metrics.load_run``),
computes its metrics per window and frequency and adds one column per
scenario parameter whose value differs between the runs (from each run.json's
resolved scenario: ``ctrl.N``, ``dist.seed``, ``run.step``, ...), so the
table pivots and plots without any string parsing::

    df = cosim.compare(["runs/n10", "runs/n50"], signal="los")
    wide = df.pivot_table(index="ctrl.N", columns=["window", "metric"], values="value")
    wide["steady"]["y_rms"].plot(marker="o")

Also here: :func:`read_signals` and :func:`export_csv` (``cosim export``).
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pandas as pd

from cosim.engine.errors import UserError
from cosim.engine.model.suggest import did_you_mean
from cosim.engine.output.names import RUN_JSON, SIGNALS
from cosim.study.metrics import COLUMNS, Run, load_run, metrics_of


class CompareWarning(UserWarning):
    """A run that does not fit the comparison (a missing signal); the message says how to fix it."""


#: scenario keys that name a run rather than parametrize it
_NOT_PARAMETERS = {"run.name", "run.output", "run.python_path"}


def run_parameters(run: Run) -> dict[str, Any]:
    """The scenario's settings as flat ``component.key`` -> value (``run.stop``, ``ctrl.N``, ...)."""
    sc = run.scenario
    out: dict[str, Any] = {}
    for k, v in (sc.get("run", {}) or {}).items():
        out[f"run.{k}"] = v
    for cname, comp in (sc.get("components", {}) or {}).items():
        for key in ("fmu", "block", "fmi_version", "kind"):
            if key in comp:
                out[f"{cname}.{key}"] = comp[key]
        for p, v in (comp.get("parameters", {}) or {}).items():
            out[f"{cname}.{p}"] = v
    return {k: v for k, v in out.items() if k not in _NOT_PARAMETERS}


def overlay_labels(runs: list[Any], keys: list[str]) -> dict[str, str]:
    """Legend text of each run in the overlay: what differs (``"ctrl.N = 10"``), not the folder.

    Parameters
    ----------
    runs : list of cosim.study.metrics.Run
        The loaded runs.
    keys : list of str
        The parameters that differ between them (:func:`differing_parameters`).

    Returns
    -------
    dict
        Run name -> label; the run's name where no parameter differs.
    """
    return {r.name: ", ".join(f"{k} = {_fmt(run_parameters(r).get(k))}" for k in keys) or r.name
            for r in runs}


def differing_parameters(params: list[dict[str, Any]]) -> list[str]:
    """Keys whose values are not the same in every run (a key missing in some runs counts as differing)."""
    keys = list(dict.fromkeys(k for p in params for k in p))
    missing = object()

    def norm(v: Any) -> str:
        return "\0missing" if v is missing else json.dumps(v, sort_keys=True, default=str)

    return [k for k in keys if len({norm(p.get(k, missing)) for p in params}) > 1]


def _as_list(runs: Any) -> list[Any]:
    if isinstance(runs, str | Path | Run):
        return [runs]
    if not isinstance(runs, Iterable):
        raise UserError(f"compare: runs must be run folders, got {type(runs).__name__}")
    return list(runs)


def _unique(runs: list[Run]) -> None:
    """Runs with the same folder name get the parent's name in front (``sweep/r1``), then ``#2``..."""
    names = [r.name for r in runs]
    for r in runs:
        if names.count(r.name) > 1:
            r.name = f"{r.path.resolve().parent.name}/{r.name}"
    seen: dict[str, int] = {}
    for r in runs:
        seen[r.name] = seen.get(r.name, 0) + 1
        if seen[r.name] > 1:
            r.name = f"{r.name}#{seen[r.name]}"


def load_runs(runs: Any, signal: str | None = None, windows: Any = None,
              reference: str | None = None) -> list[Run]:
    """Load run folders (or pass loaded runs through) with unique names.

    ``UserError`` when a chosen ``signal`` was recorded by none of them: a table without the
    output's metrics would compare nothing (a run that lacks it among others gets a warning).
    """
    loaded = [r if isinstance(r, Run) else load_run(r, signal=signal, windows=windows, reference=reference)
              for r in _as_list(runs)]
    if not loaded:
        raise UserError("compare: no run folders given")
    _unique(loaded)
    if signal is not None and not any(r.has(signal) for r in loaded):
        recorded = sorted({c for r in loaded for c in r.signals.columns if c != "time"})
        raise UserError(
            f"signal {signal!r} was recorded by none of the runs ({', '.join(r.name for r in loaded)}); "
            f"recorded: {', '.join(recorded) or 'nothing'}{did_you_mean(signal, recorded, listing=False)}"
        )
    return loaded


def caller_stacklevel() -> int:
    """The ``stacklevel`` of the first frame outside this package: a warning names the user's line."""
    import sys  # noqa: PLC0415

    pkg = str(Path(__file__).resolve().parents[1])  # the cosim package folder
    frame, level = sys._getframe(1), 1
    while frame is not None and str(Path(frame.f_code.co_filename).resolve()).startswith(pkg):
        frame, level = frame.f_back, level + 1
    return level


def compare(
    runs: Any,
    signal: str | None = None,
    windows: Any = None,
    reference: str | None = None,
    robustness: bool = False,
) -> pd.DataFrame:
    """Metrics of several runs in one tidy DataFrame: one row per (run, window, metric, frequency).

    Parameters
    ----------
    runs
        Run folders (paths), or one folder.
    signal
        Alias of the recorded output to measure (default: each scenario's ``[report] signal``, else
        ``y``, the measured output of eq. (1)); metrics named ``y_*`` are of this signal.
    windows
        Time windows: ``{"steady": (6.5, 15)}``, ``[(2, 10)]`` or ``["2:10"]``; default: each
        scenario's ``[report] windows``, else derived from its markers and events.  Clipped to each run.
    reference
        Alias of the disturbance the attenuation is measured against (default ``d``).
    robustness
        Add the robustness figures of ``cosim.study.robustness`` where they apply (a convex design).

    Returns
    -------
    DataFrame
        Columns ``run``, then one per scenario parameter that differs between the runs (e.g.
        ``ctrl.N``), then ``window, t_start, t_end, metric, frequency, value, unit``.
        ``df.attrs["warnings"]`` lists what did not fit (each also issued as a ``CompareWarning``).
    """
    loaded = load_runs(runs, signal, windows, reference)
    notes = [w for r in loaded for w in r.warnings]
    for w in notes:
        warnings.warn(w, CompareWarning, stacklevel=caller_stacklevel())
    frames = []
    for run in loaded:
        extra = None
        if robustness:
            from cosim.study.robustness import robustness_metrics, robustness_of  # noqa: PLC0415

            rob = robustness_of(run)  # a convex design: on request only
            extra = robustness_metrics(rob) if rob is not None else None
        frames.append(metrics_of(run, extra))
    df = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=COLUMNS)
    params = [run_parameters(r) for r in loaded]
    keys = differing_parameters(params)
    by_run = {r.name: p for r, p in zip(loaded, params, strict=True)}
    for i, key in enumerate(keys, 1):
        vals = [by_run[name].get(key, math.nan) for name in df["run"]]
        vals = [json.dumps(v) if isinstance(v, list | dict) else v for v in vals]
        df.insert(i, key, vals)
    df.attrs["warnings"] = notes
    df.attrs["parameters"] = keys
    return df


def _fmt(v: Any) -> str:
    """A parameter value for a legend: numbers in 4 significant digits (``0.01``, ``300``)."""
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def read_signals(run: Any, signals: Iterable[str] | None = None, window: Any = None) -> pd.DataFrame:
    """The recorded signals of one run folder as a DataFrame (``time`` + the chosen columns).

    ``window`` is ``(a, b)`` or ``"a:b"`` in seconds; ``UserError`` names unknown signals.
    """
    r = run if isinstance(run, Run) else load_run(run)
    df = r.signals
    if signals is not None:
        want = [s for s in signals if s != "time"]
        missing = [s for s in want if s not in df.columns]
        if missing:
            have = ", ".join(c for c in df.columns if c != "time")
            names = ", ".join(map(repr, missing))
            raise UserError(f"{r.path}: no recorded signal {names} (recorded: {have})")
        df = df[["time", *want]]
    if window is not None:
        (a, b), = parse_window(window)
        df = df[(df["time"] >= a) & (df["time"] <= b)]
    return df.reset_index(drop=True)


def parse_window(window: Any) -> list[tuple[float, float]]:
    """One window, ``(a, b)`` or ``"a:b"``, as a one-element list of floats (``UserError`` if malformed)."""
    from cosim.study.metrics import parse_windows  # noqa: PLC0415

    return list(parse_windows([window]).values())


def export_csv(run: Any, out: str | Path | None = None, signals: Iterable[str] | None = None,
               window: Any = None) -> Path:
    """Write a run's recorded signals as CSV (default: ``signals.csv`` in the run folder); return the path."""
    r = run if isinstance(run, Run) else load_run(run)
    df = read_signals(r, signals, window)
    path = Path(out) if out is not None else r.path / "signals.csv"
    if path.is_dir():
        path = path / "signals.csv"
    own = {(r.path / n).resolve() for n in (RUN_JSON, SIGNALS)}
    if path.resolve() in own:  # the run's own record: a CSV over it destroys the run
        raise UserError(f"--out {path}: that is the run's own {path.name}; choose another file for the CSV.")
    for col in df.columns:  # Binary values as hex, as FMI and the scenario's parameters write them
        if df[col].dtype == object and df[col].map(lambda v: isinstance(v, bytes | bytearray)).any():
            df[col] = df[col].map(lambda v: v.hex() if isinstance(v, bytes | bytearray) else v)
    try:
        df.to_csv(path, index=False, float_format="%.17g")
    except OSError as exc:
        why = f"cannot write the CSV ({exc.strerror})"
        raise UserError(f"--out {path}: {why}; choose a writable file.") from None
    return path


def write_compare(
    runs: Any,
    out_dir: str | Path,
    signal: str | None = None,
    windows: Any = None,
    reference: str | None = None,
    figures: bool = True,
    robustness: bool = False,
    progress: Any = None,
) -> tuple[pd.DataFrame, dict[str, Path]]:
    """``cosim compare``: compare.csv (the table of :func:`compare`), compare.md and overlay.png.

    Returns the table and the files written (``csv``, ``md``, ``png``).
    """
    from cosim.study.report import markdown_table, metric_label  # noqa: PLC0415

    say = progress or (lambda text: None)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say("reading the runs")
    loaded = load_runs(runs, signal, windows, reference)
    say("computing the metrics" + (" and robustness figures" if robustness else ""))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CompareWarning)  # the caller prints df.attrs["warnings"]
        df = compare(loaded, robustness=robustness)
    files = {"csv": out / "compare.csv", "md": out / "compare.md"}
    df.to_csv(files["csv"], index=False, float_format="%.10g")
    keys = df.attrs["parameters"]
    lines = ["# Comparison\n", f"Runs: {', '.join(r.name for r in loaded)}.\n"]
    if keys:
        ptab = pd.DataFrame([{"run": r.name, **{k: run_parameters(r).get(k) for k in keys}} for r in loaded])
        lines += ["\n## Parameters that differ\n", markdown_table(ptab, index=False)]
    lines += [f"\n- warning: {w}\n" for w in df.attrs["warnings"]]
    if not df.empty:
        labels = [metric_label(m, f) for m, f in zip(df["metric"], df["frequency"], strict=True)]
        for window, part in df.assign(label=labels).groupby("window", sort=False):
            wide = part.pivot_table(index="run", columns="label", values="value", aggfunc="first",
                                    sort=False)
            wide.columns.name = None
            spans = ", ".join(f"[{a:g}, {b:g})" for a, b in part[["t_start", "t_end"]].drop_duplicates()
                              .itertuples(index=False))
            lines += [f"\n## Window `{window}` ({spans} s)\n", markdown_table(wide)]
    files["md"].write_text("".join(lines))
    if figures:
        from cosim.study.figures import plot_overlay  # noqa: PLC0415 - matplotlib only when drawing

        say("drawing overlay.png")
        labels = overlay_labels(loaded, keys)
        files["png"] = plot_overlay(loaded, ["y"], out / "overlay.png", labels=labels).path
    return df, files
