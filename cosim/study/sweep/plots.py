"""Figures and the HTML page of a sweep: metric against parameter.

One job: turn a sweep's result table (``cosim.study.sweep.run_sweep``) into SVG
figures (``cosim.study.sweep.svg``: no matplotlib, whose import and rasterizing
cost more than the runs of a small sweep) and one standalone HTML page in the
style of ``cosim.study.report``, the figures inline.  For
each metric, one figure with a panel per swept numeric parameter; the other
swept parameters (except the seed) tell the lines apart, and repetitions over
seeds are shown as their mean with the min-max range.  Robustness figures of
``controller.robustness`` that the report computes (``G0KDm_inf``,
``S_peak``, ``bound9``, ``cond19_lhs``, ... of ``cosim.study.robustness``,
with ``[report] robustness = true`` in the sweep file) are plotted the same
way; the left side of condition (19) always, with its limit 1.
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cosim.study.sweep import svg

#: Metrics plotted when the sweep's [report] names none (those present are used, in this order).
DEFAULT_METRICS = (
    "y_rms_over_noise@steady",
    "y_rms@steady",
    "convergence_after_control_on@run",
    "u_peak@steady",
    "y_rms_over_noise@after",
    "convergence_after_change@run",
    "u_peak@after",
)
#: Titles for the metrics people look at first.
TITLES = {
    "cond19_lhs@run": "left side of condition (19)",
    "y_rms_over_noise@steady": "steady-state RMS(y) / noise RMS",
    "y_rms@steady": "steady-state RMS(y)",
    "convergence_after_control_on@run": "convergence time after control on (s)",
    "u_peak@steady": "peak control effort |u| in steady state",
    "y_rms_over_noise@after": "RMS(y) / noise RMS after the change",
    "convergence_after_change@run": "convergence time after the change (s)",
    "u_peak@after": "peak |u| after the change",
}
#: At most this many lines per panel (values of the hue parameter).
MAX_LINES = 8
def _numeric(s: pd.Series) -> bool:
    return pd.api.types.is_numeric_dtype(s) and not pd.api.types.is_bool_dtype(s)


def is_condition19(metric: str) -> bool:
    """The left side of eq. (19), as ``cosim.study.robustness`` names it (``cond19_lhs``)."""
    return metric.partition("@")[0] == "cond19_lhs"


def is_robustness(metric: str) -> bool:
    """A robustness figure of ``cosim.study.robustness`` (``G0KDm_inf@run``, ...)."""
    from cosim.study.robustness import DESCRIPTIONS  # noqa: PLC0415

    return metric.partition("@")[0] in DESCRIPTIONS


def plotted_metrics(table: pd.DataFrame, wanted: list[str] | None = None) -> list[str]:
    """Metric columns to plot: the ones asked for (else the defaults and every robustness figure),
    and always the left side of condition (19) when the table has it."""
    names = list(wanted) if wanted else list(DEFAULT_METRICS)
    robust = [c for c in table.columns if is_robustness(str(c))]
    names += robust if not wanted else [c for c in robust if is_condition19(c)]
    return [m for m in dict.fromkeys(names) if m in table.columns and np.isfinite(table[m]).any()]


def _is_num(v: Any) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def log_axis(values: Any) -> bool:
    """A swept parameter goes on a log axis when it is positive and spans a decade or more
    (``delta0 = [0.01, 0.1]``, ``P0``, ``v0``): such grids are geometric.

    Parameters
    ----------
    values : array_like
        The parameter's values in the table.
    """
    xs = np.asarray(values, float)
    xs = xs[np.isfinite(xs)]
    return bool(xs.size and (xs > 0).all() and xs.max() / xs.min() >= 10)


def _short(name: str) -> str:
    """``ctrl.delta0`` -> ``delta0`` (the component is clear from the sweep file)."""
    return name.split(".", 1)[-1]


def _panel(ok: pd.DataFrame, x: str, metric: str, others: list[str]) -> svg.Panel:
    """One line per value of the first other swept parameter (the hue); each point the median over
    all remaining parameters and seeds, the band their min-max: main effects, readable at any size.
    Each line has its own marker, dash and size (:data:`svg.LINE_STYLES`), so lines that coincide
    (a parameter without effect) all stay visible, and the legend says which coincide."""
    hue = others[0] if others else None
    xs = ok[x].astype(float)
    log_x = log_axis(xs)
    groups = [(None, ok)] if hue is None else list(ok.groupby(hue, sort=True))
    drawn: list[tuple[str | None, np.ndarray]] = []
    series = []
    for value, part in groups[:MAX_LINES]:
        g = part.groupby(x)[metric]
        med, lo, hi = g.median(), g.min(), g.max()
        label = (
            None if hue is None else f"{_short(hue)} = {value:g}" if _is_num(value) else f"{value}"
        )
        same = next((lab for lab, m in drawn
                     if m.shape == med.shape and np.array_equal(m, med.to_numpy(), equal_nan=True)), None)
        if label is not None and same is not None:
            label += f" (same as {same})"  # said in words too: coinciding lines are one result
        drawn.append((label, med.to_numpy()))
        series.append(svg.Series(label, [float(v) for v in med.index], med.to_numpy(float).tolist(),
                                 lo.to_numpy(float).tolist(), hi.to_numpy(float).tolist()))
    hline = (1.0, "(19) holds below 1") if is_condition19(metric) else None
    return svg.Panel(x + (" (log scale)" if log_x else ""), series, log_x=log_x, hline=hline,
                     legend=hue is not None or hline is not None)


def make_sweep_figures(
    table: pd.DataFrame,
    parameters: list[str],
    out_dir: Path,
    metrics: list[str] | None = None,
    seed_key: str | None = None,
) -> list[tuple[Path, str]]:
    """Write one SVG per metric (a panel per numeric swept parameter); return (path, caption) pairs."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ok = table[table["status"] == "ok"].replace([np.inf, -np.inf], np.nan)
    xs = [p for p in parameters if p != seed_key and _numeric(table[p]) and table[p].nunique() > 1]
    figs: list[tuple[Path, str]] = []
    if ok.empty or not xs:
        return figs
    for metric in plotted_metrics(table, metrics):
        panels = [_panel(ok, x, metric, [p for p in parameters if p not in (x, seed_key)
                                         and table[p].nunique() > 1]) for x in xs]
        vals = ok[metric].to_numpy(float)
        vals = vals[np.isfinite(vals)]
        log_y = bool(vals.size and (vals > 0).all() and vals.max() / vals.min() > 50)
        title = TITLES.get(metric, metric)
        path = out_dir / f"sweep_{_slug(metric)}.svg"
        # every panel has its y label and tick labels: a panel cut out of the figure still says what it shows
        path.write_text(svg.figure(panels, title, metric, log_y=log_y))
        figs.append(
            (
                path,
                f"{title} against {', '.join(xs)}: lines for the values of the next swept "
                "parameter (each its own marker and dash; lines that coincide say so in the legend), "
                "each point the median over the other parameters (and seeds), the band their min-max; "
                "runs that finished only.",
            )
        )
    return figs


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name).strip("_")


def write_sweep_report(table: pd.DataFrame, sweep: Any, out_dir: Path) -> Path:
    """Figures into ``out_dir/figures/`` and ``out_dir/report.html`` (figures embedded); return its path."""
    from cosim.study.report import _CSS, _html_table  # the report's look, one definition

    out = Path(out_dir)
    seed_key = next((a.keys[0] for a in sweep.axes if a.table == "seeds"), None)
    figs = make_sweep_figures(table, sweep.parameters, out / "figures", sweep.report.get("metrics"), seed_key)
    esc = html.escape
    counts = table["status"].value_counts().to_dict()
    body = [
        f"<h1>Sweep <code>{esc(sweep.name)}</code></h1>",
        f"<p>Sweep file <code>{esc(str(sweep.source))}</code>, base scenario "
        f"<code>{esc(str(sweep.base))}</code>; {len(table)} runs: "
        + ", ".join(f"{esc(str(k))} {v}" for k, v in sorted(counts.items()))
        + ". Table: <code>results.parquet</code>, <code>results.csv</code>.</p>",
    ]
    failed = table[table["status"] != "ok"]
    if not failed.empty:
        body += [
            "<h2>Runs that did not finish</h2>",
            _html_table(failed[["run", *sweep.parameters, "status", "message"]], index=False).replace(
                "<td>failed</td>", '<td class="failed">failed</td>'
            ),
        ]
    body.append("<h2>Figures</h2>")
    for path, caption in figs:
        body.append(f"<figure>{path.read_text()}<figcaption>{esc(caption)}</figcaption></figure>")
    if not figs:
        body.append("<p><em>(no numeric parameter with two or more values, or no finished run)</em></p>")
    shown = [
        "run",
        *sweep.parameters,
        "status",
        "wall_time",
        *plotted_metrics(table, sweep.report.get("metrics")),
    ]
    body += ["<h2>Results</h2>", _html_table(table[list(dict.fromkeys(shown))], index=False)]
    page = (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>Sweep {esc(sweep.name)}</title><style>{_CSS}</style></head><body>\n"
        + "\n".join(body)
        + "\n</body></html>\n"
    )
    path = out / "report.html"
    path.write_text(page)
    return path
