"""Real-time pacing at 10 kHz: lateness percentiles of paper_fig5 paced at 1x (``[run] realtime``).

``python -m benchmarks.bench_realtime [--stop 5] [--quick]`` runs ``scenarios/paper_fig5.toml`` (h = 1e-4 s:
10 kHz) for ``--stop`` simulated seconds, paced at wall-clock speed, in the isolated child as
``cosim run`` does, for each case: native / Python loop, with and without ``[run] rt_priority``
(SCHED_FIFO + mlockall; where the OS refuses it the row says so) and with the controller over UDP
(``scenarios/paper_fig5_udp.toml`` and ``python -m cosim.peer``, loopback), and prints per case the lateness
of the step starts (p50, p90, p99, p99.9, max in us), the overruns, the achieved factor and the
loop's own compute time per step.  ``main()`` returns the same rows for ``python -m benchmarks``.

On a shared VM these figures measure the machine's scheduling as much as the loop: read them as
what this machine gave at the time, not as the loop's limits.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks import ROOT, Row, frame

#: (engine, rt_priority, the controller over UDP in a reference peer: scenarios/paper_fig5_udp.toml)
CASES = (("native", False, False), ("native", True, False), ("python", False, False), ("python", False, True))


def measure(engine: str, rt_priority: bool, stop: float, udp: bool = False) -> dict:
    """One paced run in the isolated child; run.json's ``timing`` and ``rt_priority``."""
    import cosim  # noqa: PLC0415

    peer = None
    name = "paper_fig5_udp" if udp else "paper_fig5"
    sc = cosim.load_scenario(ROOT / "scenarios" / f"{name}.toml")
    if udp:   # the reference peer on a free loopback port, serving paper_fig5's controller
        fig5 = str(ROOT / "scenarios" / "paper_fig5.toml")
        peer = subprocess.Popen([sys.executable, "-m", "cosim.peer", fig5], stdout=subprocess.PIPE, text=True)
        sc = sc.set("ctrl.address", peer.stdout.readline().split()[-1])
    sc = sc.set("run.stop", stop).set("run.realtime", 1.0).set("run.engine", engine)
    sc = sc.set("run.rt_priority", rt_priority)
    try:
        with tempfile.TemporaryDirectory() as d:
            res = cosim.simulate(sc, Path(d) / "r", isolated=True)
            doc = json.loads((Path(d) / "r" / "run.json").read_text())
    finally:
        if peer is not None:
            peer.kill()
            peer.wait()
    if res.status != "ok":
        raise RuntimeError(f"{name} {engine}: {res.status}: {res.message}")
    return {**doc["timing"], "rt_priority": doc.get("rt_priority", "not asked"), "engine": doc["engine"],
            "udp": udp}


def main(quick: bool = False, stop: float | None = None) -> object:
    stop = stop if stop is not None else (1.0 if quick else 5.0)
    rows = []
    for engine, prio, udp in CASES:
        t = measure(engine, prio, stop, udp)
        case = f"{t['engine']}, rt_priority {'granted' if t['rt_priority'].startswith('granted') else 'off'}"
        case += ", UDP peer" if udp else ""
        how = f"paper_fig5, {stop:g} s at 10 kHz paced at 1x ({t['paced_steps']} steps); {t['rt_priority']}"
        for k in ("p50", "p90", "p99", "p99.9", "max"):
            rows.append(Row("realtime", case, f"lateness {k}", t["lateness_us"][k], "us", how=how))
        rows.append(Row("realtime", case, "overruns", t["overruns"], "steps", how=how))
        rows.append(Row("realtime", case, "achieved factor", t["achieved_factor"], "x", target="1.0 +- 1 %",
                        met=abs(t["achieved_factor"] - 1.0) <= 0.01, how=how))
        rows.append(Row("realtime", case, "compute p50", t["compute_us"]["p50"], "us", how=how))
    return frame(rows)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=None, help="simulated seconds per case (default 5)")
    ap.add_argument("--quick", action="store_true", help="1 s per case")
    args = ap.parse_args()
    df = main(quick=args.quick, stop=args.stop)
    print(df.pivot_table(index="metric", columns="case", values="value", sort=False).to_string(
        float_format=lambda x: f"{x:.4g}"))
