"""``cosim plot RUN... [--signals y,u] [--window A:B] [--out FILE] [--follow]``: overlay runs' signals.

``--follow RUN`` watches one run while it goes (a paced run, ``[run] realtime``): every second the
figure is drawn again from the rows the run has written so far (``cosim.engine.output.live``), until
the run ends; exit 0 when it ended ok (or the model terminated it), 1 when it did not, 130 on Ctrl-C.
Without a display (or with ``--out``) the PNG is rewritten atomically each second; with one, the
figure is a matplotlib window (and the final figure is also written to the PNG).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from cosim.engine.errors import UserError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN", help="run folders written by `cosim run`")
    parser.add_argument("--signals", default="y", metavar="A,B",
                        help="comma-separated recorded signals, one panel each (default: y)")
    parser.add_argument("--window", metavar="A:B", help="only this time span, in seconds")
    parser.add_argument("--out", default=None, metavar="FILE",
                        help="the PNG to write (default: plot.png)")
    parser.add_argument("--follow", action="store_true",
                        help="one RUN, still going: redraw every second until it ends (exit 0 ok, 1 not ok)")


def run(args: argparse.Namespace) -> int:
    if args.follow:
        out = Path(args.out or "plot.png")
        try:   # from the first line: a Ctrl-C while this command still imports stops following too
            return _run(args)
        except KeyboardInterrupt:   # the run is not ours: it goes on
            print(f"stopped following {args.runs[0]} (the run goes on; {out} holds the last drawing)",
                  file=sys.stderr)
            return 130
    return _run(args)


def _run(args: argparse.Namespace) -> int:
    from cosim.study.metrics import read_run_info  # noqa: PLC0415

    if not args.follow:   # bad folders before pandas and matplotlib are imported
        for r in args.runs:
            read_run_info(r)
    from cosim.study.compare import load_runs, parse_window  # noqa: PLC0415

    signals = [s.strip() for s in args.signals.split(",") if s.strip()]
    if not signals:
        raise UserError("--signals: name at least one recorded signal, e.g. --signals y,u")
    window = parse_window(args.window)[0] if args.window else None
    out = Path(args.out or "plot.png")
    if out.suffix.lower() != ".png":
        raise UserError(f"--out {out}: give a .png file")
    if args.follow:
        if len(args.runs) != 1:
            raise UserError(f"--follow: give one run folder to follow (got {len(args.runs)})")
        out.parent.mkdir(parents=True, exist_ok=True)
        return follow(Path(args.runs[0]), signals, window, out, window_ok=args.out is None)
    runs = load_runs(args.runs)
    check_signals(runs, signals)
    from cosim.study.figures import plot_overlay  # noqa: PLC0415 - matplotlib once there is a figure to draw

    out.parent.mkdir(parents=True, exist_ok=True)
    fig = plot_overlay(runs, signals, out, window)
    print(f"{fig.path}: {fig.caption}")
    return 0


def check_signals(runs, signals: list[str]) -> None:
    """``UserError`` for a signal no run recorded, or one that holds text or bytes."""
    from pandas.api.types import is_numeric_dtype  # noqa: PLC0415

    for s in signals:
        if not any(r.has(s) for r in runs):
            have = sorted({c for r in runs for c in r.signals.columns if c != "time"})
            raise UserError(f"--signals: no run recorded {s!r} (recorded: {', '.join(have)})")
        for r in runs:  # String and Binary columns have no axis to be drawn on
            if r.has(s) and not is_numeric_dtype(r.signals[r.alias(s)]):
                raise UserError(f"--signals: {s!r} of run {r.name} holds text or bytes, not numbers; plot "
                                "draws Float, Integer and Boolean signals (`cosim export --csv` shows any)")


#: seconds between two drawings of a followed run
PERIOD = 1.0
#: how long --follow waits for a run to start writing the folder (its run.json)
WAIT = 60.0


def follow(folder: Path, signals: list[str], window, out: Path, window_ok: bool = True) -> int:
    """Draw ``folder``'s run every :data:`PERIOD` seconds until it ends; the exit code (0 ok, 1 not ok).

    The rows come from the run's stream as it grows (:class:`cosim.engine.output.live.StreamFollower`,
    complete batches only); once the run has ended the finished folder is read as ``cosim plot``
    reads it (a folder a dead run left is recovered) and drawn a last time.
    """
    from cosim.engine.output import runfolder  # noqa: PLC0415
    from cosim.engine.output.live import StreamFollower, is_live  # noqa: PLC0415
    from cosim.study.compare import load_runs  # noqa: PLC0415
    from cosim.study.metrics import run_of  # noqa: PLC0415

    deadline = time.monotonic() + WAIT
    while not (folder / runfolder.RUN_JSON).is_file():  # the run may not have started yet
        if time.monotonic() > deadline:
            raise UserError(f"{folder}: no run started writing this folder within {WAIT:g} s "
                            "(give the run's --out folder)")
        time.sleep(0.1)
    show = _Display(out, window_ok)
    try:
        with StreamFollower(folder / runfolder.STREAM) as stream:
            checked = False
            while runfolder.is_locked(folder):   # a run is going (or starting: run.json not yet "running")
                tick = time.monotonic()
                table = stream.table() if is_live(folder) and stream.poll() else None
                if table is not None:
                    run = run_of(folder, table, runfolder.read_run_json(folder))
                    if not checked:
                        check_signals([run], signals)
                        checked = True
                    show.draw([run], signals, window or _whole_run(run.info))
                show.wait(max(0.0, PERIOD - (time.monotonic() - tick)))
        try:
            run = load_runs([folder])[0]   # ended: the finished (or recovered) folder
        except UserError:
            doc = runfolder.read_run_json(folder)
            if doc.get("status") in (None, "ok", "terminated"):
                raise
            print(f"{folder}: the run ended {doc['status']} with nothing to draw: {doc.get('message', '')}",
                  file=sys.stderr)   # e.g. failed before its first step
            return 1
        check_signals([run], signals)
        show.draw([run], signals, window, final=True)
    finally:
        show.close()
    status = runfolder.read_run_json(folder).get("status", "unknown")
    print(f"{out}: {', '.join(signals)} of {folder.name} (run {status})")
    return 0 if status in ("ok", "terminated") else 1


def _whole_run(info: dict) -> tuple[float, float] | None:
    """The run's [start, stop] (from its run.json): a live figure's time axis, which the curves fill."""
    run = (info.get("scenario", {}) or {}).get("run", {}) or {}
    try:
        return float(run.get("start", 0.0)), float(run["stop"])
    except (KeyError, TypeError, ValueError):
        return None


#: the interactive matplotlib backends --follow tries, in order, when there is a display
_GUI_BACKENDS = ("QtAgg", "GTK4Agg", "GTK3Agg", "TkAgg", "WXAgg", "MacOSX")


class _Display:
    """Where a followed run is drawn: a PNG rewritten atomically, or a window when there is a display."""

    def __init__(self, out: Path, window_ok: bool) -> None:
        from cosim.study import figures  # noqa: PLC0415 - sets the Agg backend

        self.out, self.figures, self.fig = out, figures, None
        self.tmp = out.with_name(f".{out.stem}.{os.getpid()}.tmp.png")
        self.window = False
        if window_ok and (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            for backend in _GUI_BACKENDS:   # the first toolkit that opens a window here
                try:
                    figures.plt.switch_backend(backend)
                    figures.plt.close(figures.plt.figure())
                except Exception:  # noqa: BLE001 - not installed, or no display after all
                    continue
                figures.plt.ion()
                self.window = True
                break
            else:
                figures.plt.switch_backend("Agg")   # no GUI toolkit: the PNG it is

    def draw(self, runs, signals: list[str], window, final: bool = False) -> None:
        """Draw ``runs``; the PNG (every time headless, at the end in a window) replaces the old one whole."""
        self.fig = self.figures.draw_overlay(runs, signals, window, fig=self.fig)
        if self.window:
            self.fig.canvas.draw_idle()
            self.figures.plt.pause(0.01)
        if final or not self.window:
            self.fig.savefig(self.tmp, dpi=110)
            os.replace(self.tmp, self.out)

    def wait(self, seconds: float) -> None:
        """Sleep (a window keeps handling its events meanwhile)."""
        if self.window and seconds > 0:
            self.figures.plt.pause(seconds)
        else:
            time.sleep(seconds)

    def close(self) -> None:
        """Close the figure and remove a temporary PNG an interrupt left."""
        if self.fig is not None:
            self.figures.plt.close(self.fig)
        self.tmp.unlink(missing_ok=True)
