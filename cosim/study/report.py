"""The report comparing run folders: tables for people, metrics.csv, summary.md and report.html.

The metrics come from :mod:`cosim.study.metrics`, the robustness figures from
:mod:`cosim.study.robustness`, the figures from :mod:`cosim.study.figures`.

Public API
----------
write_report(run_dirs, out_dir) -> Path
    metrics.csv, summary.md, report.html (standalone) and figures/*.png.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Callable
from datetime import UTC
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cosim.engine.errors import UserError

# The metric and robustness names stay importable from here (they lived in this module before the
# split; cosim.study.sweep and user scripts import them).
from cosim.study.metrics import (  # noqa: F401
    COLUMNS,
    CONVERGENCE_FACTOR,
    CONVERGENCE_WIDTH,
    ONSET_MARKERS,
    RUN_WINDOW,
    Run,
    attenuation_db,
    attenuation_metric,
    convergence_time,
    fit_sinusoids,
    load_run,
    metrics_of,
    peak,
    rms,
    run_metrics,
    sliding_rms,
    time_in_saturation,
    window_metrics,
)
from cosim.study.robustness import Robustness, robustness_metrics, robustness_of  # noqa: F401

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
                vals = mw[mw["metric"] == "atten_dB"]["value"].dropna()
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
    fmts = {c: (lambda v, f=f: "-" if isinstance(v, float) and math.isnan(v) else f(v))
            for c, f in _column_formats(table).items()}
    return table.to_string(index=False, na_rep="-", formatters=fmts)


def metric_label(metric: str, frequency: float) -> str:
    """A column title for people: the metric, and its frequency where it has one."""
    return metric if frequency != frequency else f"{metric} @ {frequency:g} rad/s"


def pivot_window(metrics: pd.DataFrame, window: str) -> pd.DataFrame:
    """Runs as rows, metrics (with their frequency) as columns, for one window; first-seen order kept."""
    m = metrics[metrics["window"] == window]
    if m.empty:
        return pd.DataFrame()
    labels = [metric_label(a, f) for a, f in zip(m["metric"], m["frequency"], strict=True)]
    m = m.assign(label=labels)
    order = list(dict.fromkeys(labels))
    table = m.pivot_table(index="run", columns="label", values="value", aggfunc="first", dropna=False)
    runs = list(dict.fromkeys(m["run"]))
    table = table.reindex(index=runs, columns=order)
    table.columns.name = None
    return table


def window_spans(metrics: pd.DataFrame, window: str) -> str:
    """The window's time span(s) over the runs, e.g. ``[6.5, 15) s``."""
    m = metrics[metrics["window"] == window][["t_start", "t_end"]].drop_duplicates()
    return ", ".join(f"[{a:g}, {b:g}) s" for a, b in m.itertuples(index=False))


def _fmt(v: object) -> str:
    """One value alone (a cell outside any column): 4 significant digits, scientific when tiny or huge."""
    if isinstance(v, float | np.floating):
        if not np.isfinite(v):
            return "—" if math.isnan(v) else str(v)
        a = abs(float(v))
        return f"{v:.4g}" if a == 0 or 1e-3 <= a < 1e5 else f"{v:.3e}"
    return str(v)


def column_format(values: Any) -> Callable[[object], str]:
    """One format for a whole column, so a column never mixes ``60.61`` and ``60.6``.

    Fixed decimals that give the column's smallest nonzero value 4 significant digits (so every
    value has at least 4); scientific notation with 3 decimals for the whole column when it holds
    values of 1e5 or more, nonzero values below 1e-3, or spans 4 decades.  Whole numbers stay whole.
    Non-numbers and missing values are written as by :func:`_fmt`.

    Parameters
    ----------
    values : iterable
        The column's values.
    """
    nums = np.array([float(v) for v in values if isinstance(v, float | np.floating) and np.isfinite(v)])
    nz = np.abs(nums[nums != 0])
    if nz.size == 0:
        spec = ".4g"
    elif nz.max() >= 1e5 or nz.min() < 1e-3 or nz.max() / nz.min() >= 1e4:
        spec = ".3e"
    elif np.all(nums == np.round(nums)) and nz.max() >= 1:
        spec = ".0f"
    else:
        spec = f".{max(0, 3 - math.floor(math.log10(nz.min())))}f"

    def fmt(v: object) -> str:
        if isinstance(v, float | np.floating) and np.isfinite(v):
            return format(float(v), spec)
        return _fmt(v)

    return fmt


def _column_formats(df: pd.DataFrame) -> dict[Any, Callable[[object], str]]:
    return {c: column_format(df[c].to_numpy()) for c in df.columns}


def markdown_table(df: pd.DataFrame, index: bool = True) -> str:
    """A GitHub-flavoured Markdown table (pandas' to_markdown needs tabulate, which we do not ship);
    every column in one number format (:func:`column_format`)."""
    if df.empty:
        return "_(no data)_\n"
    cols = ([df.index.name or ""] if index else []) + [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    fmts = [column_format(df.iloc[:, k].to_numpy()) for k in range(df.shape[1])]
    for idx, row in df.iterrows():
        cells = ([str(idx)] if index else []) + [f(v).replace("|", "\\|")
                                                 for f, v in zip(fmts, row.to_numpy(), strict=True)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _html_table(df: pd.DataFrame, index: bool = True) -> str:
    """A table in its own horizontally scrolling box, one header row (the index becomes a column)."""
    if df.empty:
        return "<p><em>(no data)</em></p>"
    if index:
        df = df.reset_index().rename(columns={"index": df.index.name or "run"})
    df = df.copy()
    df.columns.name = None
    table = df.to_html(index=False, na_rep="—", formatters=_column_formats(df), border=0, classes="metrics")
    return f'<div class="scroll">{table}</div>'


def _inline_code(text: str) -> str:
    """HTML-escape ``text`` and turn Markdown `code` spans into <code> elements."""
    parts = html.escape(text).split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


# --------------------------------------------------------------------------------------------------
# The report
# --------------------------------------------------------------------------------------------------

_CSS = """
* { box-sizing: border-box; }
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222;
       overflow-wrap: anywhere; }
.scroll { max-width: 100%; overflow-x: auto; margin: 0.5em 0 1.5em; }
table.metrics { border-collapse: collapse; font-size: 0.85em; }
table.metrics th, table.metrics td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: right;
       overflow-wrap: normal; }
table.metrics th { background: #f3f3f3; vertical-align: bottom; }
table.metrics td:first-child, table.metrics th:first-child { text-align: left; white-space: nowrap; }
.failed { color: #b00; font-weight: bold; }
.warn { color: #8a5300; }
details { margin: 0.5em 0; } summary { cursor: pointer; font-weight: 600; }
figure { margin: 1em 0 2em; } figure img { max-width: 100%; height: auto; }
figcaption { font-size: 0.9em; color: #444; }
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


def _say(progress: Callable[[str], None] | None, text: str) -> None:
    if progress is not None:
        progress(text)


def write_report(
    run_dirs,
    out_dir: str | Path,
    failures: dict[str, str] | None = None,
    *,
    signal: str | None = None,
    windows: Any = None,
    reference: str | None = None,
    robustness: bool = True,
    figures: bool = True,
    progress: Callable[[str], None] | None = None,
) -> Path:
    """Write the report comparing ``run_dirs`` into ``out_dir``; return the path of report.html.

    Files: ``metrics.csv`` (tidy: :data:`cosim.study.metrics.COLUMNS`),
    ``summary.md`` (Markdown pivot tables), ``report.html`` (one standalone
    page, figures embedded as base64 PNG) and ``figures/*.png``.

    A run folder whose run.json says ``failed`` is still reported (its
    signals up to the failure are on disk); ``failures`` names runs that left
    no readable folder at all, with their error message, so the report lists
    them instead of silently dropping them.  ``signal``, ``windows`` and
    ``reference`` go to :func:`cosim.study.metrics.load_run`; ``robustness``
    and ``figures`` switch those parts off; ``progress`` is called with a
    line of text before each step.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    failures = dict(failures or {})
    runs: list[Run] = []
    run_dirs = list(run_dirs)
    _say(progress, f"reading {len(run_dirs)} run folder(s)")
    for d in run_dirs:
        try:
            runs.append(load_run(d, signal=signal, windows=windows, reference=reference))
        except UserError as exc:
            failures[Path(d).name] = str(exc)
    if not runs and not failures:
        raise UserError("cosim report: no run folders given")
    _unique_names(runs)
    warnings = [w for r in runs for w in r.warnings]

    frames = []
    robust: list[Robustness] = []
    notes: list[str] = []
    for k, run in enumerate(runs, 1):
        rob = None
        if robustness:
            try:
                rob = robustness_of(run)
            except Exception as exc:  # a figure we cannot compute is left out and said so, never faked
                notes.append(f"{run.name}: robustness figures not computed ({type(exc).__name__}: {exc})")
            if rob is not None:  # said when there are some: most runs have none (not our plant or G0)
                _say(progress, f"robustness figures of {run.name} ({k}/{len(runs)})")
        if rob is not None:
            if all(r is not rob for r in robust):
                rob.runs = []
                robust.append(rob)
            rob.runs.append(run.name)
        try:
            frames.append(metrics_of(run, robustness_metrics(rob) if rob is not None else None))
        except Exception as exc:  # one bad run must not take the whole report down
            failures[run.name] = f"metrics failed: {exc}"
    metrics = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=COLUMNS)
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
    criteria = paper_criteria(runs, metrics)
    timing = timing_table(runs)
    windows_seen = [w for w in dict.fromkeys(metrics["window"]) if w != RUN_WINDOW]

    fig_dir = out / "figures"
    figs = []
    if figures:
        from cosim.study import figures as fig_mod  # noqa: PLC0415 - matplotlib only when drawing

        fig_dir.mkdir(exist_ok=True)
        figs = fig_mod.make_figures(runs, fig_dir, progress=progress)
        if not any(r.has("y") for r in runs):
            notes.append("no figures of the output: no run recorded it "
                         f"({', '.join(sorted({r.roles['signal'] for r in runs}))}); see the warnings")
    _say(progress, "writing metrics.csv, summary.md and report.html")
    parts = (runs_table, headline, metrics, windows_seen, figs, robust, notes, warnings, timing)
    title, about = report_header(runs)
    (out / "summary.md").write_text(_summary_md(out, *parts, title=title, about=about, criteria=criteria))
    html_path = out / "report.html"
    html_path.write_text(_report_html(*parts, title=title, about=about, criteria=criteria))
    return html_path


def report_header(runs: list[Run]) -> tuple[str, str]:
    """The report's title (the runs it compares) and a line naming their plants, G0 and the date.

    Parameters
    ----------
    runs : list of Run
        The runs the report describes.
    """
    names = [r.name for r in runs]
    shown = ", ".join(names[:6]) + (f" and {len(names) - 6} more" if len(names) > 6 else "")
    fmus_: dict[str, None] = {}
    g0s: dict[str, None] = {}
    for r in runs:
        for cname, comp in (r.scenario.get("components", {}) or {}).items():
            if "fmu" in comp:
                fmus_[f"{cname} = {Path(str(comp['fmu'])).stem}"] = None
            g0 = (comp.get("parameters", {}) or {}).get("G0")
            if isinstance(g0, str):
                g0s[f"{cname}: G0 = {g0}"] = None
    from datetime import datetime  # noqa: PLC0415

    when = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    about = "; ".join(x for x in (
        f"FMUs: {', '.join(fmus_)}" if fmus_ else "", ", ".join(g0s), f"written {when}") if x)
    return f"Report: {shown or 'no runs'}", about + "."


def paper_criteria(runs: list[Run], metrics: pd.DataFrame) -> pd.DataFrame:
    """The pass/fail table (:func:`cosim.study.criteria.criteria_table`) of the runs of the paper's
    scenarios (by their ``[run] name``); empty when no run was measured against any criterion.

    Parameters
    ----------
    runs : list of Run
        The report's runs.
    metrics : DataFrame
        Their tidy metrics.
    """
    from cosim.study.criteria import CRITERIA, criteria_table  # noqa: PLC0415

    known = {name for c in CRITERIA for name in c.runs}
    names = {}
    for r in runs:
        scen = str((r.scenario.get("run", {}) or {}).get("name", ""))
        if scen in known:
            names[r.name] = scen
    table = criteria_table(metrics, names)
    return table if (table["verdict"] != "—").any() else table.iloc[0:0]


def _robustness_frame(rob: Robustness) -> pd.DataFrame:
    from cosim.study.robustness import metric_name  # noqa: PLC0415

    t = rob.table.copy()
    t.insert(0, "metric", [metric_name(e, q) for e, q in zip(t["equation"], t["quantity"], strict=True)])
    t["holds"] = t["holds"].map({True: "yes", False: "NO"}).fillna("")
    return t


def timing_table(runs: list[Run]) -> pd.DataFrame:
    """One row per paced run (``[run] realtime``): factors, overruns, lateness, compute per step (us).

    Parameters
    ----------
    runs : list of Run
        Loaded runs; those without run.json ``timing`` have no row.
    """
    rows = []
    for r in runs:
        t = r.info.get("timing") or {}
        if "lateness_us" not in t:
            continue
        late, comp = t["lateness_us"], t.get("compute_us", {})
        rows.append({"run": r.name, "realtime": t["realtime"], "achieved": t.get("achieved_factor"),
                     "overruns": t["overruns"], "policy": t["overrun_policy"],
                     **{f"late {k} (us)": late[k] for k in ("p50", "p90", "p99", "p99.9", "max")},
                     "compute p50 (us)": comp.get("p50"), "compute max (us)": comp.get("max")})
    return pd.DataFrame(rows)


_CRITERIA_NOTE = ("Each paper run against what the paper states: its conditions and bounds with "
                  "its numbers, the claims of Section IV's figures with thresholds of ours (marked).")


def _summary_md(out: Path, runs_table, headline, metrics, windows, figs, robust, notes, warnings,
                timing, *, title: str = "Run report", about: str = "", criteria: Any = None) -> str:
    parts = [f"# {title}\n", f"\n{about}\n\n" if about else "", "## Headline metrics\n",
             markdown_table(headline, index=False)]
    if criteria is not None and len(criteria):
        parts += ["\n## Paper criteria (pass/fail)\n\n", _CRITERIA_NOTE + "\n\n",
                  markdown_table(criteria, index=False)]
    parts += ["\n## Runs\n", markdown_table(runs_table, index=False)]
    if len(timing):
        parts += ["\n## Real-time timing (paced runs)\n", markdown_table(timing, index=False)]
    parts += [f"\n- warning: {w}\n" for w in warnings]
    parts += ["\n## Whole run\n", markdown_table(pivot_window(metrics, RUN_WINDOW))]
    for w in windows:
        parts += [f"\n## Window `{w}` ({window_spans(metrics, w)})\n",
                  markdown_table(pivot_window(metrics, w))]
    if robust:
        parts.append("\n## Robustness figures (controller.robustness)\n")
    for rob in robust:
        parts += [f"\n**{rob.label}** (runs: {', '.join(rob.runs)})\n\n",
                  markdown_table(_robustness_frame(rob), index=False)]
    parts += [f"\n- {n}\n" for n in notes]
    if figs:
        parts.append("\n## Figures\n")
    for fig in figs:
        parts.append(f"\n![{fig.caption}]({fig.path.relative_to(out).as_posix()})\n\n{fig.caption}\n")
    parts.append("\n" + _NOTES_MD)
    return "".join(parts)


_NOTES_MD = (
    "## How the figures are measured\n\n"
    "- RMS and peak over each window `[t_start, t_end)`; `noise_rms` is the RMS of the recorded noise v "
    "of eq. (2) over the same window, and `y_rms_over_noise` divides by it.\n"
    "- `atten_dB` at each `frequency` w: 20 log10(|D(w)|/|Y(w)|) > 0 when y holds less of the sinusoid than "
    "d, amplitudes from a joint least-squares sinusoid fit (lock-in) of d and y at the known frequencies "
    "over the window; empty where d has no such component.\n"
    "- `convergence_after_X`: seconds after marker X from which the RMS of y over every following 0.5 s "
    f"window stays below {CONVERGENCE_FACTOR} x the noise RMS of that span (until the next onset); "
    "empty if never.\n"
)


def _embed_png(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _report_html(runs_table, headline, metrics, windows, figs, robust, notes, warnings, timing, *,
                 title: str = "Run report", about: str = "", criteria: Any = None) -> str:
    esc = html.escape
    body = [f"<h1>{esc(title)}</h1>", f"<p>{esc(about)}</p>" if about else "", "<h2>Headline metrics</h2>",
            _html_table(headline, index=False)]
    if criteria is not None and len(criteria):
        body += ["<h2>Paper criteria (pass/fail)</h2>", f"<p>{esc(_CRITERIA_NOTE)}</p>",
                 _html_table(criteria, index=False).replace("<td>FAIL</td>", '<td class="failed">FAIL</td>')]
    runs_html = _html_table(runs_table, index=False)
    body.append(runs_html.replace("<td>failed</td>", '<td class="failed">failed</td>'))
    if len(timing):
        body += ["<h2>Real-time timing (paced runs)</h2>", _html_table(timing, index=False)]
    if warnings:
        body.append("<ul>" + "".join(f'<li class="warn">{esc(w)}</li>' for w in warnings) + "</ul>")
    if figs:
        body.append("<h2>Figures</h2>")
    for fig in figs:
        body.append(
            f'<figure><img alt="{esc(fig.caption)}" src="{_embed_png(fig.path)}">'
            f"<figcaption>{esc(fig.caption)}</figcaption></figure>"
        )
    body.append("<h2>Details</h2>")
    body.append("<details><summary>Whole run</summary>" + _html_table(pivot_window(metrics, RUN_WINDOW))
                + "</details>")
    for w in windows:
        body.append(f"<details><summary>Window <code>{esc(w)}</code> ({esc(window_spans(metrics, w))})"
                    f"</summary>{_html_table(pivot_window(metrics, w))}</details>")
    if robust or notes:
        items = "".join(
            f"<p><strong>{esc(rob.label)}</strong> (runs: {esc(', '.join(rob.runs))})</p>"
            + _html_table(_robustness_frame(rob), index=False) for rob in robust)
        if notes:
            items += "<ul>" + "".join(f"<li>{esc(n)}</li>" for n in notes) + "</ul>"
        body.append("<details><summary>Robustness figures (<code>controller.robustness</code>)</summary>"
                    f"{items}</details>")
    how = "".join(f"<li>{_inline_code(line[2:])}</li>"
                  for line in _NOTES_MD.splitlines() if line.startswith("- "))
    body.append(f"<details><summary>How the figures are measured</summary><ul>{how}</ul></details>")
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{esc(title)}</title>"
        f"<style>{_CSS}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )
