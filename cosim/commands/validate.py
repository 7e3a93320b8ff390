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
    apply_sets(scenario, args.sets)
    system = cosim.validate(scenario)
    order = ", ".join(f"{c}.{p}" for c, p in system.read_order())  # the ports a step reads
    run = scenario.run
    n = round((run["stop"] - run["start"]) / run["step"])
    print(
        f"ok: {scenario.source}: {len(system.components)} components, {len(system.connections)} connections, "
        f"{n} steps of {run['step']:g} s; evaluation order: {order}"
    )
    return 0
