"""``cosim sweep SWEEP [--workers N] [--scheduler ADDRESS] [--out DIR]``: a parameter study.

Runs every point of the sweep file (see ``cosim.study.sweep``), N at a time,
each scenario in its own process (forked from this one: no per-run start-up;
on a Dask cluster with ``--scheduler``), and writes ``results.parquet``,
``results.csv``, ``report.html`` and ``figures/`` into the output folder.
Re-running skips the runs already finished.  Exit 0 when every run finished
(runs that failed are listed, with their messages, in the table); 1 when some
did not (interrupted, or stale: an FMU was rebuilt under the sweep) or, with
``--strict``, when any run failed; 2 on a bad sweep file, among them a key
the base scenario has no component or parameter for (checked before any run
or folder is made, see ``cosim.study.sweep.check``).  ``--retry-failed``
runs the failed runs again (a failed run otherwise counts as finished).

A thin wrapper over :func:`cosim.sweep`.
"""

from __future__ import annotations

import argparse

from cosim.engine.errors import UserError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("sweep", help="sweep file (TOML): base scenario plus axes")
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="runs at a time on this machine, each in its own process (default: one per core)",
    )
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="address of a running Dask scheduler, e.g. tcp://10.0.0.5:8786 "
        "(the workers must share the output folder's file system)",
    )
    parser.add_argument(
        "--out", default=None, metavar="DIR", help="output folder (default: the sweep's output)"
    )
    parser.add_argument("--no-report", action="store_true", help="write the table only, no figures or HTML")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--retry-failed", action="store_true", help="run again the runs that failed before")
    parser.add_argument("--strict", action="store_true", help="exit 1 when any run failed")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    import cosim
    from cosim.study.sweep import load_sweep

    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers must be at least 1 (got {args.workers})")
    sweep = load_sweep(args.sweep)
    out = Path(args.out) if args.out else sweep.output
    table = cosim.sweep(
        sweep,
        out,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.no_progress,
        report=not args.no_report,
        retry_failed=args.retry_failed,
    )
    counts = table["status"].value_counts()
    n_ok, n_failed = int(counts.get("ok", 0)), int(counts.get("failed", 0))
    n_other = len(table) - n_ok - n_failed
    print(
        f"{sweep.name}: {len(table)} runs, {n_ok} ok, {n_failed} failed"
        + (f", {n_other} not finished (interrupted or stale: run the sweep again)" if n_other else "")
        + f"; ran {table.attrs.get('executed', 0)}, reused {table.attrs.get('reused', 0)}"
        + f"; table {out / 'results.parquet'}"
        + ("" if args.no_report else f", report {out / 'report.html'}")
    )
    for _, row in table[table["status"] != "ok"].iterrows():
        print(f"  run {row['run']} {row['status']}: {row['message']}")
    return 1 if n_other or (args.strict and n_failed) else 0
