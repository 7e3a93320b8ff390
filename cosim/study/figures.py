"""The report's figures (matplotlib, Agg backend: no display needed).

One job: turn loaded runs (``cosim.study.metrics.Run``) into PNG files.  Every
function returns the figures it wrote, so a run without, say, controller
signals simply contributes no adaptation panel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # before pyplot: reports are written in worker processes without a display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

#: Marker name -> (line style, colour, label) on time plots.
MARKER_STYLE = {
    "control_on": ("--", "tab:green", "control on"),
    "freeze": (":", "tab:purple", "parameters frozen"),
    "change": ("-.", "tab:red", "new sinusoids"),
}
#: Plots never need more points than this; a min/max envelope per bin keeps every peak visible.
MAX_PLOT_POINTS = 8000


@dataclass(frozen=True)
class Figure:
    """A written figure: its file and a one-sentence caption."""

    path: Path
    caption: str


def envelope(
    t: np.ndarray, x: np.ndarray, max_points: int = MAX_PLOT_POINTS
) -> tuple[np.ndarray, np.ndarray]:
    """Decimate for plotting by keeping each bin's min and max, so peaks survive."""
    n = t.size
    if n <= max_points:
        return t, x
    bins = max_points // 2
    m = -(-n // bins)  # ceil: every sample is in a bin, the last ones too (a window keeps its end)
    pad = bins * m - n  # the last bin is filled up with the last sample, which changes no min or max
    tb = np.concatenate([t, np.full(pad, t[-1])]).reshape(bins, m)
    xb = np.concatenate([x, np.full(pad, x[-1])]).reshape(bins, m)
    lo, hi = xb.argmin(axis=1), xb.argmax(axis=1)
    first = np.minimum(lo, hi)
    second = np.maximum(lo, hi)
    rows = np.arange(bins)
    tt = np.column_stack([tb[rows, first], tb[rows, second]]).ravel()
    xx = np.column_stack([xb[rows, first], xb[rows, second]]).ravel()
    return tt, xx


def _mark(ax, markers: dict[str, float], labels: bool) -> None:
    for name, tm in sorted(markers.items(), key=lambda kv: kv[1]):
        ls, color, label = MARKER_STYLE.get(name, ("--", "0.4", name))
        ax.axvline(tm, ls=ls, color=color, lw=1.0, label=label if labels else None)


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def _ylabel(run, role: str = "y") -> str:
    alias, unit = run.alias(role), run.unit(role)
    return f"{alias} ({unit})" if unit else alias


def plot_output(run, path: Path) -> Figure:
    """y(t) of one run with control onset, freeze and the 20 s change marked (as Figs 3-5)."""
    fig, ax = plt.subplots(figsize=(9, 3.2))
    t, y = envelope(run.t, run.col("y"))
    ax.plot(t, y, lw=0.5, color="tab:blue", label=run.alias("y"))
    _mark(ax, run.markers, labels=True)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(_ylabel(run))
    title = "measured output y = G[u] + d, eq. (1)" if run.alias("y") == "y" else f"output {run.alias('y')}"
    ax.set_title(f"{run.name}: {title}")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    marks = ", ".join(f"{MARKER_STYLE.get(k, ('', '', k))[2]} at {v:g} s" for k, v in run.markers.items())
    return Figure(path, f"{run.name}: output {run.alias('y')} against time"
                  + (f" ({marks})." if marks else "."))


def plot_outputs_together(runs, path: Path) -> Figure:
    """All runs' y(t) stacked, shared axes: the comparison at a glance."""
    fig, axes = plt.subplots(len(runs), 1, figsize=(9, 1.9 * len(runs) + 0.6), sharex=True, squeeze=False)
    ymax = max(float(np.max(np.abs(r.col("y")))) for r in runs)
    for ax, run in zip(axes[:, 0], runs, strict=True):
        t, y = envelope(run.t, run.col("y"))
        ax.plot(t, y, lw=0.5, color="tab:blue", label=f"{run.name}: {run.alias('y')}")
        _mark(ax, run.markers, labels=True)  # each panel its own legend: its run and its markers
        ax.set_ylim(-1.05 * ymax, 1.05 * ymax)
        ax.set_ylabel(_ylabel(run), fontsize=8)
        ax.legend(loc="upper right", fontsize=7, ncol=4)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Figure(path, "Output of every run on the same scale, one panel per run with its markers.")


def plot_steady_residual(runs, path: Path, window: str = "steady") -> Figure | None:
    """y over the steady-state window on its own scale, against the noise floor of eq. (2).

    The whole-run plots span the disturbance before control (|y| up to ~2.5), where the residual
    after rejection is a flat line.  Here each run has its own axis, sized to the window's data:
    y (light), its RMS over a sliding 1/20 of the window (dark) and the RMS of the noise v over
    the window (dashed), so "y at the noise level" can be seen.  Runs without the window or
    without y have no panel; None when no run has one.

    Parameters
    ----------
    runs : list of Run
        The loaded runs.
    path : Path
        The PNG to write.
    window : str
        The window drawn (a ``[report] windows`` name).
    """
    from cosim.study.metrics import sliding_rms  # noqa: PLC0415

    runs = [r for r in runs if r.has("y") and window in r.windows]
    if not runs:
        return None
    fig, axes = plt.subplots(len(runs), 1, figsize=(9, 1.9 * len(runs) + 0.7), squeeze=False)
    ratios = []
    for ax, run in zip(axes[:, 0], runs, strict=True):
        a, b = run.windows[window]
        sel = (run.t >= a) & (run.t < b)
        t, y = run.t[sel], run.col("y")[sel]
        ty, yy = envelope(t, y)
        ax.plot(ty, yy, lw=0.4, color="tab:blue", alpha=0.35, label=f"{run.name}: {run.alias('y')}")
        ts, rs = sliding_rms(t, y, (b - a) / 20)
        ax.plot(ts + (b - a) / 40, rs, lw=1.6, color="tab:blue", label=f"RMS of {run.alias('y')}, "
                f"{(b - a) / 20:.3g} s windows")
        if run.has("v") and sel.any():
            floor = float(np.sqrt(np.mean(run.col("v")[sel] ** 2)))
            ax.axhline(floor, color="tab:red", ls="--", lw=1.1, label=f"RMS of the noise {run.alias('v')}")
            if floor > 0:
                ratios.append(f"{run.name} {np.sqrt(np.mean(y**2)) / floor:.3f}")
        top = float(np.max(np.abs(y))) if y.size else 1.0
        ax.set_ylim(-1.15 * top, 1.15 * top if top > 0 else 1.0)
        ax.set_xlim(a, b)
        ax.set_ylabel(_ylabel(run), fontsize=8)
        ax.legend(loc="lower right", fontsize=7, ncol=3)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(f"residual in the {window} window, each run on its own scale", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    said = f" RMS(y)/RMS(v): {', '.join(ratios)}." if ratios else ""
    return Figure(path, f"Output in the {window} window on a scale where the noise floor shows: y, its "
                  f"sliding RMS and the RMS of the noise v over the window (dashed).{said}")


def plot_adaptation(runs, path: Path) -> Figure | None:
    """|theta| and lambda_min(P) of the adaptive law, eqs. (16)-(18), for runs that record them."""
    runs = [r for r in runs if r.has("theta_norm") or r.has("lambda_min_P")]
    if not runs:
        return None
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    styles = ("-", "--", ":", "-.")  # runs often coincide until their events: keep each visible
    for ax, sig, log in ((a1, "theta_norm", False), (a2, "lambda_min_P", True)):
        for k, (names, t, x) in enumerate(_distinct_curves([r for r in runs if r.has(sig)], sig)):
            t, x = envelope(t, x)
            style = {"lw": 1.6 - 0.3 * (k % 4), "ls": styles[k % 4], "label": ", ".join(names)}
            if log:
                ax.semilogy(t, np.where(x > 0, x, np.nan), **style)
            else:
                ax.plot(t, x, **style)
    a1.set_ylabel(r"$|\hat\theta|$")
    a2.set_ylabel(r"$\lambda_{min}(P)$")
    a2.set_xlabel("time (s)")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Figure(path, "Norm of the parameter estimate and smallest eigenvalue of the covariance P "
                  "(the covariance monitoring of Sec. III-B keeps it above a floor); runs whose curves "
                  "are identical share one line.")


def _distinct_curves(runs, sig: str) -> list[tuple[list[str], np.ndarray, np.ndarray]]:
    """(run names, t, x) per distinct recording of ``sig``: identical curves collapse into one line."""
    out: list[tuple[list[str], np.ndarray, np.ndarray]] = []
    for run in runs:
        t, x = run.t, run.col(sig)
        for names, t2, x2 in out:
            if t2.shape == t.shape and np.array_equal(t2, t) and np.array_equal(x2, x, equal_nan=True):
                names.append(run.name)
                break
        else:
            out.append(([run.name], t, x))
    return out


def amplitude_spectrum(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum with a Hann window, scaled so a sinusoid of amplitude a reads a.

    Returns frequencies in rad/s (to compare with the paper's omega_i) and amplitudes.
    """
    n = x.size
    dt = float(np.median(np.diff(t)))
    win = np.hanning(n)
    spec = np.fft.rfft((x - x.mean()) * win)
    amp = 2.0 * np.abs(spec) / win.sum()
    return 2 * math.pi * np.fft.rfftfreq(n, dt), amp


def plot_spectra(runs, path: Path) -> Figure | None:
    """Spectrum of y per run in each window: before control, steady state, after the change (or late)."""
    shown = ("before", "steady", "after", "late")
    runs = [r for r in runs if r.has("y") and any(w in r.windows for w in shown)]
    if not runs:
        return None
    fig, axes = plt.subplots(len(runs), 1, figsize=(9, 2.3 * len(runs) + 0.6), sharex=True, squeeze=False)
    for ax, run in zip(axes[:, 0], runs, strict=True):
        for w in shown:
            if w not in run.windows:
                continue
            a, b = run.windows[w]
            sel = (run.t >= a) & (run.t < b)
            if sel.sum() < 16:
                continue
            f, amp = amplitude_spectrum(run.t[sel], run.col("y")[sel])
            keep = (f >= 5.0) & (f <= 5000.0)
            ax.loglog(f[keep], np.maximum(amp[keep], 1e-7), lw=0.6, label=f"{w} [{a:g}, {b:g}) s")
        for w in run.frequencies:
            ax.axvline(w, color="0.6", lw=0.6, ls=":")
        ax.set_ylabel(f"|Y| ({run.name})", fontsize=8)
        ax.grid(alpha=0.3, which="both")
        if ax.get_lines() and any(not ln.get_label().startswith("_") for ln in ax.get_lines()):
            ax.legend(fontsize=7, loc="lower left")
        else:  # a run that ended (crashed) before any window had enough samples
            ax.text(0.5, 0.5, "no window long enough", transform=ax.transAxes, ha="center", fontsize=8)
    axes[-1, 0].set_xlabel("frequency (rad/s)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Figure(path, "Amplitude spectrum of y (Hann window) before control, in steady state and after "
                  "the change; dotted lines: the disturbance frequencies.")


def plot_bode(path: Path) -> Figure | None:
    """The Bode plot of Fig. 2 (G and G0), drawn by the FMU package's ``fmus.bode.plot_fig2``.

    Its markers step the two FMUs: that native code runs in a supervised child (``call_isolated``),
    never in the process that writes the report.
    """
    try:
        from cosim.fmus.bode import plot_fig2  # noqa: PLC0415 - owned by the FMU package
    except ImportError:
        return None
    from cosim.engine.process.isolate import call_isolated  # noqa: PLC0415

    def measure(fmu: Path, w, h, **kw):   # only what no earlier report kept: reading those runs no FMU
        return call_isolated("cosim.fmus.bode:measure_frequency_response", fmu, w, h, **kw,
                             what=f"measuring Fig. 2's markers from {fmu.name}")

    plot_fig2(path, measure=measure)
    plt.close("all")
    return Figure(path, "Fig. 2: Bode plot of the full-order model G(s) and the nominal model G0(s), "
                  "eq. (20).")


def uses_fig2_models(run) -> bool:
    """Whether the run is about the plant pair of Fig. 2: BeamPlant19 controlled with G0 = NominalPlant3."""
    comps = (run.scenario.get("components", {}) or {}).values()
    plant = any(c.get("fmu") == "BeamPlant19" for c in comps)
    g0 = any(str(c.get("block", "")).endswith("Controller")
             and (c.get("parameters", {}) or {}).get("G0", "NominalPlant3") == "NominalPlant3" for c in comps)
    return plant and g0


def plot_timing(run, path: Path) -> Figure | None:
    """A paced run's step lateness (start minus deadline, ``[run] realtime``): histogram, percentiles marked.

    The histogram is run.json's ``timing.lateness_hist`` (pace.c's log-linear bins, lower edge in us),
    drawn on a log axis; None for a run that was not paced.

    Parameters
    ----------
    run : cosim.study.metrics.Run
        A loaded run (its run.json in ``run.info``).
    path : Path
        The PNG to write.
    """
    timing = run.info.get("timing") or {}
    hist = timing.get("lateness_hist")
    if not hist:
        return None
    lo = np.array([b for b, _ in hist], dtype=float)
    counts = np.array([c for _, c in hist], dtype=float)
    x = np.maximum(lo, 1e-3)   # a lateness of 0 us (the first step) on the log axis
    fig, ax = plt.subplots(figsize=(9, 3.2))
    ax.bar(x, counts, width=np.maximum(x / 64, 1e-3), align="edge", color="tab:blue", lw=0)
    late = timing["lateness_us"]
    for key, style in (("p50", "--"), ("p99", "-."), ("p99.9", ":"), ("max", "-")):
        ax.axvline(max(late[key], 1e-3), ls=style, color="tab:red", lw=0.8, label=f"{key} {late[key]:.3g} us")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("lateness of the step start (us)")
    ax.set_ylabel("steps")
    ax.set_title(f"{run.name}: paced at {timing['realtime']:g}x, achieved "
                 f"{timing.get('achieved_factor') or 0:.4g}x, {timing['overruns']} overruns "
                 f"({timing['overrun_policy']})")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Figure(path, f"{run.name}: lateness of each step's start against its real-time deadline "
                  f"({timing['paced_steps']} steps; p50 {late['p50']:.3g} us, p99 {late['p99']:.3g} us).")


def make_figures(runs, fig_dir: Path, progress=None) -> list[Figure]:
    """Write every figure of the report into ``fig_dir``; return them in report order.

    Study-specific figures appear only where they apply: the adaptation panel for runs that
    record the controller's signals, the Fig. 2 Bode plot when a run uses its two models.
    ``progress`` (optional) is called with a line of text per figure.
    """
    fig_dir = Path(fig_dir)
    out: list[Figure] = []
    with_y = [r for r in runs if r.has("y") and len(r.signals)]
    todo = [(f"output of {r.name}", lambda r=r: plot_output(r, fig_dir / f"y_{_safe(r.name)}.png"))
            for r in with_y]
    if len(with_y) > 1:
        todo.append(("outputs together", lambda: plot_outputs_together(with_y, fig_dir / "y_all.png")))
    if with_y:  # both need the output: without it there is nothing to draw (or to announce)
        todo.append(("steady-state residual", lambda: plot_steady_residual(with_y, fig_dir / "y_steady.png")))
        todo += [("adaptation", lambda: plot_adaptation(with_y, fig_dir / "adaptation.png")),
                 ("spectra", lambda: plot_spectra(with_y, fig_dir / "spectra.png"))]
    todo += [(f"timing of {r.name}", lambda r=r: plot_timing(r, fig_dir / f"timing_{_safe(r.name)}.png"))
             for r in runs if (r.info.get("timing") or {}).get("lateness_hist")]
    if any(uses_fig2_models(r) for r in runs):
        todo.append(("Fig. 2 Bode plot", lambda: plot_bode(fig_dir / "bode_fig2.png")))
    for what, draw in todo:
        fig = draw()
        if fig is not None:  # said once it is on disk: a figure that does not apply is never claimed
            out.append(fig)
            if progress is not None:
                progress(f"figure {len(out)}: {what} ({fig.path.name})")
    return out


def plot_overlay(runs, signals, path: Path, window: tuple[float, float] | None = None,
                 labels: dict[str, str] | None = None) -> Figure:
    """Any recorded signals of any runs on one time axis: one panel per signal, every run overlaid.

    ``signals`` are aliases (a role such as ``y`` maps to each run's ``[report] signal``); a run
    that did not record one is left out of that panel.  Units come from the recording.  ``labels``
    (run name -> legend text, e.g. ``"ctrl.N = 10"``) replace the run names; the first run's
    markers (control on, a change) are drawn as vertical lines.  A ``window`` that holds no sample
    of any run is a ``UserError`` naming the runs' spans.
    """
    signals = list(signals)
    fig = draw_overlay(runs, signals, window, labels)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    names = ", ".join(r.name for r in runs)
    return Figure(Path(path), f"{', '.join(signals)} of {names} against time.")


def draw_overlay(runs, signals, window: tuple[float, float] | None = None,
                 labels: dict[str, str] | None = None, fig=None):
    """:func:`plot_overlay`'s drawing, into ``fig`` (cleared; a new figure when None); returns the figure.

    ``cosim plot --follow`` redraws the same window's figure each second with it.

    Parameters
    ----------
    runs : list of cosim.study.metrics.Run
        The loaded runs, overlaid in each panel.
    signals : iterable of str
        Aliases, one panel each.
    window : (float, float), optional
        Only this time span (s).
    labels : dict, optional
        Run name -> legend text.
    fig : matplotlib.figure.Figure, optional
        Draw into this figure (cleared first) instead of a new one.
    """
    from cosim.engine.errors import UserError  # noqa: PLC0415

    signals = list(signals)
    labels = labels or {}
    if window is not None and not any(((r.t >= window[0]) & (r.t <= window[1])).any() for r in runs):
        spans = ", ".join(f"{r.name} [{r.t[0]:g}, {r.t[-1]:g}] s" if r.t.size else f"{r.name} (empty)"
                          for r in runs)
        raise UserError(f"window {window[0]:g}:{window[1]:g} holds no sample of any run ({spans}).")
    size = (9, 2.6 * len(signals) + 0.6)
    if fig is None:
        fig = plt.figure(figsize=size)
    else:
        fig.clf()
    axes = fig.subplots(len(signals), 1, sharex=True, squeeze=False)
    styles = ("-", "--", ":", "-.")
    for ax, sig in zip(axes[:, 0], signals, strict=True):
        units = set()
        for k, run in enumerate(runs):
            if not run.has(sig):
                continue
            t, x = run.t, run.col(sig)
            if window is not None:
                sel = (t >= window[0]) & (t <= window[1])
                t, x = t[sel], x[sel]
            t, x = envelope(t, x)
            name = labels.get(run.name, run.name)
            # later curves thinner and translucent, so the last one drawn does not hide the others
            plain = len(signals) == 1 and run.alias(sig) == sig
            ax.plot(t, x, lw=1.1 if k == 0 else 0.8, alpha=1.0 if k == 0 else 0.75, ls=styles[(k // 10) % 4],
                    label=name if plain else f"{name}: {run.alias(sig)}", zorder=len(runs) - k)
            units.add(run.unit(sig))
        unit = next(iter(units)) if len(units) == 1 else ""
        ax.set_ylabel(f"{sig} ({unit})" if unit else sig)
        ax.grid(alpha=0.3)
        if ax.get_lines():
            if runs and runs[0].markers:
                _mark(ax, runs[0].markers, labels=ax is axes[0, 0])
            ax.legend(fontsize=7, loc="upper right")
        else:
            ax.text(0.5, 0.5, f"no run recorded {sig!r}", transform=ax.transAxes, ha="center")
    axes[-1, 0].set_xlabel("time (s)")
    if window is not None:
        axes[-1, 0].set_xlim(*window)
    fig.tight_layout()
    return fig
