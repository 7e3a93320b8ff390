"""``cosim paper [--out DIR] [--workers N]``: reproduce Section IV and write the report."""

from __future__ import annotations

import argparse


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="report", metavar="DIR",
                        help="runs go to DIR/runs/<name>/, the report to DIR (default: report)")
    parser.add_argument("--workers", type=int, default=2, metavar="N",
                        help="worker processes running scenarios in parallel (default: 2)")
    parser.add_argument("--no-thirdparty", action="store_true",
                        help="skip the worked example with the vendor plant FMU (thirdparty_plant)")


def run(args: argparse.Namespace) -> int:
    from cosim.study.paper import EXTRA_SCENARIOS, PAPER_SCENARIOS, run_paper  # noqa: PLC0415
    from cosim.study.report import format_headline, read_headline  # noqa: PLC0415

    names = PAPER_SCENARIOS + (() if args.no_thirdparty else EXTRA_SCENARIOS)
    runs, html = run_paper(args.out, workers=args.workers, names=names)
    print(format_headline(read_headline(args.out, {r.name: r.status for r in runs})))
    for r in runs:
        if r.status != "ok":
            print(f"{r.name}: {r.status}: {r.message}")
    print(f"report: {html}")
    return 0 if all(r.status == "ok" for r in runs) else 1
