"""Cost of one communication step of the adaptive controller (``output`` + ``update``).

For N = 10, 25, 50, 100, 200 the controller runs in closed loop with the nominal plant G0 of
eq. (20) (exact ZOH, a 3-state numpy stepper; the controller itself is the C law of
controller/c/adaptive_law.c called through ctypes) and the paper's four sinusoids plus noise, adapting
from the first step.  The plant's own cost is timed in a loop of its own and subtracted, so the
figure is the controller alone as the co-simulation master calls it.  Median of ``repeats``,
both in wall time and in the thread's CPU time (the latter is what a shared, loaded machine
does not inflate).

``python -m benchmarks.bench_controller`` prints the table; ``main()`` returns it.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import pandas as pd
import scipy.linalg
from cosim.controller.adaptive import AdaptiveController
from cosim.fmus import plants

NS = (10, 25, 50, 100, 200)
H = 1e-4
#: issue 16: output + update at N = 50 <= 1.5 us and at N = 200 <= 12 us
TARGETS_US = {50: 1.5, 200: 12.0}


def _plant_out(x: np.ndarray, C: np.ndarray, D: float, u: float) -> float:
    return float(C @ x) + D * u


def _plant_adv(x: np.ndarray, Ad: np.ndarray, Bd: np.ndarray, u: float) -> None:
    x[:] = Ad @ x + Bd * u


def _plant():
    G0 = plants.G0()
    A, B, C, D = (np.asarray(m, float) for m in (G0.A, G0.B, G0.C, G0.D))
    n = A.shape[0]
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, n + 1))]]) * H)
    return E[:n, :n].copy(), E[:n, n].copy(), C.reshape(n).copy(), float(D.reshape(-1)[0])


def _time_per_step(N: int, steps: int, repeats: int, clock=time.perf_counter) -> tuple[float, float]:
    Ad, Bd, C, D = _plant()
    t = np.arange(steps) * H
    d = (np.sin(37.3 * t) + 0.8 * np.sin(75.6 * t + 0.5) + 0.6 * np.sin(111.9 * t + 1.0)
         + 0.4 * np.sin(303.5 * t + 2.0) + np.random.default_rng(0).uniform(-0.05, 0.05, steps))
    ctrl = AdaptiveController(plants.G0(), H, N=N, t_on=0.0)
    x = np.zeros(Ad.shape[0])

    def loop(with_ctrl: bool) -> float:
        out, update = ctrl.output, ctrl.update
        t0 = clock()
        if with_ctrl:
            for k in range(steps):
                tk = t[k]
                u = out(tk)
                update(tk, _plant_out(x, C, D, u) + d[k])
                _plant_adv(x, Ad, Bd, u)
        else:
            for k in range(steps):
                u = 0.0
                _plant_out(x, C, D, u) + d[k]
                _plant_adv(x, Ad, Bd, u)
        return (clock() - t0) / steps * 1e6

    loop(True)  # warm-up: compile/load the kernel, fill caches
    total = statistics.median(loop(True) for _ in range(repeats))
    plant = statistics.median(loop(False) for _ in range(repeats))
    return total - plant, total


def main(quick: bool = False) -> pd.DataFrame:
    """Per-step cost for each N; columns in the benchmark runner's standard layout."""
    steps, repeats = (5000, 3) if quick else (20000, 7)
    rows = []
    for N in NS:
        for clock, label in ((time.perf_counter, "wall"), (time.thread_time, "cpu")):
            ctrl_us, total_us = _time_per_step(N, steps, repeats, clock)
            target = TARGETS_US.get(N)
            rows.append(dict(benchmark="controller", case=f"N={N}",
                             metric=f"output+update per step ({label})", value=ctrl_us, unit="us",
                             target=target,
                             met=(ctrl_us <= target) if target is not None else None,
                             how=f"median of {repeats} x {steps} closed-loop steps with G0, plant cost "
                                 f"subtracted; {label} clock (cpu: this thread's CPU time, robust to a "
                                 "loaded machine)"))
            rows.append(dict(benchmark="controller", case=f"N={N}",
                             metric=f"loop per step incl. plant ({label})", value=total_us, unit="us",
                             target=None, met=None, how="same loop, not subtracted"))
    return pd.DataFrame(rows)


if __name__ == "__main__":
    df = main()
    print(df[["case", "metric", "value", "unit", "target", "met"]].to_string(index=False))
