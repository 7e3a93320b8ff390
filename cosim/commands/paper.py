"""``cosim paper [--out DIR] [--workers N]``: reproduce Section IV and write the report.

A thin wrapper over :func:`cosim.paper`.
"""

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
    import cosim
    from cosim.commands.compare import say  # noqa: PLC0415

    runs, html = cosim.paper(args.out, workers=args.workers, thirdparty=not args.no_thirdparty,
                             progress=say("paper"))
    # the report's tables (pandas) after the runs: the simulations start without waiting for them
    from cosim.study.report import format_headline, read_headline  # noqa: PLC0415
    print(format_headline(read_headline(args.out, {r.name: r.status for r in runs})))
    for r in runs:
        if r.status != "ok":
            print(f"{r.name}: {r.status}: {r.message}")
    print(f"report: {html}")
    return 0 if all(r.status == "ok" for r in runs) else 1
