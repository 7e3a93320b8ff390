"""Every test FMU of issue 12 runs through ``cosim run`` and matches ``fmpy.simulate_fmu`` (Done means).

The other tests drive the engine's API in this process; here each test FMU goes the user's way: a
scenario file with the FMU alone, ``python -m cosim.cli run`` (the run in its supervised child),
``signals.parquet`` read back with ``cosim.read_signals``, and the same FMU simulated by fmpy on the
same output grid.  Co-Simulation must agree sample for sample, with the time columns equal (no
one-step shift): integer, Boolean and enumeration samples exactly; floating-point ones to the last
bits, because fmpy passes each ``doStep`` the difference of two grid points, ``(n+1) h - n h``,
where cosim passes ``h`` itself (so an FMU that sums ``u h`` may differ in the last bit).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import testfmus
from fmpy import simulate_fmu

import cosim

#: (id, FMU builder, start values and parameters, outputs compared, step, stop)
CASES = [
    ("TypedPorts FMI 2", lambda: testfmus.types_fmu(2), {"k0": 5, "k_in": 3, "b_in": True, "e_in": 2},
     ["count", "k_out", "b_out", "flag", "mode", "e_out", "y"], 0.1, 1.0),
    ("TypedPorts FMI 3", lambda: testfmus.types_fmu(3), {"k0": 5, "f32_in": 1.5, "int8_in": 120},
     ["count", "y", "f32_out", "int8_out", "uint16_out", "uint64_out"], 0.1, 1.0),
    ("StepSizes FMI 2", lambda: testfmus.steps_fmu(2), {"u": 2.0}, ["y", "steps"], 0.01, 0.2),
    ("StepSizes refusing steps above 1e-5, at 1e-5", lambda: testfmus.steps_fmu(3),
     {"u": 2.0, "max_step": 1e-5}, ["y", "steps"], 1e-5, 0.002),
    ("FixedStep FMI 3 at its own step", lambda: testfmus.steps_fmu(3, 0.1), {"u": 2.0}, ["y", "steps"],
     0.1, 1.0),
    ("ArraySS FMI 3 (arrays)", testfmus.array_ss_fmu, {"u": [1.0, -0.5], "x0": [0.5, 0.0, -1.0]}, ["y"],
     0.01, 1.0),
]


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if not isinstance(value, str) else f'"{value}"'


def write_scenario(folder, fmu, params, outputs, h, stop) -> str:
    lines = [
        "[run]", f"stop = {stop!r}", f"step = {h!r}", "",
        "[components.p]", f'fmu = "{fmu}"',
        "parameters = { " + ", ".join(f"{k} = {_toml(v)}" for k, v in params.items()) + " }", "",
        "[record]", *(f'{o} = "p.{o}"' for o in outputs),
    ]
    path = folder / "one_fmu.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


@pytest.mark.process
@pytest.mark.parametrize("case", CASES, ids=lambda c: c[0])
def test_cosim_run_matches_fmpy_sample_for_sample(tmp_path, case):
    _, build, params, outputs, h, stop = case
    fmu = str(build())
    toml = write_scenario(tmp_path, fmu, params, outputs, h, stop)
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "run", toml, "--out", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    df = cosim.read_signals(tmp_path / "run")
    ref = simulate_fmu(fmu, stop_time=stop, step_size=h, output_interval=h, start_values=params,
                       output=outputs)
    np.testing.assert_array_equal(df["time"].to_numpy(), ref["time"])
    for o in outputs:
        if ref[o].ndim > 1:  # an FMI 3 array: one column per element, y[1], y[2], ...
            for k in range(ref[o].shape[1]):
                np.testing.assert_allclose(df[f"{o}[{k + 1}]"].to_numpy(), ref[o][:, k], rtol=1e-14, atol=0)
        elif np.issubdtype(ref[o].dtype, np.floating):
            np.testing.assert_allclose(df[o].to_numpy(), ref[o], rtol=1e-14, atol=0, err_msg=o)
        else:
            np.testing.assert_array_equal(df[o].to_numpy(), ref[o], err_msg=o)
