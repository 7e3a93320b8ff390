"""``cosim export RUN --csv [--signals A,B] [--window A:B] [--out FILE]``: a run's signals as CSV."""

from __future__ import annotations

import argparse

from cosim.engine.errors import UserError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", metavar="RUN", help="a run folder written by `cosim run`")
    parser.add_argument("--csv", action="store_true", required=True,
                        help="write CSV (time + one column per signal, full double precision)")
    parser.add_argument("--signals", metavar="A,B", help="comma-separated signals (default: all recorded)")
    parser.add_argument("--window", metavar="A:B", help="only this time span, in seconds")
    parser.add_argument("--out", metavar="FILE", help="the CSV file (default: RUN/signals.csv)")


def run(args: argparse.Namespace) -> int:
    from cosim.study.metrics import read_run_info  # noqa: PLC0415

    read_run_info(args.run)   # a bad folder before pandas is imported
    from cosim.study.compare import export_csv  # noqa: PLC0415

    signals = [s.strip() for s in args.signals.split(",") if s.strip()] if args.signals else None
    if signals == []:
        raise UserError("--signals: name at least one recorded signal")
    path = export_csv(args.run, args.out, signals, args.window)
    print(f"wrote {path}")
    return 0
