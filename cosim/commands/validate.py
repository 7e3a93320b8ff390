"""``cosim validate SCENARIO``: every check of a run (files, variables, graph, step size), no run.

A thin wrapper over :func:`cosim.validate`.
"""

from __future__ import annotations

import argparse


def configure(parser: argparse.ArgumentParser) -> None:
    from cosim.commands.run import add_set_option

    parser.add_argument("scenario", help="scenario TOML file")
    add_set_option(parser, "change a parameter before validating (as for cosim run)")


def run(args: argparse.Namespace) -> int:
    import cosim
    from cosim.commands.run import apply_sets

    scenario = cosim.load_scenario(args.scenario)
    scenario = apply_sets(scenario, args.sets)
    from cosim.engine.process.isolate import validate_isolated  # noqa: PLC0415

    # FMUs and blocks are loaded in a child process only: a crash or hang there is reported, not suffered
    summary = validate_isolated(scenario)
    order = ", ".join(summary["order"])  # the ports a step reads
    run = scenario.run
    n = round((run["stop"] - run["start"]) / run["step"])
    print(
        f"ok: {scenario.source}: {summary['components']} components, {summary['connections']} connections, "
        f"{n} steps of {run['step']:g} s; evaluation order: {order}"
    )
    return 0
