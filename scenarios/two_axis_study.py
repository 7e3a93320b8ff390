"""The two-axis study of issue 17: decentralized vs coupled adaptive rejection on BeamPlant2x2.

    python scenarios/two_axis_study.py [--out runs/two_axis]

Runs the shipped two-axis scenarios at several couplings c (the plant's fixed parameter) and
prints, per axis, the paper's metrics (RMS(y) / noise RMS in the steady window [6.5, 15] s and,
for the 40 s coupled run, after the change [22, 40] s; the time back to 1.2 x noise after the new
sinusoids at 20 s), the cost of the coupling against c = 0, the MIMO small-gain table of eq. (8)
for the adapted controllers, and writes the per-axis figure ``<out>/two_axis.png``.

Runs happen in this process (``cosim.study.two_axis.run_keeping_controllers``) because the
adapted Theta, which the robustness table needs, is not a recorded signal.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from cosim.study.two_axis import axis_table, plot_axes, robustness_of_runs, run_keeping_controllers

ROOT = Path(__file__).resolve().parent
#: (run name, scenario, overrides)
RUNS = (
    ("decentralized_c0", "two_axis_decentralized.toml", {"plant.c": 0.0}),
    ("decentralized_c0.04", "two_axis_decentralized.toml", {"plant.c": 0.04}),
    ("decentralized_c0.15", "two_axis_decentralized.toml", {"plant.c": 0.15}),
    ("coupled_c0.04", "two_axis_coupled.toml", {"plant.c": 0.04, "ctrl.coupling": 0.04, "run.stop": 15.0}),
    ("coupled_c0.15", "two_axis_coupled.toml", {}),
)
OMEGAS = {"x": [37.3, 75.6, 111.9, 303.5], "y": [44.1, 91.7, 160.3, 251.0]}


def main(out: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    ctrls = {}
    for name, scenario, overrides in RUNS:
        print(f"running {name} ...", flush=True)
        ctrls[name] = run_keeping_controllers(ROOT / scenario, out / name, overrides)
    table = axis_table([out / name for name, _, _ in RUNS])
    base = table[table["run"] == "decentralized_c0"].set_index("axis")["RMS(y)/noise steady"]
    table["steady vs c = 0"] = table["RMS(y)/noise steady"] / table["axis"].map(base)
    rob = pd.concat([
        robustness_of_runs(0.04, ctrls["decentralized_c0.04"], ctrls["coupled_c0.04"]["ctrl"], 0.04, OMEGAS)
        .assign(c=0.04),
        robustness_of_runs(0.15, ctrls["decentralized_c0.15"], ctrls["coupled_c0.15"]["ctrl"], 0.15, OMEGAS)
        .assign(c=0.15),
    ], ignore_index=True)
    plot_axes([out / "decentralized_c0.15", out / "coupled_c0.15"], out / "two_axis.png")
    return table, rob


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/two_axis"))
    args = ap.parse_args()
    table, rob = main(args.out)
    with pd.option_context("display.width", 250, "display.max_columns", 20, "display.max_colwidth", 40):
        print(table.round(4).to_string(index=False))
        print(rob[rob["equation"].isin(["(3)/(8)", "(4)"])].round(4).to_string(index=False))
    table.to_csv(args.out / "two_axis_metrics.csv", index=False)
    rob.to_csv(args.out / "two_axis_robustness.csv", index=False)
