"""A/B of the Real-only hot loop against another checkout, side by side in one run.

``python benchmarks/bench_ab.py BASELINE [--rounds 2] [--stop 20]`` runs ``scenarios/paper_fig5.toml``
(``[run] stop`` cut to ``--stop`` s) with the native and the Python engine, alternately from
BASELINE (another checkout of this repository, e.g. a ``git worktree`` at an older commit, with its
FMUs built) and from this one, each in a fresh process on ``PYTHONPATH``, and prints the best
``loop_time`` of run.json (the compiled loop only: no loading, compiling or Parquet conversion) and
the ratio this/baseline.  Alternating the two trees spreads a shared machine's load over both.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd

HERE = Path(__file__).resolve().parents[1]

#: one measurement in the tree on PYTHONPATH: the best loop time of ``repeats`` runs
_MEASURE = """
import json, sys, tempfile, pathlib
from cosim.engine.run import run_scenario
try:
    from cosim.engine.model.scenario import load_scenario
except ImportError:  # a baseline from before the engine's rooms (issue 21)
    from cosim.engine.scenario import load_scenario
engine, stop, repeats = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
best = float("inf")
for _ in range(repeats):
    sc = load_scenario("scenarios/paper_fig5.toml")
    out = pathlib.Path(tempfile.mkdtemp()) / "r"
    sc = sc.set("run.engine", engine).set("run.stop", stop).set("run.output", str(out))
    run_scenario(sc)
    best = min(best, json.loads((out / "run.json").read_text())["loop_time"])
print(best)
"""


def loop_time(tree: Path, engine: str, stop: float, repeats: int) -> float:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    r = subprocess.run([sys.executable, "-c", _MEASURE, engine, str(stop), str(repeats)], cwd=tree, env=env,
                       capture_output=True, text=True, check=True)
    return float(r.stdout.split()[-1])


def main() -> pd.DataFrame:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("baseline", type=Path)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--stop", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    rows = []
    for engine in ("native", "python"):
        for k in range(a.rounds):
            before = loop_time(a.baseline.resolve(), engine, a.stop, a.repeats)
            after = loop_time(HERE, engine, a.stop, a.repeats)
            rows.append({"engine": engine, "round": k + 1, "baseline s": before, "this s": after,
                         "this / baseline": after / before})
    df = pd.DataFrame(rows)
    print(df.to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    print(json.dumps(df.groupby("engine")["this / baseline"].mean().round(3).to_dict()))
    return df


if __name__ == "__main__":
    main()
