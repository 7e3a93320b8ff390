"""``python -m cosim.fmus build [--force]``: compile all FMUs into fmus/_build/."""

from __future__ import annotations

import argparse
import sys
import time

from .build import build_all
from .package import BuildError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cosim.fmus", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="compile all FMUs (no-op when nothing changed)")
    b.add_argument("--force", action="store_true", help="rebuild even if up to date")
    b.add_argument("--jobs", type=int, default=2, help="parallel compiler processes (default 2)")
    b.add_argument("--quiet", action="store_true", help="name only the FMUs compiled, not those current")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()

    def say(path, compiled: bool) -> None:  # as each FMU is done: a first build takes a while
        if compiled or not args.quiet:
            print(f"{'built  ' if compiled else 'current'} {path}", flush=True)

    try:
        results = build_all(force=args.force, jobs=args.jobs, progress=say)
    except BuildError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    n = sum(c for _, c in results)
    print(f"{n} of {len(results)} FMUs compiled in {time.perf_counter() - t0:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
