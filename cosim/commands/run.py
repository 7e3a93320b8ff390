"""``cosim run SCENARIO [--out DIR] [--set comp.name=value ...] [--realtime [FACTOR]]``: run one scenario.

A thin wrapper over :func:`cosim.simulate` (isolated): the simulation runs in a child process:
an FMU that crashes the process (a segfault in native code) ends the run with
exit code 1 and a message saying which component and when; what was
simulated up to then is in the run folder (status ``"crashed"``).
"""

from __future__ import annotations

import argparse
import math
import sys
import tomllib
from typing import Any

from cosim.engine.errors import UserError, printable


def add_set_option(parser: argparse.ArgumentParser, help_: str) -> None:
    """The ``--set COMP.NAME=VALUE`` option shared by ``cosim run`` and ``cosim validate``."""
    parser.add_argument(
        "--set", dest="sets", action="append", default=[], metavar="COMP.NAME=VALUE", help=help_
    )


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="a scenario: a TOML file, an .ssp, or an unpacked SSP folder")
    parser.add_argument("--out", help="run folder (default: the scenario's [run] output; relative to the "
                        "current folder)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace a run of another scenario in the folder (refused by default)")
    add_set_option(parser, "change a parameter (TOML value syntax; repeatable), e.g. --set ctrl.N=30")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--realtime",
        type=float,
        nargs="?",
        const=1.0,
        default=None,
        metavar="FACTOR",
        help="pace the run: simulated time at FACTOR x wall time (default 1.0; sets [run] realtime)",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help="stop a run that takes longer (status 'timed out', exit 1, rows kept); default [run] timeout",
    )


def parse_value(text: str) -> Any:
    """A --set value in TOML syntax (1e-4, true, [1, 2], "x"); bare words are strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_sets(scenario, sets: list[str]):
    """The scenario with every ``--set comp.name=value`` applied (``Scenario.set`` checks each)."""
    for item in sets:
        key, eq, value = item.partition("=")
        if not eq:
            raise UserError(f"--set {item!r}: expected component.name=value.")
        scenario = scenario.set(key.strip(), parse_value(value.strip()))
    return scenario


def summary_line(scenario, res) -> str:
    """One line: status, steps, simulated time, wall time of the command and of the loop, real-time
    factor, the loop's cost per step (no imports, FMU loading or plan compiling in it) and, when the
    run recorded the output y (or its ``[report] signal``), RMS(y) over the last window."""
    import json  # noqa: PLC0415
    import time  # noqa: PLC0415

    from cosim.commands import STARTED  # noqa: PLC0415

    total = time.perf_counter() - STARTED
    try:
        doc = json.loads((res.out_dir / "run.json").read_text())
        loop = float(doc.get("loop_time", res.wall_time))
    except (OSError, ValueError):
        doc, loop = {}, res.wall_time
    simulated = res.steps * scenario.run["step"]
    per = loop / res.steps * 1e6 if res.steps else float("nan")
    rtf = simulated / total if total > 0 else float("nan")
    text = (f"{res.status}: {scenario.name}, {res.steps} steps ({simulated:.4g} s simulated) in "
            f"{total:.2f} s (loop {loop:.2f} s, {per:.2f} us/step, real-time factor {rtf:.3g})")
    timing = doc.get("timing")
    if timing and "lateness_us" in timing:   # a paced run ([run] realtime): its timing, not the loop's cost
        late = timing["lateness_us"]
        text += (f"; paced at {timing['realtime']:g}x: achieved {timing.get('achieved_factor') or 0:.4g}x, "
                 f"lateness p50 {late['p50']:.3g} / p99 {late['p99']:.3g} / max {late['max']:.3g} us, "
                 f"{timing['overruns']} overruns ({timing['overrun_policy']})")
    try:
        from cosim.study.metrics import last_window_rms  # noqa: PLC0415 - pyarrow, no pandas

        last = last_window_rms(res.out_dir)
        if last is not None:
            alias, name, a, b, value = last
            text += f"; RMS({alias}) {value:.4g} over {name} [{a:g}, {b:g}) s"
    except Exception:  # noqa: BLE001 - the summary must never hide the run's own outcome
        pass
    return text + f" -> {res.out_dir}"


def run(args: argparse.Namespace) -> int:
    import cosim

    scenario = cosim.load_scenario(args.scenario)
    scenario = apply_sets(scenario, args.sets)
    if args.realtime is not None:
        if not (args.realtime > 0 and math.isfinite(args.realtime)):
            raise UserError(f"--realtime {args.realtime}: must be a positive factor (1.0: wall-clock speed).")
        scenario = scenario.set("run.realtime", args.realtime)
    if args.timeout is not None and not (args.timeout > 0 and math.isfinite(args.timeout)):
        raise UserError(f"--timeout {args.timeout}: must be a positive number of seconds.")
    res = cosim.simulate(
        scenario, out_dir=args.out, isolated=True, progress=not args.no_progress, timeout=args.timeout,
        overwrite=args.overwrite,
    )
    line = summary_line(scenario, res)
    message = printable(res.message, lines=True)  # it may quote an FMU's text
    if res.status in ("ok", "terminated"):  # terminated: the model ended the run (terminateSimulation)
        print(line)
        if res.status == "terminated":
            print(f"simulation terminated by the model: {message}")
        return 0
    if res.status == "crashed" and sys.stderr.isatty():  # the dead child's progress bar is still on the line
        sys.stderr.write("\r\x1b[K")
    print(line, file=sys.stderr)
    if res.status == "crashed":
        print(f"simulation crashed: {message}", file=sys.stderr)
        return 1
    if res.status == "timed out":
        print(f"simulation timed out: {message}", file=sys.stderr)
        return 1
    print(f"simulation {res.status}: {message}", file=sys.stderr)
    return 130 if res.status == "interrupted" else 1
