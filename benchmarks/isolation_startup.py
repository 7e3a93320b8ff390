"""Start-up cost of one isolated run: a spawned child vs a child forked by a warm fork server.

Five runs of a 0.05 s open loop (500 steps) each way, one after the other, in one process;
prints the median wall time per run and the ratio.  Run: .venv/bin/python benchmarks/isolation_startup.py
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from faults import open_loop  # noqa: E402

from cosim.engine.model.scenario import Scenario  # noqa: E402
from cosim.engine.process.isolate import run_isolated  # noqa: E402
from cosim.study.sweep.execute import PRELOAD  # noqa: E402


def main() -> None:
    sc = Scenario.from_dict(open_loop(0.05))
    out = Path(tempfile.mkdtemp(prefix="isolation_bench_"))
    run_isolated(sc, out / "warm", mode="fork", preload=PRELOAD)  # the server's imports, once
    times: dict[str, list[float]] = {"spawn": [], "fork": []}
    for i in range(5):
        for mode in ("spawn", "fork"):
            t = time.perf_counter()
            res = run_isolated(sc, out / f"{mode}{i}", mode=mode, preload=PRELOAD)
            assert res.status == "ok", res.message
            times[mode].append(time.perf_counter() - t)
    s, f = statistics.median(times["spawn"]), statistics.median(times["fork"])
    print(f"spawn {s:.2f} s/run, fork {f:.2f} s/run (median of 5), spawn/fork = {s / f:.1f}")


if __name__ == "__main__":
    main()
