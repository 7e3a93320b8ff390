"""Pass/fail of the paper's runs against what the paper states (the report's "Paper criteria" table).

One job: for runs of the paper's scenarios (``paper_fig3``, ``paper_fig4``, ``paper_fig5`` and
``paper_fig5_fmu``, ``nonadaptive_known``), compare the report's metrics (:mod:`cosim.study.metrics`, and the
robustness figures of :mod:`cosim.study.robustness`) with the criteria of Jafari, Ioannou,
Fitzpatrick and Wang.  Only what the paper states is checked: its numbered conditions and bounds
(eq. (8) < 1, eq. (9) as a bound on the output, eq. (19) < 1) with the paper's own numbers, and the
claims of Section IV's figures, which the paper states in words ("quickly identifies and rejects",
"destroys the performance"); for those the threshold is ours, and the table says so.  The same
thresholds are what ``tests/test_paper.py`` asserts on the full-length runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pandas as pd

from cosim.study.metrics import RUN_WINDOW

_FIG5 = ("paper_fig5", "paper_fig5_fmu")  # the controller as a block, and as its FMU
_ADAPTIVE = ("paper_fig3", "paper_fig4", *_FIG5)


@dataclass(frozen=True)
class Criterion:
    """One statement of the paper, as a comparison of a metric with a number or another metric.

    Parameters
    ----------
    runs : tuple of str
        The paper scenarios (their ``[run] name``) it applies to.
    source : str
        Where the paper states it (eq. / Theorem / Fig.).
    claim : str
        What it states, briefly.
    window : str
        The metric's window (``"steady"``, ``"after"``, ``"run"`` for whole-run figures).
    metric : str
        The metric of :mod:`cosim.study.metrics` or :mod:`cosim.study.robustness`.
    op : str
        ``"<"``, ``"<="``, ``">="``, or ``"never"`` (no value: the event never happened).
    threshold : float or str
        A number, or the name of a whole-run metric (the bound of eq. (9)).
    ours : bool
        True where the paper states the claim in words and the number is our reading.
    """

    runs: tuple[str, ...]
    source: str
    claim: str
    window: str
    metric: str
    op: str
    threshold: float | str = math.nan
    ours: bool = False


CRITERIA = (
    Criterion(_ADAPTIVE, "Sec. IV, Fig. 3; Theorem 2",
              "after control on the four sinusoids are rejected: the output is at the noise level",
              "steady", "y_rms_over_noise", "<=", 1.15, ours=True),
    Criterion(_ADAPTIVE, "Sec. IV, Fig. 3", "the adaptive law quickly identifies and rejects the sinusoids",
              RUN_WINDOW, "convergence_after_control_on", "<=", 1.0, ours=True),
    Criterion(("paper_fig4",), "Sec. IV, Fig. 4",
              "with the parameters frozen, the sinusoids added at 20 s destroy the performance",
              "after", "y_rms_over_noise", ">=", 10.0, ours=True),
    Criterion(("paper_fig4",), "Sec. IV, Fig. 4", "the frozen (LTI) loop does not recover after the change",
              RUN_WINDOW, "convergence_after_change", "never", ours=True),
    Criterion(_FIG5, "Sec. IV, Fig. 5", "the new sinusoids are identified and rejected quickly",
              "after", "y_rms_over_noise", "<=", 1.2, ours=True),
    Criterion(_FIG5, "Sec. IV, Fig. 5", "after a short transient the output is small again",
              RUN_WINDOW, "convergence_after_change", "<=", 2.0, ours=True),
    Criterion(("nonadaptive_known",), "Theorem 1, eq. (8)", "||G0 K(theta*) Delta_m||_inf < 1",
              RUN_WINDOW, "G0KDm_inf", "<", 1.0),
    Criterion(("nonadaptive_known",), "Theorem 1, eq. (9)",
              "limsup sup |y| <= ||S||_1 v0 (peak |y| in steady state against the bound)",
              "steady", "y_peak", "<=", "bound9"),
    Criterion(_ADAPTIVE, "Theorem 2, eq. (19)",
              "theta_bar_max ||tau0 alpha||_1 ||G0 Delta_m||_1 < 1 (sufficient for bounded signals, "
              "not necessary)", RUN_WINDOW, "cond19_lhs", "<", 1.0),
)


def _value(metrics: pd.DataFrame, run: str, window: str, metric: str) -> float | None:
    """The metric's value, NaN where it has none (a convergence that never happened), None if absent."""
    m = metrics[(metrics["run"] == run) & (metrics["window"] == window) & (metrics["metric"] == metric)]
    return None if m.empty else float(m["value"].iloc[0])


def _verdict(c: Criterion, value: float, limit: float) -> bool:
    if c.op == "never":
        return math.isnan(value)
    if math.isnan(value):
        return False
    return {"<": value < limit, "<=": value <= limit, ">=": value >= limit}[c.op]


def criteria_table(metrics: pd.DataFrame, paper_names: dict[str, str]) -> pd.DataFrame:
    """One row per (run, criterion) for the runs of the paper's scenarios; empty if there are none.

    Parameters
    ----------
    metrics : DataFrame
        The report's tidy metrics (:data:`cosim.study.metrics.COLUMNS`).
    paper_names : dict
        Report run name -> its scenario's ``[run] name`` (the key of :data:`CRITERIA`).

    Returns
    -------
    DataFrame
        Columns run, source, claim, measured, threshold, verdict (``pass``, ``FAIL``, or ``—``
        where the run has no such window or figure, e.g. a run shorter than the window).
    """
    rows = []
    for run, paper in paper_names.items():
        for c in (c for c in CRITERIA if paper in c.runs):
            value = _value(metrics, run, c.window, c.metric)
            if isinstance(c.threshold, str):
                limit = _value(metrics, run, RUN_WINDOW, c.threshold)
                shown = f"{c.op} {c.threshold}" + ("" if limit is None else f" = {limit:.4g}")
            else:
                limit = c.threshold
                shown = "no value (never)" if c.op == "never" else f"{c.op} {c.threshold:g}"
            if c.ours:
                shown += " (ours)"
            what = c.metric + ("" if c.window == RUN_WINDOW else f" @{c.window}")
            if value is None or limit is None or (c.op != "never" and math.isnan(value) and
                                                  not c.metric.startswith("convergence")):
                verdict, measured = "—", "not in this run"
            else:
                verdict = "pass" if _verdict(c, value, limit) else "FAIL"
                measured = "never" if math.isnan(value) else f"{value:.4g}"
            rows.append({"run": run, "source": c.source, "claim": c.claim, "metric": what,
                         "measured": measured, "threshold": shown, "verdict": verdict})
    return pd.DataFrame(rows, columns=["run", "source", "claim", "metric", "measured", "threshold",
                                       "verdict"])


__all__ = ["CRITERIA", "Criterion", "criteria_table"]
