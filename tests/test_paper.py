"""The paper's Section IV, reproduced end to end through real FMUs: `cosim paper` and its report.

The full paper (five 40 s runs at h = 1e-4 s, 400k communication steps each) runs once per
session, through the real CLI in a subprocess, exactly as the README tells a user to.
The acceptance figures are the ones of issue 5 ("Done means").
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from cosim.study.metrics import RUN_WINDOW
from cosim.study.paper import DEFAULT_SCENARIOS, PAPER_SCENARIOS, run_paper, scenario_path

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def paper(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    done = subprocess.run(
        [sys.executable, "-m", "cosim.cli", "paper", "--out", str(out), "--workers", "2"],
        capture_output=True, text=True, cwd=REPO, timeout=1800,
    )
    metrics = pd.read_csv(out / "metrics.csv") if (out / "metrics.csv").is_file() else None
    return out, done, metrics


def value(metrics: pd.DataFrame, run: str, window: str, metric: str, frequency: float | None = None) -> float:
    """One value of metrics.csv; ``t_start``/``t_end`` read the window's bounds."""
    sel = metrics[(metrics["run"] == run) & (metrics["window"] == window)]
    if metric in ("t_start", "t_end"):
        return float(sel[metric].iloc[0])
    sel = sel[sel["metric"] == metric]
    sel = sel[sel["frequency"].isna()] if frequency is None else sel[sel["frequency"] == frequency]
    assert len(sel) == 1, f"no {metric} for {run}/{window}"
    return float(sel["value"].iloc[0])


@pytest.mark.process
def test_cosim_paper_completes_every_run(paper):
    out, done, metrics = paper
    assert done.returncode == 0, done.stdout + done.stderr
    assert "report.html" in done.stdout
    # it says what it is doing (issue 14): each run as it ends, then each step of the report
    assert "cosim paper: running 6 scenarios" in done.stderr
    assert "cosim paper: writing the report" in done.stderr
    assert "cosim paper: figure" in done.stderr
    for name in DEFAULT_SCENARIOS:
        assert name in done.stdout
        assert (out / "runs" / name / "signals.parquet").is_file()
        assert (out / "runs" / name / "run.json").is_file()
    assert set(metrics["run"]) == set(DEFAULT_SCENARIOS)
    for name in DEFAULT_SCENARIOS:
        windows = set(metrics[metrics["run"] == name]["window"])
        assert {RUN_WINDOW, "before", "transient", "steady"} <= windows
    for f in ("report.html", "summary.md"):
        assert (out / f).stat().st_size > 0
    assert len(list((out / "figures").glob("*.png"))) >= len(DEFAULT_SCENARIOS) + 2


@pytest.mark.process
def test_swapped_in_vendor_plant_is_rejected_like_ours(paper):
    # thirdparty_plant: the vendor FMU (cmd/los_x) under the adaptive law, same acceptance as fig5
    _, _, m = paper
    assert value(m, "thirdparty_plant", "steady", "y_rms_over_noise") <= 1.15
    assert value(m, "thirdparty_plant", "after", "y_rms_over_noise") <= 1.2


@pytest.mark.process
def test_adaptive_steady_state_is_at_the_noise_level(paper):
    # Figs 3 and 5: RMS(y) over [6.5, 15] s <= 1.15 x the RMS of the noise alone
    _, _, m = paper
    for run in ("paper_fig3", "paper_fig5"):
        assert value(m, run, "steady", "t_start") == 6.5 and value(m, run, "steady", "t_end") == 15.0
        assert value(m, run, "steady", "y_rms_over_noise") <= 1.15


@pytest.mark.process
def test_adaptive_law_rejects_the_new_sinusoids(paper):
    # Fig. 5: RMS over [22, 40] s <= 1.2 x noise RMS, settled within 2 s of the change at 20 s
    _, _, m = paper
    assert value(m, "paper_fig5", "after", "t_start") == 22.0
    assert value(m, "paper_fig5", "after", "y_rms_over_noise") <= 1.2
    conv = value(m, "paper_fig5", RUN_WINDOW, "convergence_after_change")
    assert math.isfinite(conv) and conv <= 2.0


@pytest.mark.process
def test_frozen_controller_cannot_reject_the_new_sinusoids(paper):
    # Fig. 4: frozen at 15 s, the change at 20 s "destroys the closed-loop performance"
    _, _, m = paper
    assert value(m, "paper_fig4", "after", "y_rms") >= 10 * value(m, "paper_fig5", "after", "y_rms")
    assert math.isnan(value(m, "paper_fig4", RUN_WINDOW, "convergence_after_change"))


@pytest.mark.process
def test_fixed_theta_star_rejects_the_known_frequencies(paper):
    # Sec. III-A: theta* for the four known frequencies, >= 40 dB at each over [10, 20] s
    _, _, m = paper
    assert value(m, "nonadaptive_known", "steady", "t_start") == 10.0
    for w in (37.3, 75.6, 111.9, 303.5):
        assert value(m, "nonadaptive_known", "steady", "atten_dB", w) >= 40.0


@pytest.mark.process
def test_nominal_plant_is_at_least_as_good_as_fig5(paper):
    # Theorem 2 with Delta_m = 0: nothing left but the noise.  Both runs share the noise sample path
    # (same seed) and both sit at the noise floor, where their RMS agree to ~1e-4 relative and
    # either may be the smaller; their sinusoid residues (60-70 dB down) are within a few standard
    # errors of the lock-in fit and cannot rank them either.  So "at least as good" is checked
    # as: at the noise level, and RMS no more than 1 % above fig5's.
    _, _, m = paper
    assert value(m, "nominal_plant", "steady", "y_rms_over_noise") <= 1.15
    assert value(m, "nominal_plant", "steady", "y_rms") <= 1.01 * value(m, "paper_fig5", "steady", "y_rms")


@pytest.mark.process
def test_report_carries_the_robustness_figures(paper):
    # controller.robustness evaluated for the theta* that ran (nonadaptive_known) and the reference
    # theta* of the adaptive runs; condition (8) holds for the eq. (7) design on BeamPlant19
    out, _, m = paper
    for run in PAPER_SCENARIOS:
        assert value(m, run, RUN_WINDOW, "G0KDm_inf") < 1.0
    assert value(m, "nominal_plant", RUN_WINDOW, "Dm_max") < 1e-12
    assert "Robustness figures" in (out / "report.html").read_text()


def _short_scenario(src: Path, dst: Path, stop: float, replace: tuple[str, str] | None = None) -> None:
    text = src.read_text().replace("stop = 40.0", f"stop = {stop}")
    if replace:
        assert replace[0] in text
        text = text.replace(*replace)
    dst.write_text(text)


@pytest.mark.process
def test_one_failed_run_does_not_stop_the_others(tmp_path):
    sdir = tmp_path / "scenarios"
    sdir.mkdir()
    _short_scenario(scenario_path("paper_fig5"), sdir / "short_ok.toml", 0.05)
    _short_scenario(scenario_path("paper_fig5"), sdir / "short_bad.toml", 0.05,
                    ('fmu = "BeamPlant19"', 'fmu = "no_such_plant.fmu"'))
    runs, html = run_paper(tmp_path / "out", workers=2, names=["short_bad", "short_ok"], scenario_dir=sdir)
    status = {r.name: r for r in runs}
    assert status["short_ok"].status == "ok"
    assert status["short_bad"].status == "failed"
    assert "no_such_plant" in status["short_bad"].message
    metrics = pd.read_csv(tmp_path / "out" / "metrics.csv")
    assert "short_ok" in set(metrics["run"])
    page = html.read_text()
    assert "short_bad" in page and "no_such_plant" in page


@pytest.mark.process
def test_cosim_paper_refuses_bad_options(tmp_path):
    cmd = [sys.executable, "-m", "cosim.cli", "paper", "--workers", "0", "--out", str(tmp_path)]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=120)
    assert done.returncode == 2
    assert "--workers" in done.stderr and "Traceback" not in done.stderr
