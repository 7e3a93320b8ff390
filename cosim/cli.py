"""The ``cosim`` console script: one sub-command per module in ``cosim.commands``.

Each command module exposes ``configure(parser)`` and ``run(args) -> int``.
Errors are turned into exit codes here, once: ``UserError`` -> 2,
``SimulationError`` -> 1, both as a short message without traceback; an
``OSError`` naming a file (a read-only ``--out``) -> 2 as well.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys

from cosim.engine.errors import SimulationError, UserError, printable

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


#: what `cosim --help` says first, for people (the module docstring above is for developers)
DESCRIPTION = """\
Co-simulate FMUs (FMI 2.0/3.0, Co-Simulation and Model Exchange) with Python blocks such as the
adaptive jitter-suppression controller, and compare the runs in pandas reports."""

EPILOG = """\
examples:
  cosim paper --out report                          reproduce the paper's Section IV
  cosim validate scenarios/paper_fig5.toml          check a scenario without running it
  cosim run scenarios/paper_fig5.toml --set ctrl.N=30 --out runs/n30
  cosim compare runs/n30 runs/paper_fig5 --out cmp  metrics of both runs in one table (compare.csv)
  cosim plot runs/n30 runs/paper_fig5 --signals y,u --window 4:8
  cosim report runs/* --out report                  HTML report with figures
  cosim sweep scenarios/sweep_small.toml --workers 2
  cosim inspect BeamPlant19                         an FMU's variables and capabilities

exit codes: 0 ok, 1 a run failed (results so far on disk), 2 bad input, 130 interrupted.
`cosim COMMAND --help` describes each command."""


def _version() -> str:
    import cosim  # noqa: PLC0415

    return f"cosim {cosim.__version__}"


def plain_text(rst: str) -> str:
    """A docstring's reST as a terminal shows it: roles and double backquotes dropped."""
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"\1", rst)
    return re.sub(r"``([^`]+)``", r"\1", text)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The full parser; with ``only``, every command is listed but only that one is configured.

    Configuring a command imports its module; ``cosim run`` must not pay for the imports of
    ``cosim report`` (pandas) before it starts the run.
    """
    parser = argparse.ArgumentParser(prog="cosim", description=DESCRIPTION, epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=_version(), help="show the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    for name, (module, help_) in COMMANDS.items():
        if only is not None and name != only:
            sub.add_parser(name, help=help_)
            continue
        mod = importlib.import_module(module)
        # the command's description: its module docstring after the usage line
        doc = (mod.__doc__ or "").strip().split("\n", 1)
        detail = plain_text(doc[1].strip()) if len(doc) > 1 else ""
        p = sub.add_parser(name, help=help_, description=help_[0].upper() + help_[1:] + "."
                           + (f"\n\n{detail}" if detail else ""),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.configure(p)
        p.set_defaults(_run=mod.run)
    return parser


#: OpenBLAS's thread pool in the CLI process and its children: one thread (a user's own setting wins).
#: The CLI's linear algebra is small (metrics' least squares of a few thousand rows, ZOH of small
#: sections), and its parallelism is across runs: OpenBLAS's default pool of one thread per core
#: spins against the runs on a shared 2-core machine (a 5000 x 9 lstsq took 50 ms instead of 0.5 ms)
#: and is copied into every forked child.  Set before numpy is first imported, which is here.
SINGLE_THREADED = ("OPENBLAS_NUM_THREADS",)


def main(argv: list[str] | None = None) -> int:
    if "numpy" not in sys.modules:  # numpy reads them once, when it loads OpenBLAS
        for var in SINGLE_THREADED:
            os.environ.setdefault(var, "1")
    words = sys.argv[1:] if argv is None else argv
    first = next((w for w in words if not w.startswith("-")), None)
    parser = build_parser(first if first in COMMANDS else None)
    args = parser.parse_args(argv)
    if args.command is None:  # bare `cosim`: the help, not an error
        parser.print_help()
        return 0
    try:
        return int(args._run(args) or 0)
    except UserError as exc:
        print(f"error: {printable(str(exc), lines=True)}", file=sys.stderr)
        return 2
    except SimulationError as exc:  # may quote an FMU's text: escaped, it cannot drive the terminal
        print(f"simulation failed: {printable(str(exc), lines=True)}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        # the reader went away (e.g. `cosim inspect X | head`): not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:
        if exc.filename is None:  # not about a named file: a defect of ours, keep its traceback
            raise
        # a read-only or full destination, a path under a file, an unreadable input: bad input
        print(f"error: {printable(str(exc.filename))}: {exc.strerror}; give a destination you can write "
              "(e.g. another --out) and inputs you can read", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; results simulated so far are on disk", file=sys.stderr)
        return 130


def entry() -> None:
    """The ``cosim`` program (console script and ``python -m cosim.cli``): :func:`main`, then leave.

    Tearing the interpreter down (every module of numpy, pyarrow, scipy and fmpy, their
    allocators and thread pools) costs 0.1-0.5 s after the command's work is done, on every
    command: measured as the end of a paced ``cosim run`` (issue 28).  Nothing of ours needs it:
    every file is written and closed inside the command.  So the program waits for its other
    non-daemon threads, runs the exit hooks (``atexit``: logging, temporary folders, weakref
    finalizers), flushes its output and ends with ``os._exit``.
    """
    code = main()
    import atexit  # noqa: PLC0415
    import threading  # noqa: PLC0415

    for t in threading.enumerate():
        if t is not threading.current_thread() and not t.daemon:
            t.join()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # e.g. the reader went away (`cosim inspect X | head`)
            pass
    os._exit(code)


if __name__ == "__main__":
    entry()
