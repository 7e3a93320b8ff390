"""``cosim report RUN_DIR... [--out DIR]``: compare run folders in a pandas/HTML report.

A thin wrapper over :func:`cosim.report`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def configure(parser: argparse.ArgumentParser) -> None:
    from cosim.commands.compare import add_window_options  # noqa: PLC0415

    parser.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="run folders written by `cosim run`")
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="where metrics.csv, summary.md, report.html and figures/ go (default: report/ "
                        "next to the runs, in the folder that holds them)")
    add_window_options(parser)
    parser.add_argument("--no-robustness", action="store_true",
                        help="skip the robustness figures (the theta* design, a few seconds per design)")
    parser.add_argument("--no-figures", action="store_true", help="tables only, no figures")


def run(args: argparse.Namespace) -> int:
    from cosim.study.metrics import read_run_info  # noqa: PLC0415

    for d in args.run_dirs:   # bad folders before pandas and matplotlib are imported
        read_run_info(d)
    import cosim
    from cosim.commands.compare import say  # noqa: PLC0415
    from cosim.study.report import format_headline, load_run, read_headline  # noqa: PLC0415

    if args.out is None:
        args.out = str(cosim.api.default_report_dir(args.run_dirs))
    html = cosim.report(args.run_dirs, args.out, signal=args.signal, windows=args.windows,
                        robustness=not args.no_robustness, figures=not args.no_figures,
                        progress=say("report"))  # checks (and recovers) every folder before drawing anything
    statuses = {Path(d).name: load_run(d).status for d in args.run_dirs}
    print(format_headline(read_headline(args.out, statuses)))
    for line in (Path(args.out) / "summary.md").read_text().splitlines():
        if line.startswith("- warning: "):
            print(line[2:], file=sys.stderr)
    print(f"report: {html}")
    return 0
