"""``cosim report RUN_DIR... [--out DIR]``: compare run folders in a pandas/HTML report."""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.engine.errors import UserError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="run folders written by `cosim run`")
    parser.add_argument("--out", default="report", metavar="DIR",
                        help="where metrics.csv, summary.md, report.html and figures/ go (default: report)")


def run(args: argparse.Namespace) -> int:
    from cosim.study.report import format_headline, load_run, read_headline, write_report  # noqa: PLC0415

    statuses = {}
    for d in args.run_dirs:
        # bad input first, with the folder named, before any figure is drawn
        statuses[Path(d).name] = load_run(d).status
    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise UserError(f"--out {args.out}: exists and is not a folder")
    html = write_report(args.run_dirs, args.out)
    print(format_headline(read_headline(args.out, statuses)))
    print(f"report: {html}")
    return 0
