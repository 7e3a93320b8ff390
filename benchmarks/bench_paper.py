"""The paper run (Fig. 5), where its time goes, and the peers on the same FMUs and controller.

1. ``paper_fig5`` through ``cosim.engine.run.run_scenario``: 40 s at h = 1e-4 s (400,000 communication
   steps), N = 50, BeamPlant19 + Disturbance FMUs + the adaptive controller of eq. (18), recording
   y, u, d every step. Wall time of the whole call (loading, initialization and the Parquet file
   included) and real-time factor = simulated s / wall s, median of several runs. Target RTF >= 10.
2. Per-step breakdown: FMU calls (raw ctypes loop on the same two FMUs), controller (``output`` +
   ``update`` alone on a realistic y sequence), and the rest (recording + loop overhead = master
   minus the two), each measured on its own; plus a cProfile of a short master run, by module.
3. Peers: the same closed loop (same FMUs, same controller class and parameters) driven by a raw
   ctypes loop, fmpy's FMU2Slave, libcosim and ecospy (``benchmarks.peers``), and by our master, in
   the same process run; ratios per step to the raw loop. The same again with no controller
   (``u = d``, the disturbance fed to the plant): the masters' own cost per FMU per step.

Master per-step figures use the difference of two run lengths, ``(cpu(2n) - cpu(n)) / n``, so the
fixed cost of a run (FMU loading, controller construction, file creation) drops out (median of
paired differences). Other per-step figures are process CPU time, best of interleaved repeats:
the machine's two cores are shared with other tenants, whose load inflates wall time (and, less,
CPU time) at random. The real-time factor is wall time, as its definition says, and is also
given from CPU time.
"""

from __future__ import annotations

import copy
import cProfile
import pstats
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks import ROOT, Row, frame, median_time
from benchmarks import peers as P

PAPER_TOML = ROOT / "scenarios" / "paper_fig5.toml"
RECORD = {"y": "meas.out", "u": "ctrl.u", "d": "dist.d"}
H = 1e-4


# --------------------------------------------------------------------------------------------- scenario

def paper_dict(record: dict[str, str] | None = None) -> dict[str, Any]:
    """The resolved paper_fig5 scenario as a plain dict, recording ``record`` (default y, u, d)."""
    from cosim.engine.model.scenario import load_scenario

    d = copy.deepcopy(load_scenario(PAPER_TOML).to_dict())
    d["record"] = dict(RECORD if record is None else record)
    d.pop("report", None)
    return d


ENGINES = ("native", "python")


def with_engine(d: dict[str, Any], engine: str) -> dict[str, Any]:
    """Copy of a scenario dict run by the native loop or the Python step plan (``[run] engine``)."""
    out = copy.deepcopy(d)
    out["run"]["engine"] = engine
    return out


def variant(d: dict[str, Any], stop: float | None = None, **ctrl: Any) -> dict[str, Any]:
    """Copy of a scenario dict with another stop time and/or controller parameters."""
    out = copy.deepcopy(d)
    if stop is not None:
        out["run"]["stop"] = float(stop)
    if ctrl:
        out["components"]["ctrl"].setdefault("parameters", {}).update(ctrl)
    return out


def open_loop(d: dict[str, Any]) -> dict[str, Any]:
    """The paper's two FMUs without controller and measurement sum, ``dist.d`` fed to ``plant.u``
    (so the master makes the same FMI calls per step as the peers' open loops)."""
    out = copy.deepcopy(d)
    for name in ("ctrl", "meas"):
        out["components"].pop(name, None)
    out["connections"] = [{"from": "dist.d", "to": "plant.u"}]
    out["events"] = []
    out["record"] = {"y": "plant.y", "d": "dist.d"}
    return out


def run_dict(d: dict[str, Any], clock: str = "wall") -> float:
    """Run a scenario dict in a scratch folder; seconds of ``run_scenario``.

    ``clock="wall"``: elapsed time (what a real-time factor is about); ``"cpu"``: this process's
    CPU time, which the other tenants of a shared machine do not inflate (per-step figures).
    """
    from cosim.engine.model.scenario import Scenario
    from cosim.engine.run import run_scenario

    sc = Scenario.from_dict(copy.deepcopy(d), source="<benchmarks>")
    out = Path(tempfile.mkdtemp(prefix="bench_run_"))
    try:
        t0 = P._now()
        res = run_scenario(sc, out_dir=out)
        wall, cpu = P._since(t0)
        if res.status != "ok":
            raise RuntimeError(f"benchmark run failed: {res.status}: {res.message}")
        return cpu if clock == "cpu" else wall
    finally:
        shutil.rmtree(out, ignore_errors=True)


def master_us_per_step(d: dict[str, Any], steps: int, repeats: int = 3) -> float:
    """Master cost per communication step (µs of CPU): ``(cpu(2n) - cpu(n)) / n``.

    Each length is run ``repeats`` times, interleaved; the median of the paired differences is
    used (a minimum per length would let one disturbed short run bias the difference low). One
    short run first, untimed, so one-time costs of the process (the controller kernel's JIT
    compile, imports) fall on neither length.
    """
    h = float(d["run"]["step"])
    start = float(d["run"].get("start", 0.0))
    # at least one recording interval: a run shorter than its record_every is refused
    warm = min(steps, max(100, int(d["run"].get("record_every", 1))))
    run_dict(variant(d, stop=start + warm * h))
    short = variant(d, stop=start + steps * h)
    long = variant(d, stop=start + 2 * steps * h)
    diffs = []
    for _ in range(max(1, repeats)):
        t_short = run_dict(short, "cpu")
        diffs.append(run_dict(long, "cpu") - t_short)
    return statistics.median(diffs) / steps * 1e6


def with_record_every(d: dict[str, Any], k: int) -> dict[str, Any]:
    """Copy of a scenario dict recording every k-th communication point."""
    out = copy.deepcopy(d)
    out["run"]["record_every"] = int(k)
    return out


# --------------------------------------------------------------------------------------------- peers

def loop_spec(d: dict[str, Any], steps: int, with_controller: bool) -> P.LoopSpec:
    """The paper system (FMI 2.0 builds) as a :class:`benchmarks.peers.LoopSpec`."""
    from cosim import fmus
    comps = d["components"]
    ctrl_params = dict(comps.get("ctrl", {}).get("parameters", {}))
    make = None
    if with_controller:
        make = controller_factory(ctrl_params, float(d["run"]["step"]), t_on=0.0)
    return P.LoopSpec(
        plant=Path(fmus.fmu_path(comps["plant"]["fmu"], fmi_version=2)),
        dist=Path(fmus.fmu_path(comps["dist"]["fmu"], fmi_version=2)),
        dist_params=dict(comps["dist"].get("parameters", {})),
        h=float(d["run"]["step"]), steps=steps, make_controller=make,
    )


def controller_factory(params: dict[str, Any], h: float, **override: Any):
    """A zero-argument factory of fresh AdaptiveControllers with the scenario's parameters."""
    from cosim.controller.adaptive import AdaptiveController
    from cosim.fmus.plants import PLANTS, cascade

    p = {**params, **override}
    g0 = p.pop("G0", "NominalPlant3")
    G0 = cascade(PLANTS[g0]()) if isinstance(g0, str) else g0

    def make():
        return AdaptiveController(G0, h, **p)

    # Exercise one throwaway controller so one-time costs (the kernel's JIT compile or cache
    # load) are paid here, not inside the first timed loop.
    warm = make()
    for k in range(200):
        warm.output(k * h)
        warm.update(k * h, 0.01 * np.sin(37.3 * k * h))
    return make


def closed_loop_y(d: dict[str, Any], steps: int) -> list[float]:
    """The measured y (``meas.out``) that the controller saw in ``steps`` steps of the master's
    closed loop of scenario ``d``, one value per step, read back from ``signals.parquet``."""
    import pandas as pd

    from cosim.engine.model.scenario import Scenario
    from cosim.engine.run import run_scenario

    dd = variant(d, stop=float(d["run"].get("start", 0.0)) + steps * float(d["run"]["step"]))
    dd["record"] = {"y": "meas.out"}
    dd["run"]["record_every"] = 1
    out = Path(tempfile.mkdtemp(prefix="bench_y_"))
    try:
        res = run_scenario(Scenario.from_dict(dd, source="<benchmarks>"), out_dir=out)
        if res.status != "ok":
            raise RuntimeError(f"closed-loop run failed: {res.message}")
        y = pd.read_parquet(out / "signals.parquet")["y"].tolist()
    finally:
        shutil.rmtree(out, ignore_errors=True)
    if len(y) < steps:
        raise RuntimeError(f"closed-loop run recorded {len(y)} points, expected {steps}")
    return y[:steps]


def controller_us_per_step(d: dict[str, Any], steps: int, repeats: int = 3) -> float:
    """``output`` + ``update`` of scenario ``d``'s controller alone, µs (CPU) per step, best of repeats.

    The controller is fed the y it measured in the real closed loop (recorded once through the
    master, untimed); being deterministic, it then retraces its closed-loop trajectory. (A synthetic
    y would open the loop: the controller's z = y - G0[u] then sees a plant of zero and diverges.)
    """
    y = closed_loop_y(d, steps)
    h = float(d["run"]["step"])
    make = controller_factory(d["components"]["ctrl"]["parameters"], h)

    def once() -> float:
        c = make()
        out, upd = c.output, c.update
        t0 = time.process_time()
        for k in range(steps):
            tk = k * h
            out(tk)
            upd(tk, y[k])
        return (time.process_time() - t0) / steps * 1e6

    return min(median_time(once, repeats)[1])


def _peer_rows(results: list, case: str, ref_us: float, masters: dict[str, float],
               n_fmus: int) -> list[Row]:
    rows: list[Row] = []
    bench = "peers"
    for r in results:
        if isinstance(r, tuple):
            rows.append(Row(bench, case, f"{r[0]}: not run", float("nan"), "µs/step", how=r[1]))
            continue
        rows.append(Row(bench, case, r.peer, r.us_per_step, "µs/step", r.us_per_step / ref_us,
                        "raw ctypes (d)", how=f"{r.how}; {r.us_per_fmu_step:.2f} µs per FMU per step"))
    for engine, master_us in masters.items():
        rows.append(Row(bench, case, f"our master, {engine} (run_scenario)", master_us, "µs/step",
                        master_us / ref_us, "raw ctypes (d)", "≤ 1.5 × raw", master_us / ref_us <= 1.5,
                        f"cosim.engine.run.run_scenario, [run] engine = {engine!r}, recording every step "
                        f"to Parquet; {master_us / n_fmus:.2f} µs per FMU per step; difference of two "
                        "run lengths"))
        for family, target in (("ecospy (c)", "≤ ecospy"), ("fmpy FMU2Slave (a)", "< fmpy"),
                               ("libcosim (b)", "< libcosim")):
            # Against the fastest way we found to drive each peer: the fairest comparison.
            runs = [r for r in results if not isinstance(r, tuple) and r.peer.startswith(family)]
            if not runs:
                continue
            best = min(runs, key=lambda r: r.us_per_step)
            ratio = master_us / best.us_per_step
            ok = ratio <= 1.0 if target.startswith("≤") else ratio < 1.0
            rows.append(Row(bench, case, f"our master, {engine}, vs {family}", ratio, "×", target=target,
                            met=ok, how=f"µs/step ratio to {best.peer} (its fastest driving), same FMUs, "
                                        "same run"))
    if len(masters) == 2:
        rows.append(Row(bench, case, "native vs Python step plan", masters["native"] / masters["python"], "×",
                        how="µs/step ratio of the two engines of our master, same run"))
    return rows


def peer_rows(d: dict[str, Any], steps: int, repeats: int, quick: bool) -> tuple[list[Row], dict[str, float]]:
    """Peers and our master on the paper system, closed loop and open loop."""
    rows: list[Row] = []
    ref: dict[str, float] = {}
    # Controller on from t = 0 so every timed step does the full adaptive update.
    closed = variant(d, t_on=0.0)
    cases = (("closed loop, N=50", True, closed), ("FMUs only, u = d", False, open_loop(d)))
    for case, with_ctrl, scen in cases:
        spec = loop_spec(d, steps, with_ctrl)
        runs = [P.run_all(spec, quick=quick) for _ in range(repeats)]
        # Best per peer over interleaved repeats: the run least disturbed by the host's other load.
        merged = []
        for i, first in enumerate(runs[0]):
            if isinstance(first, tuple):
                merged.append(first)
                continue
            ordered = sorted((run[i] for run in runs), key=lambda r: r.cpu)
            med = ordered[len(ordered) // 2].us_per_step
            first.cpu, first.wall = ordered[0].cpu, ordered[0].wall
            first.how += (f"; best of {len(ordered)} interleaved runs (CPU time), "
                          f"median {med:.2f}, wall {first.wall_us_per_step:.2f} µs/step")
            merged.append(first)
        raw = next(r for r in merged if not isinstance(r, tuple) and r.peer.startswith("raw"))
        fm = next(r for r in merged if not isinstance(r, tuple) and r.peer.startswith("fmpy"))
        if not np.isclose(raw.y_sum, fm.y_sum, rtol=1e-9, atol=1e-9):
            raise RuntimeError(f"raw and fmpy loops disagree on {case}: {raw.y_sum} vs {fm.y_sum}")
        masters = {e: master_us_per_step(with_engine(scen, e), steps, repeats=max(1, repeats))
                   for e in ENGINES}
        rows += _peer_rows(merged, case, raw.us_per_step, masters, spec.n_fmus)
        ref[case + ": raw"] = raw.us_per_step
        for e, us in masters.items():
            ref[f"{case}: master {e}"] = us
    return rows, ref


# --------------------------------------------------------------------------------------------- profile

_CATEGORIES = (
    ("controller (controller/)", ("/controller/",)),
    ("recording (cosim/recorder, pyarrow)", ("/cosim/recorder", "pyarrow", "parquet")),
    ("master step plan (FMU ctypes calls inline)", ("<cosim step plan>",)),
    ("blocks (Sum, controller wrapper)", ("/cosim/blocks",)),
    ("FMU wrappers (cosim/fmu.py, fmpy)", ("/cosim/fmu.py", "fmpy")),
)


def profile_rows(d: dict[str, Any], steps: int) -> list[Row]:
    """cProfile of one master run of ``steps`` steps, own time summed by module (share of total)."""
    from cosim.engine.model.scenario import Scenario
    from cosim.engine.run import run_scenario

    dd = variant(d, stop=float(d["run"].get("start", 0.0)) + steps * H, t_on=0.0)
    run_dict(variant(dd, stop=100 * H))  # JIT and imports outside the profile
    sc = Scenario.from_dict(dd, source="<benchmarks>")
    out = Path(tempfile.mkdtemp(prefix="bench_prof_"))
    prof = cProfile.Profile()
    try:
        prof.enable()
        run_scenario(sc, out_dir=out)
        prof.disable()
    finally:
        shutil.rmtree(out, ignore_errors=True)
    stats = pstats.Stats(prof)
    share: dict[str, float] = {}
    top: dict[str, tuple[float, str]] = {}
    total = 0.0
    for (filename, line, func), (_cc, _nc, tt, _ct, _callers) in stats.stats.items():  # type: ignore[attr-defined]
        total += tt
        cat = "other (setup, Python runtime, numpy)"
        for name, keys in _CATEGORIES:
            if any(k in filename for k in keys):
                cat = name
                break
        share[cat] = share.get(cat, 0.0) + tt
        where = f"{Path(filename).name}:{line}({func})"
        if tt > top.get(cat, (0.0, ""))[0]:
            top[cat] = (tt, where)
    rows = []
    for cat, tt in sorted(share.items(), key=lambda kv: -kv[1]):
        rows.append(Row("breakdown", f"cProfile, {steps} steps", cat, 100 * tt / total, "% of own time",
                        how=f"top function: {top[cat][1]} "
                            f"({top[cat][0] / steps * 1e6:.2f} µs/step profiled)"))
    return rows


# --------------------------------------------------------------------------------------------- main

def main(quick: bool = False) -> Any:
    """Paper run, breakdown and peers; a DataFrame in the benchmarks' standard columns."""
    d = paper_dict()
    rows: list[Row] = []
    repeats = 1 if quick else 5
    steps_peer = 10_000 if quick else 40_000

    # 1. the paper run as specified (quick: a 4 s slice of it), by both engines.
    paper = d if not quick else variant(d, stop=4.0)
    sim_s = float(paper["run"]["stop"]) - float(paper["run"].get("start", 0.0))
    cold = run_dict(variant(paper, stop=0.01))  # first run of the process: imports, C builds
    case = f"paper_fig5, {sim_s:g} s, h=1e-4, N=50, record y,u,d"
    walls_by: dict[str, float] = {}
    for engine in ENGINES:
        pe = with_engine(paper, engine)
        med, walls = median_time(lambda pe=pe: run_dict(pe), repeats)
        med_cpu, _ = median_time(lambda pe=pe: run_dict(pe, "cpu"), repeats)
        walls_by[engine] = med
        rtf = sim_s / med
        target = 40 if engine == "native" else 10
        rows.append(Row("paper", f"{case}, {engine}", "wall time", med, "s",
                        target="≤ 1.0 s" if engine == "native" else "",
                        met=(med <= 1.0) if engine == "native" else None,
                        how=f"cosim.engine.run.run_scenario, [run] engine = {engine!r}, whole call; runs: "
                            + ", ".join(f"{w:.2f}" for w in walls) + " s"))
        rows.append(Row("paper", f"{case}, {engine}", "real-time factor", rtf, "sim s / wall s",
                        target=f"≥ {target}", met=rtf >= target,
                        how=f"median of {len(walls)} after one short warm-up run; "
                            f"{med / (sim_s / H) * 1e6:.2f} µs per step all included"))
        rows.append(Row("paper", f"{case}, {engine}", "real-time factor from CPU time", sim_s / med_cpu,
                        "sim s / CPU s", target=f"≥ {target}", met=sim_s / med_cpu >= target,
                        how=f"median of {repeats}: what the run costs on an idle core"))
    rows.append(Row("paper", case, "wall time, native / Python", walls_by["native"] / walls_by["python"], "×",
                    how="ratio of the two medians above, same process run"))
    rows.append(Row("paper", "first 0.01 s run of a fresh process", "wall time", cold, "s",
                    how="imports, FMU loading, the C libraries' load (built once per content)"))
    if not quick:
        # The shipped file records ten signals; measure it once as shipped.
        from cosim.engine.model.scenario import load_scenario

        shipped = load_scenario(PAPER_TOML).to_dict()
        w = run_dict(shipped)
        rows.append(Row("paper", "paper_fig5 as shipped (10 recorded signals), native", "real-time factor",
                        sim_s / w, "sim s / wall s", target="≥ 10", met=sim_s / w >= 10,
                        how=f"one run, {w:.2f} s wall"))

    # 2 + 3. peers (same FMUs, same controller), and the breakdown from the same numbers.
    prow, ref = peer_rows(d, steps_peer, repeats, quick)
    ctrl_us = controller_us_per_step(variant(d, t_on=0.0), steps_peer, repeats)
    fmu_us = ref["FMUs only, u = d: raw"]
    for engine in ENGINES:
        closed_us = ref[f"closed loop, N=50: master {engine}"]
        closed_norec = master_us_per_step(with_engine(with_record_every(variant(d, t_on=0.0), 1000), engine),
                                          steps_peer, repeats)
        open_norec = master_us_per_step(with_engine(with_record_every(open_loop(d), 1000), engine),
                                        steps_peer, repeats)
        ctrl_how = ("AdaptiveController.output + update from Python on a paper-like y (the native loop calls "
                    "the same C functions without the Python calls, so its share is smaller)")
        if engine == "python":
            parts = [
                ("FMU calls (get d, set u, get y, 2 doStep)", fmu_us,
                 "raw ctypes loop on the same two FMUs, u = d"),
                ("master overhead around the FMU calls", open_norec - fmu_us,
                 "master open loop recording every 1000th point, minus the raw loop"),
                ("controller output+update (N=50), from Python", ctrl_us, ctrl_how),
                ("recording t, y, u, d every step", closed_us - closed_norec,
                 "master closed loop recording every point minus every 1000th"),
                ("Sum block, controller wrapper, bus (the rest)", closed_norec - open_norec - ctrl_us,
                 "closed minus open loop (both every 1000th point), minus the controller from Python"),
            ]
        else:   # everything runs in one C loop: split it by differences of native runs only
            parts = [
                ("FMU calls and loop, FMUs only (u = d)", open_norec,
                 "native open loop recording every 1000th point (the raw ctypes loop on the same calls: "
                 f"{fmu_us:.2f} µs, Python-side call overhead included)"),
                ("controller (C law, N=50) + Sum block", closed_norec - open_norec,
                 "native closed minus open loop, both recording every 1000th point"),
                ("recording t, y, u, d every step", closed_us - closed_norec,
                 "native closed loop recording every point minus every 1000th"),
            ]
        case = f"paper system, {engine} engine, µs per step, by differences of measured runs"
        for name, us, how in parts:
            rows.append(Row("breakdown", case, name, us, "µs/step", us / closed_us, "master closed loop",
                            how=how))
        rows.append(Row("breakdown", case, "master closed loop (total)", closed_us, "µs/step", 1.0,
                        "master closed loop", how=f"run_scenario, [run] engine = {engine!r}, "
                                                  "record y,u,d every step"))
    rows += prow
    rows += profile_rows(d, 5_000 if quick else 20_000)
    return frame(rows)


if __name__ == "__main__":
    print(main().to_string())
