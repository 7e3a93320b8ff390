"""The master's own cost: per FMU per communication step, over a raw ctypes loop doing the same calls.

System: Disturbance -> BeamPlant19 (two FMI 2.0 CS FMUs, d fed to u, outputs d, ds, v, y read
every step).  Measured in one process run, same FMUs, same step count:

- raw ctypes loop: ``fmi2GetReal`` (3 outputs) + ``fmi2SetReal`` + ``fmi2GetReal`` + 2 ``fmi2DoStep``,
  the C functions bound to locals, no status checks, nothing recorded (the floor);
- our master: the compiled step plan of ``cosim.engine.step.plan`` (feedthrough order, status and NaN checks,
  recording every step into the columnar buffer);
- fmpy's high-level ``FMU2Slave`` API (``getReal([vr])`` / ``setReal`` / ``doStep``), a second baseline;
- the closed loop of the paper (2 FMUs + the adaptive controller, N = 50) end to end through
  ``run_scenario`` (Parquet included), extrapolated to the 400,000-step paper run.

Target: master overhead <= 2 µs per FMU per step; paper run <= 4 s.
"""

from __future__ import annotations

import ctypes
import statistics
import tempfile
import time
from pathlib import Path

import pandas as pd

from benchmarks import Row, frame

H = 1e-4
#: CPU time of this process: the machine is shared by several engineers, so wall time measures
#: their load as much as our code; the loops are single-threaded, so CPU time is their cost.
clock = time.process_time


def _open_loop(out: Path) -> dict:
    return {
        "run": {"name": "bench_open", "stop": 100.0, "step": H, "output": str(out)},
        "components": {
            "plant": {"fmu": "BeamPlant19"},
            "dist": {"fmu": "Disturbance", "parameters": {"a_1": 1.0, "omega_1": 37.3, "v0": 0.05}},
        },
        "connections": [{"from": "dist.d", "to": "plant.u"}],
        "record": {"y": "plant.y", "d": "dist.d", "ds": "dist.ds", "v": "dist.v"},
    }


def _closed_loop(out: Path, stop: float) -> dict:
    return {
        "run": {"name": "bench_closed", "stop": stop, "step": H, "output": str(out)},
        "components": {
            "plant": {"fmu": "BeamPlant19"},
            "dist": {
                "fmu": "Disturbance",
                "parameters": {
                    "a_1": 1.0,
                    "omega_1": 37.3,
                    "a_2": 0.7,
                    "omega_2": 75.6,
                    "a_3": 0.5,
                    "omega_3": 111.9,
                    "a_4": 0.3,
                    "omega_4": 303.5,
                    "v0": 0.05,
                },
            },
            "meas": {"block": "Sum"},
            "ctrl": {
                "block": "AdaptiveController",
                "parameters": {"G0": "NominalPlant3", "N": 50, "t_on": 0.1},
            },
        },
        "connections": [
            {"from": "ctrl.u", "to": "plant.u"},
            {"from": "plant.y", "to": "meas.in1"},
            {"from": "dist.d", "to": "meas.in2"},
            {"from": "meas.out", "to": "ctrl.y"},
        ],
        "record": {"y": "meas.out", "u": "ctrl.u", "d": "dist.d"},
    }


def _loaded(d: dict, tmp: Path, rows: int):
    from cosim.engine.model.scenario import Scenario
    from cosim.engine.model.system import build_system
    from cosim.engine.output.recorder import Recorder
    from cosim.engine.step.plan import Plan

    system = build_system(Scenario.from_dict(d))
    for c in system.fmus().values():
        c.instantiate(0.0, d["run"]["stop"])
    rec = Recorder(tmp / "bench.parquet", list(d["record"]), capacity=rows)
    plan = Plan(system, rec)
    plan.bind()
    return system, rec, plan


def master_loop_us(n: int, tmp: Path) -> float:
    system, rec, plan = _loaded(_open_loop(tmp), tmp, n + 1)
    try:
        plan.run_steps(0, 1000, 0)  # warm up
        t0 = clock()
        plan.run_steps(1000, 1000 + n, 0)
        return (clock() - t0) / n * 1e6
    finally:
        rec.close()
        system.free()


def raw_loop_us(n: int, tmp: Path) -> float:
    system, rec, plan = _loaded(_open_loop(tmp), tmp, 2)
    try:
        p, dist = system.components["plant"], system.components["dist"]
        getr, setr = p.raw_get, p.raw_set
        dget, pdo, ddo = dist.raw_get, p.raw_do, dist.raw_do
        cp, cd = p.handle, dist.handle
        dvr = dist.vr_array(["d", "ds", "v"])
        dval = (ctypes.c_double * 3)()
        uvr, yvr = p.vr_array(["u"]), p.vr_array(["y"])
        uval, yval = (ctypes.c_double * 1)(), (ctypes.c_double * 1)()
        t0 = clock()
        for k in range(n):
            t = k * H
            dget(cd, dvr, 3, dval)
            uval[0] = dval[0]
            setr(cp, uvr, 1, uval)
            getr(cp, yvr, 1, yval)
            pdo(cp, t, H, 1)
            ddo(cd, t, H, 1)
        return (clock() - t0) / n * 1e6
    finally:
        rec.close()
        system.free()


def fmpy_loop_us(n: int, tmp: Path) -> float:
    system, rec, plan = _loaded(_open_loop(tmp), tmp, 2)
    try:
        p, dist = system.components["plant"].fmu, system.components["dist"].fmu
        c_p, c_d = system.components["plant"], system.components["dist"]
        dvr = [c_d.vr(v) for v in ("d", "ds", "v")]
        uvr, yvr = [c_p.vr("u")], [c_p.vr("y")]
        t0 = clock()
        for k in range(n):
            t = k * H
            d = dist.getReal(dvr)
            p.setReal(uvr, [d[0]])
            p.getReal(yvr)
            p.doStep(t, H)
            dist.doStep(t, H)
        return (clock() - t0) / n * 1e6
    finally:
        rec.close()
        system.free()


def closed_loop_us(steps: int, tmp: Path) -> tuple[float, float]:
    """CPU µs per step of run_scenario on the paper loop: difference of two run lengths (setup cancels)."""
    from cosim.engine.model.scenario import Scenario
    from cosim.engine.run import run_scenario

    def wall(stop: float) -> float:
        t0 = clock()
        res = run_scenario(Scenario.from_dict(_closed_loop(tmp / f"cl{stop}", stop)))
        assert res.status == "ok", res.message
        return clock() - t0

    wall(0.01)  # warm up: the controllers' C laws load (and compile, once) on first use
    short, long_ = steps * H * 0.25, steps * H
    w_short, w_long = wall(short), wall(long_)
    return (w_long - w_short) / (0.75 * steps) * 1e6, w_long


def main(quick: bool = False) -> pd.DataFrame:
    n = 20000 if quick else 100000
    reps = 3 if quick else 5
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="bench_master_") as d:
        tmp = Path(d)
        raw, master, hi = [], [], []
        for _ in range(reps):  # interleaved, so machine load hits all three alike
            raw.append(raw_loop_us(n, tmp))
            master.append(master_loop_us(n, tmp))
            hi.append(fmpy_loop_us(n // 5, tmp))
        raw_us, master_us, fmpy_us = (statistics.median(x) for x in (raw, master, hi))
        over = (master_us - raw_us) / 2
        case = "Disturbance -> BeamPlant19, 2 FMUs"
        how = f"CPU time, median of {reps}, {n} steps, interleaved"
        rows += [
            Row(
                "master", case, "raw ctypes loop", raw_us, "µs/step", how=how + "; fmi2 calls bound to locals"
            ),
            Row(
                "master",
                case,
                "cosim master loop",
                master_us,
                "µs/step",
                master_us / raw_us,
                "raw ctypes loop",
                how=how + "; compiled step plan, status + NaN checks, recording every step",
            ),
            Row(
                "master",
                case,
                "master overhead per FMU",
                over,
                "µs/step/FMU",
                target="≤ 2 µs",
                met=over <= 2.0,
                how="(master - raw) / 2",
            ),
            Row(
                "master",
                case,
                "fmpy FMU2Slave loop",
                fmpy_us,
                "µs/step",
                fmpy_us / raw_us,
                "raw ctypes loop",
                how=f"median of {reps}, {n // 5} steps; getReal/setReal/doStep wrappers",
            ),
            Row(
                "master",
                case,
                "fmpy overhead per FMU",
                (fmpy_us - raw_us) / 2,
                "µs/step/FMU",
                how="(fmpy - raw) / 2",
            ),
        ]
        steps = 20000 if quick else 100000
        per, _ = closed_loop_us(steps, tmp)
        rows += [
            Row(
                "master",
                "paper loop: 2 FMUs + AdaptiveController N=50",
                "run_scenario per step",
                per,
                "µs/step",
                how=f"CPU time, difference of {steps // 4} and {steps} steps; Parquet recording of 3 signals",
            ),
            Row(
                "master",
                "paper loop: 2 FMUs + AdaptiveController N=50",
                "400,000-step run (extrapolated)",
                per * 4e5 * 1e-6,
                "s",
                target="≤ 4 s",
                met=per * 0.4 <= 4.0,
                how="per-step cost x 400,000 (setup excluded)",
            ),
        ]
    return frame(rows)


if __name__ == "__main__":
    with pd.option_context("display.width", 200, "display.max_colwidth", 60):
        print(main(quick=True)[["case", "metric", "value", "unit", "ratio", "target", "met"]])
