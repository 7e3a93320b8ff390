"""Fig. 5 as an SSP, run by cosim and by another SSP tool (fmpy's simulate_ssp), compared.

    python scenarios/fig5_ssp_crosscheck.py [--schedule jacobi] [--stop 40] [--step 1.220703125e-04]
                                            [--out runs/fig5_ssp]

Exports scenarios/paper_fig5_fmu.toml (plant, disturbance, Sum2 and AdaptiveController FMUs) with
the given communication step (also the controller's discretization step h), runs the .ssp with
``cosim run`` and with ``fmpy.ssp.simulation.simulate_ssp``, and prints how far their y are apart
before and after the controller switches on (t_on = 5 s) and the RMS of y per window.

Conventions (see tests/test_ssp_fig5.py): fmpy accumulates t += h (the default step is dyadic,
2^-13 s, so both masters see the same times), labels a row with the start of the step whose
outputs it holds (its Sum output at row t is y(t)), ignores the SSD's parameter binding (the SSV is
passed with fmpy's read_ssv), and steps as a Jacobi master.  ``--schedule jacobi`` (the default)
runs ours with ``[run] schedule = "jacobi"``, fmpy's schedule: then fmpy's row n (labelled t_n,
the outputs after the step t_n -> t_n + h) is compared with our row n + 1 (at t_{n+1}).
``--schedule gauss-seidel`` runs our default schedule, in which the controller sees y two steps
earlier than in fmpy's loop; then fmpy's row n is compared with our row n (its Sum output there
is y(t_n)).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssv

from cosim.cli import main
from cosim.engine.model.scenario import load_scenario
from cosim.engine.run import run_scenario

ROOT = Path(__file__).resolve().parent.parent
WINDOWS = {"before": (0.0, 5.0), "transient": (5.0, 6.5), "steady": (6.5, 15.0), "after": (22.0, 40.0),
           # up to the new sinusoids' switch-on at 20 s: at a non-dyadic step fmpy's accumulated time
           # reaches 20 s one step late (t += h: 19.99999999996673 at h = 1e-4), so d differs there
           "0-20 s": (0.0, 20.0), "all": (0.0, np.inf)}


def crosscheck(stop: float, step: float, out: Path, schedule: str = "jacobi") -> pd.DataFrame:
    out.mkdir(parents=True, exist_ok=True)
    ssp = out / "fig5.ssp"
    sets = ["--set", f"run.step={step!r}", "--set", f"ctrl.h={step!r}", "--set", f"run.stop={stop!r}"]
    if main(["export-ssp", str(ROOT / "scenarios" / "paper_fig5_fmu.toml"), str(ssp), *sets]) != 0:
        raise SystemExit(2)
    tic = time.perf_counter()
    res = run_scenario(load_scenario(ssp).set("run.schedule", schedule), out_dir=out / "cosim")
    wall_cosim = time.perf_counter() - tic
    ours = pd.read_parquet(out / "cosim" / "signals.parquet")
    tic = time.perf_counter()
    fm = simulate_ssp(
        str(ssp),
        stop_time=stop,
        step_size=step,
        parameter_set=read_ssv(str(ssp), resource="resources/parameters.ssv"),
    )
    wall_fmpy = time.perf_counter() - tic
    n = min(len(fm), len(ours) - 1)
    # jacobi: fmpy's row j <-> our row j + 1 (all n rows); gauss-seidel: row j <-> row j (j >= 1)
    shift = 1 if schedule == "jacobi" else 0
    j = np.arange(1 - shift, n)
    t = ours["time"].to_numpy()[j + shift]
    y_o, y_f = ours["y"].to_numpy()[j + shift], fm["meas.out"][j]
    print(
        f"cosim ({schedule}): {res.status}, {wall_cosim:.1f} s; fmpy simulate_ssp: {len(fm)} rows, "
        f"{wall_fmpy:.1f} s; max |t_fmpy + {shift} h - t_cosim| = "
        f"{np.abs(fm['time'][j] + shift * step - t).max():.3g} s; max |dy| over all {len(j)} rows compared: "
        f"{np.abs(y_o - y_f).max():.3g}"
    )
    rows = []
    for name, (a, b) in WINDOWS.items():
        m = (t >= a) & (t < min(b, stop))
        if m.any():
            rows.append(
                {
                    "window": name,
                    "rms_y_cosim": np.sqrt(np.mean(y_o[m] ** 2)),
                    "rms_y_fmpy": np.sqrt(np.mean(y_f[m] ** 2)),
                    "max_abs_dy": np.abs(y_o[m] - y_f[m]).max(),
                }
            )
    return pd.DataFrame(rows)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=40.0)
    ap.add_argument("--step", type=float, default=2.0**-13)
    ap.add_argument("--out", default="runs/fig5_ssp")
    ap.add_argument("--schedule", choices=("jacobi", "gauss-seidel"), default="jacobi",
                    help="our master's [run] schedule (jacobi: fmpy's)")
    a = ap.parse_args()
    table = crosscheck(a.stop, a.step, Path(a.out), a.schedule)
    print(table.to_string(index=False, float_format=lambda x: f"{x:.6g}"))
