"""Instant feedback (issue 22): what a user waits for around the loop, against fmpy, side by side.

One process run measures, interleaved ``REPEATS`` times (median counts; the machine is shared):

- ``cosim run scenarios/paper_fig5.toml --set run.stop=1`` (10,000 steps, in its isolated child)
  against ``fmpy simulate BeamPlant19.fmu --stop-time 1 --output-interval 1e-4`` (the same step):
  target <= 2x fmpy's wall time;
- ``cosim validate scenarios/paper_fig5.toml``: <= 2.5x fmpy;
- the time to the error message (exit 2) of a scenario with a misspelt ``[run]`` key: <= 1x fmpy;
- ``cosim sweep scenarios/sweep_small.toml --workers 2`` (8 runs) against the sum of its runs' own
  ``loop_time`` (run.json) plus one start (the fixed cost of the ``cosim run`` above: its wall time
  less its loop time): target <= 3x that.

Every command is a fresh process, as a user types it; wall and CPU time (of the process and its
children) are both reported, since on a loaded machine wall time includes waiting for a core.
The commands run with Python's bytecode cache on, as in a user's shell: a first untimed run writes
the checkout's ``__pycache__`` (installed packages have theirs); an environment with
``PYTHONDONTWRITEBYTECODE`` set would otherwise recompile every module of ours on every start.

    python -m benchmarks.bench_startup [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks import ROOT, Row, frame

BIN = Path(sys.executable).parent
REPEATS = 3
SCENARIO = ROOT / "scenarios" / "paper_fig5.toml"
SWEEP = ROOT / "scenarios" / "sweep_small.toml"
TARGETS = {"run": 2.0, "validate": 2.5, "bad key": 1.0}
SWEEP_TARGET = 3.0


def _tool(name: str) -> str:
    path = BIN / name
    return str(path) if path.exists() else name


#: a user's environment: bytecode cached
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def timed(cmd: list[str], expect: int = 0, cwd: Path = ROOT) -> tuple[float, float, str]:
    """(wall s, CPU s of the process and its children, stdout) of one command."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(cmd, cwd=cwd, env=ENV, capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode != expect:
        raise RuntimeError(f"{' '.join(cmd)}: exit {res.returncode}, expected {expect}: {res.stderr[-800:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, res.stdout + res.stderr


def _loop_times(folder: Path) -> list[float]:
    out = []
    for doc in folder.rglob("run.json"):
        try:
            out.append(float(json.loads(doc.read_text())["loop_time"]))
        except (OSError, ValueError, KeyError):
            pass
    return out


def main(quick: bool = False) -> list[Row]:
    repeats = 1 if quick else REPEATS
    cosim, fmpy = _tool("cosim"), _tool("fmpy")
    sys.path.insert(0, str(ROOT))
    from cosim.fmus import fmu_path  # noqa: PLC0415 - the FMU fmpy simulates: ours, built

    plant = str(fmu_path("BeamPlant19"))
    tmp = Path(tempfile.mkdtemp(prefix="bench_startup_"))
    bad = SCENARIO.parent / f".bench_typo_{os.getpid()}.toml"
    bad.write_text(SCENARIO.read_text().replace("stop = ", "stpo = ", 1))
    cases = {
        "fmpy": ([fmpy, "simulate", plant, "--stop-time", "1", "--output-interval", "1e-4",
                  "--output-file", str(tmp / "fmpy.csv")], 0),
        "run": ([cosim, "run", str(SCENARIO), "--set", "run.stop=1", "--out", str(tmp / "run"),
                 "--no-progress"], 0),
        "validate": ([cosim, "validate", str(SCENARIO)], 0),
        "bad key": ([cosim, "run", str(bad), "--out", str(tmp / "bad")], 2),
    }
    wall: dict[str, list[float]] = {k: [] for k in cases}
    cpu: dict[str, list[float]] = {k: [] for k in cases}
    loop: list[float] = []
    sweep_wall: list[float] = []
    sweep_cpu: list[float] = []
    sweep_loops: list[float] = []
    try:
        timed(cases["run"][0])  # builds and caches (C law, loop, bytecode) outside the measurement
        timed(cases["validate"][0])
        timed([cosim, "sweep", str(SWEEP), "--workers", "2", "--out", str(tmp / "sweep_warm"),
               "--no-progress"])
        for i in range(repeats):
            for name, (cmd, rc) in cases.items():
                w, c, _ = timed(cmd, rc)
                wall[name].append(w)
                cpu[name].append(c)
            loop.append(float(json.loads((tmp / "run" / "run.json").read_text())["loop_time"]))
            out = tmp / f"sweep{i}"
            w, c, _ = timed([cosim, "sweep", str(SWEEP), "--workers", "2", "--out", str(out),
                             "--no-progress"])
            sweep_wall.append(w)
            sweep_cpu.append(c)
            sweep_loops.append(sum(_loop_times(out)))
    finally:
        bad.unlink(missing_ok=True)
    med = {k: statistics.median(v) for k, v in wall.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu.items()}
    ref = med["fmpy"]
    load = os.getloadavg()[0]
    rows = [Row("startup", "fmpy simulate BeamPlant19, 1 s at 1e-4", "wall", ref, "s",
                how=f"median of {repeats}; CPU {med_cpu['fmpy']:.2f} s; load {load:.1f}")]
    for name, target in TARGETS.items():
        r = med[name] / ref
        rows.append(Row("startup", " ".join(Path(a).name if a.startswith("/") else a
                                            for a in cases[name][0][:3]), "wall", med[name], "s",
                        ratio=r, ratio_to="fmpy wall", target=f"<= {target:g}x", met=r <= target,
                        how=f"median of {repeats} ({'/'.join(f'{x:.2f}' for x in wall[name])}); "
                            f"CPU {med_cpu[name]:.2f} s = {med_cpu[name] / med_cpu['fmpy']:.2f}x fmpy's"))
    start = max(0.0, med["run"] - statistics.median(loop))
    sw = statistics.median(sweep_wall)
    budget = statistics.median(sweep_loops) + start
    rows.append(Row("startup", "cosim sweep sweep_small --workers 2 (8 runs)", "wall", sw, "s",
                    ratio=sw / budget, ratio_to="sum of loop_time + one start",
                    target=f"<= {SWEEP_TARGET:g}x", met=sw / budget <= SWEEP_TARGET,
                    how=f"median of {repeats}; sum of loop_time {statistics.median(sweep_loops):.2f} s, "
                        f"one start {start:.2f} s (cosim run wall - its loop time); CPU "
                        f"{statistics.median(sweep_cpu):.2f} s (all processes)"))
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="one repetition instead of three")
    args = parser.parse_args()
    print(frame(main(quick=args.quick)).to_string(index=False))
