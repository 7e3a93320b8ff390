"""``cosim compare RUN... [--signal NAME] [--window A:B ...] [--out DIR]``: compare any runs in one table.

Writes ``compare.csv`` (tidy: one row per run, window, metric and frequency, with a column per
scenario parameter that differs between the runs), ``compare.md`` and ``overlay.png``; the same
table as ``cosim.compare(...)`` in Python.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cosim.engine.errors import UserError


def add_window_options(parser: argparse.ArgumentParser) -> None:
    """``--signal`` and ``--window`` as compare and report take them."""
    parser.add_argument("--signal", metavar="NAME",
                        help="recorded output to measure (default: the scenario's [report] signal, "
                        'else "y")')
    parser.add_argument("--window", dest="windows", action="append", metavar="A:B",
                        help="a time window in seconds (repeatable); default: the scenario's [report] "
                        "windows, else derived from its events; clipped to each run")


def say(command: str):
    """A progress printer for long commands: one line per step on stderr."""
    return lambda text: print(f"cosim {command}: {text}", file=sys.stderr, flush=True)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN", help="run folders written by `cosim run`")
    add_window_options(parser)
    parser.add_argument("--reference", metavar="NAME",
                        help='the disturbance the attenuation is measured against (default "d")')
    parser.add_argument("--out", default="compare", metavar="DIR",
                        help="where compare.csv, compare.md and overlay.png go (default: compare)")
    parser.add_argument("--robustness", action="store_true",
                        help="add the robustness figures where they apply (a convex design per run)")
    parser.add_argument("--no-figures", action="store_true", help="tables only, no overlay.png")


def run(args: argparse.Namespace) -> int:
    from cosim.study.metrics import read_run_info  # noqa: PLC0415

    for r in args.runs:   # bad folders before pandas and matplotlib are imported
        read_run_info(r)
    from cosim.study.compare import write_compare  # noqa: PLC0415

    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise UserError(f"--out {args.out}: exists and is not a folder")
    df, files = write_compare(args.runs, args.out, signal=args.signal, windows=args.windows,
                              reference=args.reference, figures=not args.no_figures,
                              robustness=args.robustness, progress=say("compare"))
    for w in df.attrs["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    keys = df.attrs["parameters"]
    n_runs = df["run"].nunique() if not df.empty else 0
    if not n_runs:  # every window outside every run: nothing was compared, which is not a success
        raise UserError(
            f"nothing to compare: no window {', '.join(map(str, args.windows or [])) or '(default)'} "
            "holds samples of these runs; choose windows inside the runs' [start, stop] (--window A:B)."
        )
    print(f"{n_runs} runs, {len(df)} rows" + (f"; parameters that differ: {', '.join(keys)}" if keys else "")
          + "; " + ", ".join(str(p) for p in files.values()))
    return 0
