"""``cosim run SCENARIO [--out DIR] [--set component.name=value ...]``: run one scenario.

A thin wrapper over :func:`cosim.simulate` (isolated): the simulation runs in a child process:
an FMU that crashes the process (a segfault in native code) ends the run with
exit code 1 and a message saying which component and when; what was
simulated up to then is in the run folder (status ``"crashed"``).
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from typing import Any

from cosim.engine.errors import UserError


def add_set_option(parser: argparse.ArgumentParser, help_: str) -> None:
    """The ``--set COMP.NAME=VALUE`` option shared by ``cosim run`` and ``cosim validate``."""
    parser.add_argument(
        "--set", dest="sets", action="append", default=[], metavar="COMP.NAME=VALUE", help=help_
    )


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario TOML file")
    parser.add_argument("--out", help="run folder (default: the scenario's [run] output)")
    add_set_option(parser, "change a parameter (TOML value syntax; repeatable), e.g. --set ctrl.N=30")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def parse_value(text: str) -> Any:
    """A --set value in TOML syntax (1e-4, true, [1, 2], "x"); bare words are strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_sets(scenario, sets: list[str]) -> None:
    for item in sets:
        key, eq, value = item.partition("=")
        if not eq:
            raise UserError(f"--set {item!r}: expected component.name=value.")
        scenario.set(key.strip(), parse_value(value.strip()))


def run(args: argparse.Namespace) -> int:
    import cosim

    scenario = cosim.load_scenario(args.scenario)
    apply_sets(scenario, args.sets)
    res = cosim.simulate(scenario, out_dir=args.out, isolated=True, progress=not args.no_progress)
    per = res.wall_time / res.steps * 1e6 if res.steps else float("nan")
    line = (
        f"{res.status}: {scenario.name}, {res.steps} steps in {res.wall_time:.2f} s ({per:.1f} us/step) "
        f"-> {res.out_dir}"
    )
    if res.status == "ok":
        print(line)
        return 0
    if res.status == "crashed" and sys.stderr.isatty():  # the dead child's progress bar is still on the line
        sys.stderr.write("\r\x1b[K")
    print(line, file=sys.stderr)
    if res.status == "crashed":
        print(f"simulation crashed: {res.message}", file=sys.stderr)
        return 1
    print(f"simulation {res.status}: {res.message}", file=sys.stderr)
    return 130 if res.status == "interrupted" else 1
