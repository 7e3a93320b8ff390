"""``cosim report RUN_DIR... [--out DIR]``: compare run folders in a pandas/HTML report.

A thin wrapper over :func:`cosim.report`.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="run folders written by `cosim run`")
    parser.add_argument("--out", default="report", metavar="DIR",
                        help="where metrics.csv, summary.md, report.html and figures/ go (default: report)")


def run(args: argparse.Namespace) -> int:
    import cosim
    from cosim.study.report import format_headline, load_run, read_headline  # noqa: PLC0415

    html = cosim.report(args.run_dirs, args.out)  # checks every folder before drawing anything
    statuses = {Path(d).name: load_run(d).status for d in args.run_dirs}
    print(format_headline(read_headline(args.out, statuses)))
    print(f"report: {html}")
    return 0
