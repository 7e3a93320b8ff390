"""``cosim plot RUN... [--signals y,u] [--window A:B] [--out FILE]``: overlay recorded signals of runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.engine.errors import UserError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN", help="run folders written by `cosim run`")
    parser.add_argument("--signals", default="y", metavar="A,B",
                        help="comma-separated recorded signals, one panel each (default: y)")
    parser.add_argument("--window", metavar="A:B", help="only this time span, in seconds")
    parser.add_argument("--out", default="plot.png", metavar="FILE",
                        help="the PNG to write (default: plot.png)")


def run(args: argparse.Namespace) -> int:
    from pandas.api.types import is_numeric_dtype  # noqa: PLC0415

    from cosim.study.compare import load_runs, parse_window  # noqa: PLC0415
    from cosim.study.figures import plot_overlay  # noqa: PLC0415

    signals = [s.strip() for s in args.signals.split(",") if s.strip()]
    if not signals:
        raise UserError("--signals: name at least one recorded signal, e.g. --signals y,u")
    window = parse_window(args.window)[0] if args.window else None
    runs = load_runs(args.runs)
    for s in signals:
        if not any(r.has(s) for r in runs):
            have = sorted({c for r in runs for c in r.signals.columns if c != "time"})
            raise UserError(f"--signals: no run recorded {s!r} (recorded: {', '.join(have)})")
        for r in runs:  # String and Binary columns have no axis to be drawn on
            if r.has(s) and not is_numeric_dtype(r.signals[r.alias(s)]):
                raise UserError(f"--signals: {s!r} of run {r.name} holds text or bytes, not numbers; plot "
                                "draws Float, Integer and Boolean signals (`cosim export --csv` shows any)")
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise UserError(f"--out {out}: give a .png file")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig = plot_overlay(runs, signals, out, window)
    print(f"{fig.path}: {fig.caption}")
    return 0
