"""``cosim export-ssp SCENARIO OUT.ssp``: write a scenario's FMUs, connections and parameters as an SSP.

Blocks without an FMU form (a Python controller, a Delay) are left out, and
the command says which, with the connections, records and events that
touched them.  See ``cosim.engine.ssp.write`` for what goes where.
"""

from __future__ import annotations

import argparse
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    from cosim.commands.run import add_set_option

    parser.add_argument("scenario", help="scenario TOML file (or an .ssp to re-export)")
    parser.add_argument("out", help="the .ssp file to write")
    add_set_option(parser, "change a parameter before exporting (as for cosim run)")


def run(args: argparse.Namespace) -> int:
    from cosim.commands.run import apply_sets
    from cosim.engine.model.scenario import load_scenario
    from cosim.engine.ssp.write import export_ssp

    scenario = load_scenario(args.scenario)
    scenario = apply_sets(scenario, args.sets)
    rep = export_ssp(scenario, args.out)
    print(
        f"wrote {rep.path}: {len(rep.components)} FMU components ({', '.join(rep.components)}), "
        f"{rep.connections} connections, {rep.parameters} parameters"
    )
    if rep.left_out:
        print(
            "left out (no FMU form): " + "; ".join(f"{n} ({why})" for n, why in rep.left_out.items()),
            file=sys.stderr,
        )
        for d in rep.dropped:
            print(f"  dropped {d}", file=sys.stderr)
    return 0
