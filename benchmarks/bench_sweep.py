"""Sweep speed-up: the same 8-run sweep on 1 and on 2 local Dask worker processes.

Target: >= 1.7 x faster with 2 workers (on a machine with 2 free cores).  The
runs are the 8 of scenarios/sweep_small.toml (Fig. 5 system, N x delta0 x
noise seed) made ``STOP`` = 40 s long, the paper's run (400,000 communication
steps), so the fixed cost of a study (starting the local cluster, each
worker's run server importing the simulation stack: ~5 s) has its realistic
share.  The two configurations are run interleaved, twice, and each one's
best wall time counts (the machine is shared; the load average is reported).
The two tables are also checked to be the same (wall times aside).

    python -m benchmarks.bench_sweep [--quick] [--stop 40]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from benchmarks import ROOT, Row, frame
from cosim.study.sweep import Sweep, run_sweep

#: Simulated seconds per run (x 1e4 communication steps); --quick uses QUICK_STOP.
STOP = 40.0
QUICK_STOP = 2.0
#: Interleaved repetitions (1 worker, 2 workers, 1 worker, ...); the best of each counts.
REPEATS = 2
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


def _fmt(values: list[float]) -> str:
    return "/".join(f"{v:.1f}" for v in values)


def _same(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    """Same table: exact but for wall times and the metrics' last bits (LAPACK fits, rtol 1e-9)."""
    keep = [c for c in a.columns if "wall_time" not in c]
    metrics = [c for c in keep if "@" in c]
    exact = [c for c in keep if c not in metrics]
    if list(a.columns) != list(b.columns) or not a[exact].equals(b[exact]):
        return False
    return bool(
        np.allclose(
            a[metrics].to_numpy(float), b[metrics].to_numpy(float), rtol=1e-9, atol=0.0, equal_nan=True
        )
    )


def main(quick: bool = False, stop: float | None = None, repeats: int = REPEATS) -> pd.DataFrame:
    """Time the 8-run sweep with 1 and 2 workers, interleaved, best of ``repeats``; return the rows.

    The machine is shared: each configuration's best (least disturbed) wall time counts, and the
    load average before and after is reported with the figures.
    """
    stop = stop if stop is not None else (QUICK_STOP if quick else STOP)
    repeats = 1 if quick else max(1, repeats)
    sweep = _sweep(stop)
    runs: dict[int, list[float]] = {1: [], 2: []}
    tables = {}
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        for rep in range(repeats):
            for workers in (1, 2):
                t0 = time.perf_counter()
                tables[workers] = run_sweep(
                    sweep, Path(tmp) / f"w{workers}_{rep}", workers=workers, progress=False, report=False
                )
                runs[workers].append(time.perf_counter() - t0)
    load1 = os.getloadavg()[0]
    walls = {w: min(v) for w, v in runs.items()}
    same = _same(tables[1], tables[2])
    ok = int((tables[2]["status"] == "ok").sum())
    ratio = walls[1] / walls[2]
    how = (
        f"8 runs x {stop:g} s simulated ({int(tables[2]['steps'].max())} steps), local cluster, "
        f"a process per run; best of {repeats} (all: 1 worker {_fmt(runs[1])}, 2 workers {_fmt(runs[2])} s); "
        f"load average {load0:.1f} -> {load1:.1f}; {ok}/8 ok; same table: {same}"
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
            how="inside the run process: run_scenario alone (metrics: metrics_wall_time)",
        ),
        Row(
            "sweep",
            "8 runs, 1 worker",
            "fixed cost",
            walls[1] - float(tables[1]["wall_time"].sum() + tables[1]["metrics_wall_time"].sum()),
            "s",
            how="study wall minus the runs' own (run + metrics): cluster start, run server imports, table",
        ),
    ]
    print(
        f"sweep speed-up with 2 workers: {ratio:.2f} x (target >= {TARGET}); "
        f"1 worker {walls[1]:.1f} s, 2 workers {walls[2]:.1f} s (best of {repeats}); same table: {same}; "
        f"load average {load0:.1f} -> {load1:.1f}"
    )
    return frame(rows)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"{QUICK_STOP} s runs")
    ap.add_argument("--stop", type=float, default=None, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=REPEATS, help="interleaved repetitions, best counts")
    a = ap.parse_args()
    print(main(a.quick, a.stop, a.repeats).to_string())
