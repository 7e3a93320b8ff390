"""The ``cosim`` console script: one sub-command per module in ``cosim.commands``.

Each command module exposes ``configure(parser)`` and ``run(args) -> int``.
Errors are turned into exit codes here, once: ``UserError`` -> 2,
``SimulationError`` -> 1, both as a short message without traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from cosim.engine.errors import SimulationError, UserError

#: sub-command -> (module, one-line help)
COMMANDS = {
    "run": ("cosim.commands.run", "run a scenario file"),
    "validate": ("cosim.commands.validate", "check a scenario file without running it"),
    "inspect": ("cosim.commands.inspect", "show an FMU's variables and capabilities"),
    "report": ("cosim.commands.report", "compare run folders in a pandas/HTML report"),
    "compare": ("cosim.commands.compare", "compare any runs: metrics table + differing parameters"),
    "plot": ("cosim.commands.plot", "overlay recorded signals of runs on one time axis"),
    "export": ("cosim.commands.export", "write a run's recorded signals as CSV"),
    "paper": ("cosim.commands.paper", "reproduce the paper's Section IV and write the report"),
    "sweep": ("cosim.commands.sweep", "run a parameter study on Dask"),
    "identify": ("cosim.commands.identify", "identify a nominal model G0 from a plant FMU"),
    "export-ssp": ("cosim.commands.export_ssp", "write a scenario's FMUs and connections as an SSP"),
    "examples": ("cosim.commands.examples", "copy the commented example scenarios into a folder"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cosim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_)
        mod = importlib.import_module(module)
        mod.configure(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except SimulationError as exc:
        print(f"simulation failed: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        # the reader went away (e.g. `cosim inspect X | head`): not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print("interrupted; results simulated so far are on disk", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
