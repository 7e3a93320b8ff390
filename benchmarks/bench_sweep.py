"""Sweep speed-up: the same 8-run sweep on 1 and on 2 local Dask worker processes.

Target: >= 1.7 x faster with 2 workers (on a machine with 2 free cores).  The
runs are the 8 of scenarios/sweep_small.toml (Fig. 5 system, N x delta0 x
noise seed) made ``STOP`` = 40 s long, the paper's run (400,000 communication
steps), so the fixed cost of a study (starting the local cluster, each
worker's run server importing the simulation stack: ~5 s) has its realistic
share.  The two tables are also checked to be identical (wall times aside).

    python -m benchmarks.bench_sweep [--quick] [--stop 40]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pandas as pd

from benchmarks import ROOT, Row, frame
from cosim.sweep import Sweep, run_sweep

#: Simulated seconds per run (x 1e4 communication steps); --quick uses QUICK_STOP.
STOP = 40.0
QUICK_STOP = 2.0
TARGET = 1.7


def _sweep(stop: float) -> Sweep:
    d = {
        "base": "paper_fig5.toml",
        "name": "bench_sweep",
        "fixed": {"run.stop": stop, "ctrl.t_on": 0.1},
        "grid": {"ctrl.N": [10, 20], "ctrl.delta0": [0.01, 0.1]},
        "seeds": {"key": "dist.seed", "values": [1, 2]},
    }
    return Sweep.from_dict(d, source="bench_sweep", root=ROOT / "scenarios")


def main(quick: bool = False, stop: float | None = None) -> pd.DataFrame:
    """Time the 8-run sweep with 1 and 2 workers; print the speed-up; return the rows."""
    stop = stop if stop is not None else (QUICK_STOP if quick else STOP)
    sweep = _sweep(stop)
    walls, tables = {}, {}
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        for workers in (1, 2):
            t0 = time.perf_counter()
            tables[workers] = run_sweep(
                sweep, Path(tmp) / f"w{workers}", workers=workers, progress=False, report=False
            )
            walls[workers] = time.perf_counter() - t0
    keep = [c for c in tables[1].columns if "wall_time" not in c]
    same = tables[1][keep].equals(tables[2][keep])
    ok = int((tables[2]["status"] == "ok").sum())
    ratio = walls[1] / walls[2]
    how = (
        f"8 runs x {stop:g} s simulated ({int(tables[2]['steps'].max())} steps), local cluster, "
        f"fresh process per run; {ok}/8 ok; tables identical: {same}"
    )
    rows = [
        Row("sweep", "8 runs, 1 worker", "wall", walls[1], "s", how=how),
        Row(
            "sweep",
            "8 runs, 2 workers",
            "wall",
            walls[2],
            "s",
            ratio=ratio,
            ratio_to="1 worker",
            target=f"speed-up >= {TARGET}",
            met=bool(ratio >= TARGET and same and ok == 8),
            how=how,
        ),
        Row(
            "sweep",
            "8 runs, 1 worker",
            "mean run wall",
            float(tables[1]["wall_time"].mean()),
            "s",
            how="inside the run process: run_scenario + metrics",
        ),
        Row(
            "sweep",
            "8 runs, 1 worker",
            "fixed cost",
            walls[1] - float(tables[1]["wall_time"].sum()),
            "s",
            how="study wall minus the runs' own wall: cluster start, run server imports, table",
        ),
    ]
    print(
        f"sweep speed-up with 2 workers: {ratio:.2f} x (target >= {TARGET}); "
        f"1 worker {walls[1]:.1f} s, 2 workers {walls[2]:.1f} s; tables identical: {same}"
    )
    return frame(rows)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"{QUICK_STOP} s runs")
    ap.add_argument("--stop", type=float, default=None, help="simulated seconds per run")
    a = ap.parse_args()
    print(main(a.quick, a.stop).to_string())
