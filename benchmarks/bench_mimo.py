"""Cost of one communication step of the coupled 2 x 2 adaptive controller (issue 17).

The coupled law (``controller.mimo.CoupledAdaptiveController``, the C law of
``controller/c/mimo_law.c``: 4 (N + 1) parameters, 204 at N = 50) in its common-factor form
(G0_2x2 = diag(G0, G0) [[1, c], [c, 1]]: two covariance blocks of 2 (N + 1), one rank-one update
each; issue 27: <= 2.5 x the two SISO laws at N = 50) and, for reference, with the full packed
covariance (``covariance="full"``, the rank-two update), against the decentralized alternative
measured in the same run: two SISO ``AdaptiveController`` s, one per axis (``output`` + ``update`` each).
Both run in closed loop with the nominal two-axis plant G0_2x2(c = 0.15) (exact ZOH, a numpy
stepper), the same disturbance (sinusoids plus noise) on both axes, adapting from the first step.
The plant's own cost is timed in a loop of its own and subtracted, so the figure is the
controllers alone.  Median of ``repeats``, wall time and thread CPU time.

``python -m benchmarks.bench_mimo [--quick]`` prints the table; ``main()`` returns it.
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time

import numpy as np
import pandas as pd
import scipy.linalg
from cosim.controller.adaptive import AdaptiveController
from cosim.controller.mimo import CoupledAdaptiveController
from cosim.fmus import plants

H = 1e-4


def _measurements(steps: int) -> np.ndarray:
    t = np.arange(steps) * H
    rng = np.random.default_rng(0)
    d = np.column_stack([np.sin(37.3 * t) + 0.4 * np.sin(303.5 * t), 0.7 * np.sin(53.0 * t + 0.3)])
    return d + rng.uniform(-0.05, 0.05, d.shape)


class _Plant:
    """y = G0_2x2[u] + d, exact ZOH, stepped by numpy (its cost is timed alone and subtracted)."""

    def __init__(self, d: np.ndarray) -> None:
        g = plants.G0_2x2(0.15)
        A, B, C, D = (np.asarray(m, float) for m in (g.A, g.B, g.C, g.D))
        n = A.shape[0]
        M = np.zeros((n + 2, n + 2))
        M[:n, :n], M[:n, n:] = A * H, B * H
        E = scipy.linalg.expm(M)
        # one matrix product per step: [x+; y] = [[Phi, Gam], [C, D]] [x; u], plus d
        self.S = np.block([[E[:n, :n], E[:n, n:]], [C, D]])
        self.n, self.xu, self.d = n, np.zeros(n + 2), d

    def step(self, k: int, u0: float, u1: float) -> tuple[float, float]:
        n, xu = self.n, self.xu
        xu[n] = u0
        xu[n + 1] = u1
        out = self.S @ xu
        xu[:n] = out[:n]
        y = out[n:] + self.d[k]
        return float(y[0]), float(y[1])


def _plant_only(y: np.ndarray, clock) -> float:
    plant = _Plant(y)
    for k in range(200):
        plant.step(k, 0.0, 0.0)
    t0 = clock()
    for k in range(200, len(y)):
        plant.step(k, 0.0, 0.0)
    return (clock() - t0) / (len(y) - 200)


def _coupled(N: int, y: np.ndarray, clock, covariance: str = "auto") -> float:
    ctrl = CoupledAdaptiveController(plants.G0_2x2(0.15), H, N=N, covariance=covariance)
    plant = _Plant(y)
    t0 = 0.0
    for k in range(len(y)):
        if k == 200:                             # after compile / warm-up
            t0 = clock()
        u = ctrl.output(k * H)
        ctrl.update(k * H, plant.step(k, u[0], u[1]))
    return (clock() - t0) / (len(y) - 200)


def _decentralized(N: int, y: np.ndarray, clock) -> float:
    cx, cy = (AdaptiveController(plants.G0(), H, N=N) for _ in range(2))
    plant = _Plant(y)
    t0 = 0.0
    for k in range(len(y)):
        if k == 200:
            t0 = clock()
        t = k * H
        yx, yy = plant.step(k, cx.output(t), cy.output(t))
        cx.update(t, yx)
        cy.update(t, yy)
    return (clock() - t0) / (len(y) - 200)


def main(quick: bool = False, Ns: tuple[int, ...] = (10, 25, 50), repeats: int | None = None) -> pd.DataFrame:
    steps = 3000 if quick else 20000
    repeats = repeats or (2 if quick else 5)
    y = _measurements(steps)
    rows = []
    plant = [statistics.median(_plant_only(y, clock) for _ in range(repeats))
             for clock in (time.perf_counter, time.thread_time)]
    for N in Ns:
        out = {}
        full = functools.partial(_coupled, covariance="full")
        for label, fn in (("coupled", _coupled), ("full", full), ("decentralized", _decentralized)):
            wall = statistics.median(fn(N, y, time.perf_counter) for _ in range(repeats)) - plant[0]
            cpu = statistics.median(fn(N, y, time.thread_time) for _ in range(repeats)) - plant[1]
            out[label] = (wall, cpu)
        rows.append({"N": N, "parameters": 4 * (N + 1),
                     "coupled us/step (wall)": out["coupled"][0] * 1e6,
                     "coupled us/step (cpu)": out["coupled"][1] * 1e6,
                     "coupled, full Q us/step (cpu)": out["full"][1] * 1e6,
                     "2 x SISO us/step (wall)": out["decentralized"][0] * 1e6,
                     "2 x SISO us/step (cpu)": out["decentralized"][1] * 1e6,
                     "ratio coupled / 2 x SISO (cpu)": out["coupled"][1] / out["decentralized"][1],
                     "real-time factor at h = 1e-4 (cpu)": H / out["coupled"][1]})
    return pd.DataFrame(rows)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(main(quick=args.quick).round(3).to_string(index=False))
