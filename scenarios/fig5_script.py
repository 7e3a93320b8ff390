"""Scripting a study in Python: the Fig. 5 system built in code, run, varied, compared in pandas.

    python scenarios/fig5_script.py [--stop 40] [--out runs/fig5_script]

Builds the closed loop of Fig. 1 (BeamPlant19 = G(s) of eq. (1), the Disturbance of eq. (2),
y = G[u] + d, the adaptive controller of eq. (18) on G0 of eq. (20)) as a ``Scenario`` object,
runs it (Fig. 5: adaptive for all t, three sinusoids added at t = 20 s) and a variant with the
parameters frozen at t = 15 s (Fig. 4), and compares the RMS of y per time window.
It uses only the public API (``import cosim``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

import cosim

SINES = {1: (1.0, 37.3), 2: (0.8, 75.6), 3: (0.6, 111.9), 4: (0.4, 303.5)}  # a_i, omega_i (Sec. IV)
NEW = {5: (0.7, 53.0), 6: (0.5, 203.0), 7: (0.3, 507.0)}  # added at t = 20 s


def fig5_scenario(
    stop: float = 40.0, out: str = "runs/fig5_script", t_on: float = 5.0, t_change: float = 20.0
) -> cosim.Scenario:
    """The Fig. 5 system as a plain object; times scale with ``stop`` for short runs."""
    dist = {"v0": 0.05, "noise_period": 1e-4, "seed": 1}
    for i, (a, w) in SINES.items():
        dist[f"a_{i}"], dist[f"omega_{i}"] = a, w
    for i, (a, w) in NEW.items():
        dist[f"a_{i}"], dist[f"omega_{i}"], dist[f"t_on_{i}"] = a, w, t_change
    return cosim.Scenario.from_dict(
        {
            "run": {"name": "fig5_script", "stop": stop, "step": 1e-4, "output": out},
            "components": {
                "plant": {"fmu": "BeamPlant19"},
                "dist": {"fmu": "Disturbance", "parameters": dist},
                "meas": {"block": "Sum", "parameters": {"signs": [1.0, 1.0]}},
                "ctrl": {
                    "block": "AdaptiveController",
                    "parameters": {"G0": "NominalPlant3", "N": 50, "delta0": 0.01, "t_on": t_on},
                },
            },
            "connections": [
                {"from": "ctrl.u", "to": "plant.u"},
                {"from": "plant.y", "to": "meas.in1"},
                {"from": "dist.d", "to": "meas.in2"},
                {"from": "meas.out", "to": "ctrl.y"},
            ],
            "record": {"y": "meas.out", "u": "ctrl.u", "d": "dist.d", "theta_norm": "ctrl.theta_norm"},
        }
    )


def rms_table(runs: dict[str, Path], windows: dict[str, tuple[float, float]]) -> pd.DataFrame:
    """RMS of y per run and window, and the attenuation relative to the uncontrolled window.

    Attenuation is positive dB when RMS(y) went down, 20 log10(RMS before / RMS), as in the report.
    """
    rows = []
    for name, folder in runs.items():
        df = cosim.read_signals(folder)
        for w, (a, b) in windows.items():
            y = df.y[(df.time >= a) & (df.time < b)]
            rows.append({"run": name, "window": w, "rms_y": float(np.sqrt(np.mean(y**2)))})
    table = pd.DataFrame(rows).pivot(index="window", columns="run", values="rms_y").loc[list(windows)]
    ref = table.loc[list(windows)[0]]
    return pd.concat({"rms_y": table, "atten_dB": 20 * np.log10(ref / table)}, axis=1)


def main(stop: float = 40.0, out: str | Path = "runs/fig5_script") -> pd.DataFrame:
    out = Path(out)
    scale = stop / 40.0
    t_on, t_freeze, t_change = 5.0 * scale, 15.0 * scale, 20.0 * scale
    adaptive = fig5_scenario(stop, str(out / "adaptive"), t_on, t_change)
    frozen = (adaptive.copy()
              .add_event(time=t_freeze, action="freeze", target="ctrl")  # validated at once
              .set("run.output", str(out / "frozen")))
    runs = {}
    for name, sc in (("adaptive (Fig. 5)", adaptive), ("frozen at 15 s (Fig. 4)", frozen)):
        res = cosim.simulate(sc)  # in a child process, like `cosim run`
        if res.status != "ok":
            raise SystemExit(f"{name}: {res.status}: {res.message}")
        print(f"{name}: {res.steps} steps in {res.wall_time:.1f} s")
        runs[name] = res.out_dir
    windows = {
        "before control": (0.0, t_on),
        "adapted": (t_on + 5 * scale, t_change),
        "after the change": (t_change + 5 * scale, stop),
    }
    return rms_table(runs, windows)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=40.0, help="simulated seconds (event times scale with it)")
    ap.add_argument("--out", default="runs/fig5_script")
    args = ap.parse_args()
    with pd.option_context("display.width", 200, "display.precision", 4, "display.max_columns", None):
        print(main(args.stop, args.out))
