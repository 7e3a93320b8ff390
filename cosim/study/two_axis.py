"""Per-axis metrics and figures of two-axis runs (issue 17): the paper's metrics, once per axis.

A two-axis run records ``y_x``, ``y_y`` (measured outputs), ``v_x``, ``v_y`` (the noises) and
optionally ``u_x``, ``u_y``.  Each axis is viewed as a one-axis run (``y``, ``v``, ``u``) and
measured by ``cosim.study.metrics.metrics_of``: RMS(y)/noise per window, convergence after
control-on and after the change, with the same definitions as the paper runs.  On top, the
convergence to the issue's level 1.2 x noise after the change (``convergence_after_change_1.2``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd

from cosim.engine.errors import UserError
from cosim.study import metrics as report

AXES = ("x", "y")
#: level of the "re-converges" figure: sliding RMS(y) (0.5 s) stays below this multiple of the noise
RECONVERGE_FACTOR = 1.2


def axis_run(run: report.Run, axis: str) -> report.Run:
    """One axis of a loaded two-axis run as a one-axis run (aliases y, v, u)."""
    names = {f"{s}_{axis}": s for s in ("y", "v", "u", "d")}
    if f"y_{axis}" not in run.signals.columns:
        raise UserError(f"{run.path}: no column y_{axis}; record y_x, y_y, v_x, v_y for a two-axis run")
    cols = ["time"] + [c for c in names if c in run.signals.columns]
    return dataclasses.replace(run, name=f"{run.name}", signals=run.signals[cols].rename(columns=names))


def axis_metrics(run_dir: str | Path) -> pd.DataFrame:
    """Tidy metrics (run, axis, window, metric, value) of a two-axis run folder."""
    run = report.load_run(run_dir)
    frames = []
    for axis in AXES:
        one = axis_run(run, axis)
        m = report.metrics_of(one)
        noise = report.rms(one.col("v")) if one.has("v") else np.nan
        if "change" in one.markers and np.isfinite(noise):
            t = report.convergence_time(one.t, one.col("y"), one.markers["change"], RECONVERGE_FACTOR * noise)
            row = {"run": one.name, "window": report.RUN_WINDOW, "metric": "convergence_after_change_1.2",
                   "value": t, "unit": "s"}
            m = pd.concat([m, pd.DataFrame([{k: v for k, v in row.items() if k in m.columns}])],
                          ignore_index=True)
        m.insert(1, "axis", axis)
        frames.append(m)
    return pd.concat(frames, ignore_index=True)


#: (column title, window, metric) of the per-axis table
COLUMNS = (
    ("noise RMS", report.RUN_WINDOW, "noise_rms"),
    ("RMS(y)/noise steady", "steady", "y_rms_over_noise"),
    ("RMS(y)/noise after", "after", "y_rms_over_noise"),
    ("conv. after on (s)", report.RUN_WINDOW, "convergence_after_control_on"),
    ("back to 1.2 x noise after change (s)", report.RUN_WINDOW, "convergence_after_change_1.2"),
)


def axis_table(run_dirs: list[str | Path]) -> pd.DataFrame:
    """One row per (run, axis): the figures of ``COLUMNS`` (NaN where a run has no such window)."""
    rows = []
    for d in run_dirs:
        m = axis_metrics(d)
        for axis in AXES:
            sel = m[m["axis"] == axis]
            row = {"run": Path(d).name, "axis": axis}
            for title, window, metric in COLUMNS:
                v = sel[(sel["window"] == window) & (sel["metric"] == metric)]["value"]
                row[title] = float(v.iloc[0]) if len(v) else np.nan
            rows.append(row)
    return pd.DataFrame(rows)


def plot_axes(run_dirs: list[str | Path], out_png: str | Path, width: float = 0.5) -> Path:
    """Per axis: sliding RMS(y) / noise RMS over time for each run (coupled vs decentralized)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 5))
    axs = fig.subplots(2, 1, sharex=True)
    for d in run_dirs:
        run = report.load_run(d)
        for ax, axis in zip(axs, AXES, strict=True):
            one = axis_run(run, axis)
            noise = report.rms(one.col("v"))
            t, r = report.sliding_rms(one.t, one.col("y"), width)
            ax.semilogy(t + width / 2, r / noise, label=run.name)
    for ax, axis in zip(axs, AXES, strict=True):
        ax.axhline(1.0, color="k", lw=0.8, ls=":")
        ax.axhline(RECONVERGE_FACTOR, color="r", lw=0.8, ls="--")
        ax.set_ylabel(f"RMS(y_{axis}) / noise")
        ax.grid(True, which="both", alpha=0.3)
    axs[0].legend(fontsize=8)
    axs[1].set_xlabel("time (s)")
    fig.suptitle(f"Two axes: sliding RMS ({width} s) of each axis's output over its noise RMS")
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    return out


# --------------------------------------------------------------------------------------------------
# Robustness of the adapted two-axis loops: eq. (8) with sigma_max, Theta frozen at the end of a run
# --------------------------------------------------------------------------------------------------


def run_keeping_controllers(scenario_path: str | Path, out_dir: str | Path,
                            overrides: dict[str, object] | None = None) -> dict[str, object]:
    """Run a two-axis scenario in this process and return its controller objects, as adapted at the end.

    In-process on purpose (the controllers' Theta is not a recorded signal): for studies of our
    own shipped scenarios, not for untrusted FMUs (``cosim run`` isolates those).
    """
    from cosim.engine import run as engine_run
    from cosim.engine.model.scenario import load_scenario
    from cosim.engine.model.system import build_system

    scenario = load_scenario(scenario_path)
    for key, value in (overrides or {}).items():
        scenario = scenario.set(key, value)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    system = build_system(scenario, {})
    try:
        engine_run.probe_steps(system)
        res = engine_run._simulate(system, out, False, {})   # the body of run_scenario, system kept
        if res.status != "ok":
            raise RuntimeError(f"{scenario_path}: run {res.status}: {res.message}")
        return {name: c.ctrl for name, c in system.components.items() if hasattr(c, "ctrl")}
    finally:
        system.free()


def robustness_of_runs(c_plant: float, decentralized: dict[str, object], coupled: object,
                       c_model: float, omegas: dict[str, list[float]] | None = None) -> pd.DataFrame:
    """The MIMO (8) table (``controller.mimo_robustness``) of both adapted controllers on BeamPlant2x2.

    ``decentralized`` holds the two SISO controllers (keys ending in ``_x`` and ``_y``), each
    designed on G0 alone, so its model is diag(G0, G0); the coupled one's model is
    diag(G0, G0) [[1, c_model], [c_model, 1]].
    """
    from cosim.controller.mimo_robustness import small_gain_table
    from cosim.fmus import plants

    pair = tuple(decentralized[k] for k in sorted(decentralized))
    G = lambda w: plants.freqresp2x2(w, c_plant)  # noqa: E731
    rows = []
    for label, g0, K in (("decentralized", plants.G0_2x2(0.0), pair),
                         ("coupled", plants.G0_2x2(c_model), coupled)):
        t = small_gain_table(g0, G, K, omegas)
        t.insert(0, "controller", label)
        rows.append(t)
    return pd.concat(rows, ignore_index=True)
