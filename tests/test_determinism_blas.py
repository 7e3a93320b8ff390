"""The same scenario and seed give the same bits whatever BLAS thread pool the caller has.

A multi-threaded BLAS splits the products of larger matrices across threads (scipy.linalg.expm of the
N = 20 filter bank's sections, at 1f1a55d), and the partial sums round differently: there a run under
``OPENBLAS_NUM_THREADS=2`` and one under ``=1`` differed in 400+ of 1500 rows of y, and a sweep's
runs depended on how many workers ran them (a forked child inherits its parent's pool). The run path
no longer calls scipy.linalg (issue 22), so this test passes without the guard today; it keeps the
guard honest for any BLAS call a block's set-up makes (the 2 x 2 law still uses scipy.linalg).
"""

from __future__ import annotations

import os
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
