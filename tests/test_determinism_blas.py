"""The same scenario and seed give the same bits whatever BLAS thread pool the caller has.

A multi-threaded BLAS splits the products of larger matrices across threads (scipy.linalg.expm of the
N = 20 filter bank's sections, at 1f1a55d), and the partial sums round differently: there a run under
``OPENBLAS_NUM_THREADS=2`` and one under ``=1`` differed in 400+ of 1500 rows of y, and a sweep's
runs depended on how many workers ran them (a forked child inherits its parent's pool). The run path
no longer calls scipy.linalg (issue 22), so this test passes without the guard today; it keeps the
guard honest for any BLAS call a block's set-up makes (the 2 x 2 law still uses scipy.linalg).
The adaptive law's set-up uses no BLAS at all (``controller/expm.py``), so the bits do not depend on
the BLAS kernels either: the last test runs under three kernel sets.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = """
import sys, cosim
sc = cosim.load_scenario(sys.argv[1]).set("run.stop", 0.15).set("ctrl.t_on", 0.1).set("ctrl.N", 20)
res = cosim.simulate(sc, out_dir=sys.argv[2], progress=False)
assert res.status == "ok", res.message
"""


@pytest.mark.process
@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs 2 cores for a 2-thread BLAS pool")
@pytest.mark.parametrize("isolated", [True, False])
def test_run_is_bit_identical_under_one_and_two_blas_threads(tmp_path, isolated):
    script = SCRIPT if isolated else SCRIPT.replace("progress=False", "progress=False, isolated=False")
    runs = {}
    for threads in ("1", "2"):
        env = dict(os.environ, OPENBLAS_NUM_THREADS=threads)
        out = tmp_path / f"t{threads}"
        subprocess.run([sys.executable, "-c", script, str(ROOT / "scenarios" / "paper_fig5.toml"), str(out)],
                       env=env, check=True, timeout=300)
        runs[threads] = pd.read_parquet(out / "signals.parquet")
    one, two = runs["1"], runs["2"]
    assert len(one) == 1501
    # the adaptive law was really on (the rows that differed before the fix are the adaptive ones)
    assert np.ptp(one["theta_norm"].to_numpy()) > 0
    pd.testing.assert_frame_equal(one, two, check_exact=True)


def _kernel_sets() -> list[str | None]:
    """OPENBLAS_CORETYPE values this CPU can run (None: OpenBLAS's own choice)."""
    flags = ""
    with contextlib.suppress(OSError):
        flags = Path("/proc/cpuinfo").read_text()
    return [None, "Prescott", *(["Haswell"] if " avx2" in flags else [])]


@pytest.mark.process
@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="OpenBLAS kernel names of x86-64")
def test_an_adaptive_run_is_bit_identical_under_other_blas_kernels(tmp_path):
    """The same scenario and seed give the same bits whichever BLAS kernels the CPU (or
    ``OPENBLAS_CORETYPE``) selects: the controller's ZOH set-up uses no BLAS.  Before, kernels for
    another CPU rounded its products differently and y differed in the last bits from control on."""
    runs, kernels = {}, {}
    for core in _kernel_sets():
        env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
        if core is not None:
            env["OPENBLAS_CORETYPE"] = core
        out = tmp_path / f"k_{core}"
        subprocess.run([sys.executable, "-c", SCRIPT, str(ROOT / "scenarios" / "paper_fig5.toml"), str(out)],
                       env=env, check=True, timeout=300)
        runs[core] = pd.read_parquet(out / "signals.parquet")
        kernels[core] = json.loads((out / "run.json").read_text())["versions"].get("blas", "")
    if not all(k.startswith("openblas") for k in kernels.values()):
        pytest.skip(f"numpy's BLAS is not OpenBLAS here: {kernels}")
    assert len(set(kernels.values())) >= 2, kernels   # the kernel sets really differed
    first, *others = runs.values()
    assert np.ptp(first["theta_norm"].to_numpy()) > 0  # the adaptive law was on
    for other in others:
        pd.testing.assert_frame_equal(first, other, check_exact=True)
