"""``cosim validate SCENARIO``: every check of a run (files, variables, graph, step size), no run.

A thin wrapper over :func:`cosim.validate`.  For an SSP (``cosim validate vendor.ssp``, or a
scenario's ``[system] ssp``) its SSD, SSV and SSM files are also checked against the standard's
schemas (``cosim.engine.ssp.schema``): each violation is printed with its file and line, as a
warning when the system still runs, as an error when it cannot.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def configure(parser: argparse.ArgumentParser) -> None:
    from cosim.commands.run import add_set_option

    parser.add_argument("scenario", help="scenario TOML file, .ssp file or unpacked SSP folder")
    add_set_option(parser, "change a parameter before validating (as for cosim run)")


def run(args: argparse.Namespace) -> int:
    import cosim
    from cosim.commands.run import apply_sets
    from cosim.engine.errors import UserError

    found = schema_violations(Path(args.scenario))
    try:
        scenario = cosim.load_scenario(args.scenario)
        scenario = apply_sets(scenario, args.sets)
        from cosim.engine.process.isolate import validate_isolated  # noqa: PLC0415

        # FMUs and blocks are loaded in a child process only: a crash or hang there is reported, not suffered
        summary = validate_isolated(scenario)
    except UserError:
        for v in found:  # the schema says why, where the import's own message may not
            print(f"error: {v}", file=sys.stderr)
        raise
    for v in found:
        print(f"warning: {v} (read leniently: the system runs)", file=sys.stderr)
    order = ", ".join(summary["order"])  # the ports a step reads
    run = scenario.run
    n = round((run["stop"] - run["start"]) / run["step"])
    print(
        f"ok: {scenario.source}: {summary['components']} components, {summary['connections']} connections, "
        f"{n} steps of {run['step']:g} s; evaluation order: {order}"
    )
    return 0


def schema_violations(path: Path) -> list[str]:
    """The SSP schema violations of ``path`` (an SSP, or a TOML whose ``[system]`` imports one)."""
    from cosim.engine.errors import UserError
    from cosim.engine.ssp import is_ssp
    from cosim.engine.ssp.schema import check_package

    ssp, extra = (path, []) if is_ssp(path) else _system_of(path)
    if ssp is None:
        return []
    try:
        return check_package(ssp, extra)
    except UserError:  # unreadable or unsafe: the import reports it with its own message
        return []


def _system_of(path: Path) -> tuple[Path | None, list[Path]]:
    """A TOML scenario's ``[system] ssp`` and ``ssv`` files, resolved as the import resolves them."""
    from cosim.engine.errors import UserError
    from cosim.engine.model.scenario import read_toml

    try:
        data = read_toml(path, "scenario file")
    except UserError:
        return None, []  # the scenario loader reports it (a deep nesting included: no RecursionError here)
    sysd = data.get("system")
    if not isinstance(sysd, dict) or not isinstance(sysd.get("ssp"), str):
        return None, []

    def resolve(p: str) -> Path:
        q = Path(p)
        return q if q.is_absolute() else path.resolve().parent / q

    extra = [resolve(s) for s in sysd.get("ssv", []) if isinstance(s, str)]
    return resolve(sysd["ssp"]), extra
