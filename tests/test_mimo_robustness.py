"""The MIMO small-gain figure of eq. (8) (controller.mimo_robustness) against independent computations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cosim.controller import AdaptiveController
from cosim.controller.mimo import CoupledAdaptiveController
from cosim.controller.mimo_robustness import small_gain_curve, small_gain_table
from cosim.controller.robustness import robustness_table
from cosim.fmus.plants import AXIS_MODE_SCALE, G0, G0_2x2, beam_sections, freqresp2x2

W = np.logspace(0, 4.5, 3000)


def siso_pair(scale: float = 1.0) -> tuple[AdaptiveController, AdaptiveController]:
    rng = np.random.default_rng(2)
    return tuple(AdaptiveController(G0(), 1e-4, N=10, theta0=scale * 0.3 * rng.standard_normal(11))
                 for _ in range(2))


@pytest.mark.slow
def test_without_coupling_the_mimo_figure_is_the_worst_siso_figure():
    """c = 0, diagonal K: sigma_max of a diagonal matrix is its largest |entry|, so (8) must equal the
    larger of the two SISO (3)/(8) values of controller.robustness on each axis's BeamPlant19."""
    pair = siso_pair()
    t = small_gain_table(G0_2x2(0.0), lambda w: freqresp2x2(w, 0.0), pair, w=W)
    mimo = t.loc[t["equation"] == "(3)/(8)", "value"].item()
    siso = [robustness_table(G0(), beam_sections(AXIS_MODE_SCALE[a]), c, w=W)
            .set_index("equation").loc["(3)/(8)", "value"] for a, c in zip("xy", pair, strict=True)]
    np.testing.assert_allclose(mimo, max(siso), rtol=1e-9)


@pytest.mark.slow
def test_failing_frequencies_are_reported_where_sigma_max_reaches_one():
    pair = siso_pair(scale=40.0)          # a far too aggressive filter: (8) fails
    G = lambda w: freqresp2x2(w, 0.15)   # noqa: E731
    t = small_gain_table(G0_2x2(0.0), G, pair, w=W)
    row = t[t["equation"] == "(3)/(8)"].iloc[0]
    assert not row["holds"] and row["value"] > 1 and row["fails_at_rad_s"]
    # every band edge is a frequency where sigma_max >= 1, recomputed here as sqrt(lambda_max(M^H M))
    curve = small_gain_curve(G0_2x2(0.0), G, pair, W)
    for band in row["fails_at_rad_s"].split(", "):
        for edge in map(float, band.split("-")):
            w = W[np.argmin(np.abs(W - edge))]
            g0, g = G0_2x2(0.0)(1j * w), G(np.array([w]))[0]
            K = np.diag([c.tau0 * (c.basis.freqresp(np.array([w]))[0] @ c.theta) for c in pair])
            M = (g - g0) @ K
            assert np.sqrt(np.max(np.linalg.eigvalsh(M.conj().T @ M))) >= 1 - 1e-9
            assert curve.loc[np.argmin(np.abs(W - edge)), "sigma_max_DmG0K"] >= 1 - 1e-9


def test_coupled_controller_frequency_response_is_its_filter_matrix():
    ctrl = CoupledAdaptiveController(G0_2x2(0.15), 1e-4, N=4,
                                     theta0=np.random.default_rng(0).standard_normal(20) * 0.1)
    w = np.array([30.0, 300.0])
    K = ctrl.K_freqresp(w)
    th = ctrl.theta_blocks()
    for i in range(2):
        for j in range(2):
            ref = ctrl.tau0[i] * ctrl.basis.freqresp(w) @ th[i, j]
            np.testing.assert_allclose(K[:, i, j], ref, rtol=1e-12)
    t = small_gain_table(G0_2x2(0.15), lambda w: freqresp2x2(w, 0.15), ctrl, omegas={"x": [37.3]}, w=W)
    assert list(t["equation"]) == ["(1)", "(3)/(8)", "(4)", "(4)"]


@pytest.mark.slow
def test_adapted_loops_of_the_shipped_scenarios_satisfy_8(tmp_path):
    """The study path: run both scenarios in-process (short), take the adapted Theta, evaluate (8)."""
    from cosim.study.two_axis import robustness_of_runs, run_keeping_controllers

    root = Path(__file__).resolve().parent.parent / "scenarios"
    dec = run_keeping_controllers(root / "two_axis_decentralized.toml", tmp_path / "d", {"run.stop": 6.0})
    cpl = run_keeping_controllers(root / "two_axis_coupled.toml", tmp_path / "c", {"run.stop": 6.0})
    assert set(dec) == {"ctrl_x", "ctrl_y"} and set(cpl) == {"ctrl"}
    assert np.linalg.norm(cpl["ctrl"].theta) > 0 and (tmp_path / "c" / "signals.parquet").is_file()
    t = robustness_of_runs(0.15, dec, cpl["ctrl"], 0.15, {"x": [37.3], "y": [44.1]})
    sg = t[t["equation"] == "(3)/(8)"]
    assert list(sg["controller"]) == ["decentralized", "coupled"] and sg["holds"].all()
