"""Start-up cost of one isolated run, by isolation mode (the choice in ARCHITECTURE.md, issue 22).

``spawn``: a fresh ``python -m cosim.engine.process.child`` per run (interpreter start + imports);
``fork``: a child forked by a fork server (spawned once, imports once); ``direct``: a child forked
from this process itself, which has imported the engine (the default of ``cosim run`` and
``cosim validate``).  Five runs of a 0.05 s open loop (500 steps) each way, interleaved, in one
process; prints the median wall time per run and the ratios to ``direct``.

    .venv/bin/python benchmarks/isolation_startup.py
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

MODES = ("spawn", "fork", "direct")


def main() -> None:
    sc = Scenario.from_dict(open_loop(0.05))
    out = Path(tempfile.mkdtemp(prefix="isolation_bench_"))
    for mode in MODES:  # the server's and this process's imports, once, outside the measurement
        run_isolated(sc, out / f"warm_{mode}", mode=mode, preload=PRELOAD)
    times: dict[str, list[float]] = {m: [] for m in MODES}
    for i in range(5):
        for mode in MODES:
            t = time.perf_counter()
            res = run_isolated(sc, out / f"{mode}{i}", mode=mode, preload=PRELOAD)
            assert res.status == "ok", res.message
            times[mode].append(time.perf_counter() - t)
    med = {m: statistics.median(v) for m, v in times.items()}
    print(", ".join(f"{m} {med[m]:.3f} s/run" for m in MODES) + " (median of 5); "
          + ", ".join(f"{m}/direct = {med[m] / med['direct']:.1f}" for m in MODES if m != "direct"))


if __name__ == "__main__":
    main()
