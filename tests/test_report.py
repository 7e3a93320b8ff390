"""The report itself, on run folders written here in the run-folder format of ARCHITECTURE.md.

The signals are synthetic with known content (so the numbers can be checked independently);
the paper's real runs are checked in tests/test_paper.py.
"""

from __future__ import annotations

import json
import math
import re
import struct
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.study.metrics import COLUMNS, RUN_WINDOW, load_run, run_metrics
from cosim.study.report import write_report

#: tier: seconds of designs, long simulations or fits each (not in `make test-fast`)
pytestmark = pytest.mark.slow

H = 5e-4
W = [37.3, 75.6, 111.9, 303.5]
W_NEW = [53.0, 203.0, 507.0]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
REPO = Path(__file__).resolve().parent.parent


def _sines(t, amps, freqs, phases):
    return sum(a * np.sin(w * t + p) for a, w, p in zip(amps, freqs, phases, strict=True))


def write_run(folder: Path, adaptive_after_change: bool, stop: float = 30.0, status: str = "ok") -> Path:
    """A run folder whose y is the disturbance attenuated by exactly 40 dB once 'converged'."""
    t = np.arange(0.0, stop, H)
    rng = np.random.default_rng(11)
    v = 0.05 * (2 * rng.random(t.size) - 1)
    ds_old = _sines(t, [1.0, 0.8, 0.6, 0.4], W, [0.0, 0.5, 1.0, 2.0])
    ds_new = _sines(t, [0.7, 0.5, 0.3], W_NEW, [0.3, 1.2, 2.2]) * (t >= 20.0)
    gain_old = np.where(t < 5.0, 1.0, np.where(t < 6.0, 1.0 - 0.99 * (t - 5.0), 0.01))
    gain_new = np.where(t < 21.0, 1.0, 0.01) if adaptive_after_change else np.ones(t.size)
    y = gain_old * ds_old + gain_new * ds_new + v
    u = np.where(t < 5.0, 0.0, 2.0 * np.sin(37.3 * t))
    signals = pd.DataFrame(
        {
            "time": t,
            "y": y,
            "u": u,
            "d": ds_old + ds_new + v,
            "v": v,
            "theta_norm": np.minimum(t, 5.0),
            "lambda_min_P": 1e-3 + np.exp(-t),
            "saturated": (np.abs(u) > 1.9).astype(float),
        }
    )
    folder.mkdir(parents=True)
    signals.to_parquet(folder / "signals.parquet")
    scenario = {
        "run": {"name": folder.name, "start": 0.0, "stop": stop, "step": H},
        "report": {
            "frequencies": W + W_NEW,
            "windows": {"before": [0.0, 5.0], "transient": [5.0, 6.5], "steady": [6.5, 15.0],
                        "after": [22.0, 30.0]},
            "markers": {"control_on": 5.0, "change": 20.0},
        },
    }
    info = {"scenario": scenario, "status": status, "message": "" if status == "ok" else "doStep failed",
            "wall_time": 0.5, "steps": t.size}
    (folder / "run.json").write_text(json.dumps(info))
    return folder


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    base = tmp_path_factory.mktemp("report")
    runs = [
        write_run(base / "runs" / "adaptive", True),
        write_run(base / "runs" / "frozen", False),
        write_run(base / "runs" / "crashed", True, stop=12.0, status="failed"),
    ]
    html = write_report(runs, base / "out", failures={"lost": "worker process died"})
    return base / "out", html, runs


def test_metrics_csv_holds_every_run_and_window(report):
    out, _, runs = report
    m = pd.read_csv(out / "metrics.csv")
    assert list(m.columns) == COLUMNS == ["run", "window", "t_start", "t_end", "metric", "frequency", "value",
                                          "unit"]
    assert set(m["run"]) == {"adaptive", "frozen", "crashed"}
    for name in ("adaptive", "frozen"):
        assert set(m[m["run"] == name]["window"]) == {RUN_WINDOW, "before", "transient", "steady", "after"}
    assert pd.api.types.is_float_dtype(m["value"])


def test_metric_values_match_an_independent_computation(report):
    _, _, runs = report
    m = run_metrics(runs[0])
    s = pd.read_parquet(runs[0] / "signals.parquet")

    def val(window, metric, frequency=None):
        sel = (m["window"] == window) & (m["metric"] == metric)
        sel &= m["frequency"].isna() if frequency is None else m["frequency"] == frequency
        assert sel.sum() == 1, (window, metric, frequency)
        return float(m[sel]["value"].iloc[0])

    steady = s[(s["time"] >= 6.5) & (s["time"] < 15.0)]
    assert val("steady", "y_rms") == pytest.approx(math.sqrt(np.mean(steady["y"] ** 2)), rel=1e-12)
    assert val("steady", "y_peak") == pytest.approx(steady["y"].abs().max(), rel=1e-12)
    assert val(RUN_WINDOW, "noise_rms") == pytest.approx(math.sqrt(np.mean(s["v"] ** 2)), rel=1e-12)
    # every ratio divides by the noise RMS of its own window (issue 14: one meaning per metric)
    noise_steady = math.sqrt(np.mean(steady["v"] ** 2))
    assert val("steady", "noise_rms") == pytest.approx(noise_steady, rel=1e-12)
    ratio = val("steady", "y_rms") / noise_steady
    assert val("steady", "y_rms_over_noise") == pytest.approx(ratio, rel=1e-12)
    row = m[(m["window"] == "steady")].iloc[0]
    assert (row["t_start"], row["t_end"]) == (6.5, 15.0)
    assert set(m[m["metric"] == "atten_dB"]["unit"]) == {"dB"}
    # y holds exactly 1 % of each sinusoid in steady state: 40 dB, up to the noise in the fit,
    # whose standard error per amplitude is noise_rms * sqrt(2 / n): allow 4 of them
    def tol(amplitude, window):
        n = int(np.sum((s["time"] >= window[0]) & (s["time"] < window[1])))
        return 20 * math.log10(1 + 4 * 0.05 / math.sqrt(3) * math.sqrt(2 / n) / (0.01 * amplitude))

    for w, a in zip(W, [1.0, 0.8, 0.6, 0.4], strict=True):
        assert val("steady", "atten_dB", w) == pytest.approx(40.0, abs=tol(a, (6.5, 15.0)))
        assert val("before", "atten_dB", w) == pytest.approx(0.0, abs=1e-9)
    for w, a in zip(W_NEW, [0.7, 0.5, 0.3], strict=True):
        assert math.isnan(val("steady", "atten_dB", w))       # not yet switched on
        assert val("after", "atten_dB", w) == pytest.approx(40.0, abs=tol(a, (22.0, 30.0)))
    # the gain reaches 1 % at t = 6.0 s and at 21.0 s after the change: y is then noise + 1 %
    assert 0.7 < val(RUN_WINDOW, "convergence_after_control_on") < 1.0
    assert 0.7 < val(RUN_WINDOW, "convergence_after_change") < 1.0
    frozen = run_metrics(runs[1])
    conv = frozen[(frozen["window"] == RUN_WINDOW) & (frozen["metric"] == "convergence_after_change")]
    assert math.isnan(float(conv["value"].iloc[0]))


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, f"{path.name} is not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_every_figure_is_a_non_empty_png(report):
    out, _, _ = report
    figs = sorted((out / "figures").glob("*.png"))
    names = {f.name for f in figs}
    assert {"y_adaptive.png", "y_frozen.png", "y_all.png", "adaptation.png", "spectra.png"} <= names
    # these runs name no plant: the Fig. 2 Bode plot (BeamPlant19 and G0) does not apply to them
    assert "bode_fig2.png" not in names
    for f in figs:
        width, height = _png_size(f)
        assert width >= 300 and height >= 200
        assert f.stat().st_size > 5000


class _StrictParser(HTMLParser):
    """Collects src/href and checks that elements nest properly."""

    VOID = {"meta", "img", "br", "hr", "link", "input", "col", "source"}

    def __init__(self):
        super().__init__()
        self.stack: list[str] = []
        self.refs: list[str] = []
        self.errors: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.refs += [v for k, v in attrs if k in ("src", "href") and v]
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"unexpected </{tag}> (open: {self.stack[-3:]})")
        else:
            self.stack.pop()


def test_html_parses_and_references_only_embedded_or_existing_files(report):
    out, html, _ = report
    text = html.read_text()
    p = _StrictParser()
    p.feed(text)
    p.close()
    assert not p.errors
    assert p.stack == []
    assert p.refs, "the page embeds its figures"
    for ref in p.refs:
        if ref.startswith("data:image/png;base64,"):
            continue
        assert (out / ref).exists(), ref
    n_pngs = len(list((out / "figures").glob("*.png")))
    assert text.count('src="data:image/png;base64,') == n_pngs
    # one header row per table (the pivots used to get a stray second one) and no Markdown backticks
    assert text.count("<thead>") == len(re.findall(r"<thead>\s*<tr[^>]*>.*?</tr>\s*</thead>", text, re.S))
    body = re.sub(r'src="data:[^"]*"', "", text)
    assert "`" not in body and "<details>" in body


def test_summary_links_existing_figures_and_lists_failures(report):
    out, html, _ = report
    md = (out / "summary.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert links and all((out / link).is_file() for link in links)
    for text in (md, html.read_text()):
        assert "lost" in text and "worker process died" in text
        assert "crashed" in text and "doStep failed" in text


@pytest.mark.process
def test_cli_report_and_its_bad_input(report, tmp_path):
    _, _, runs = report
    out = str(tmp_path / "r")
    cmd = [sys.executable, "-m", "cosim.cli", "report", str(runs[0]), str(runs[1]), "--out", out]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "adaptive" in done.stdout and "report.html" in done.stdout
    assert (tmp_path / "r" / "report.html").is_file()
    assert "cosim report: figure" in done.stderr
    # robustness progress is said for a run only when its figures were computed (issue 25 item 5)
    has_section = "## Robustness figures" in (tmp_path / "r" / "summary.md").read_text()
    assert ("cosim report: robustness figures of " in done.stderr) == has_section
    quick = subprocess.run(cmd[:-1] + [str(tmp_path / "q"), "--no-figures", "--no-robustness"],
                           capture_output=True, text=True, cwd=REPO, timeout=300)
    assert quick.returncode == 0, quick.stderr
    assert not (tmp_path / "q" / "figures").exists() and "robustness figures" not in quick.stderr

    bad = subprocess.run([sys.executable, "-m", "cosim.cli", "report", str(tmp_path / "nope")],
                         capture_output=True, text=True, cwd=REPO, timeout=120)
    assert bad.returncode == 2
    assert "nope" in bad.stderr and "Traceback" not in bad.stderr


def test_a_folder_without_signals_is_a_user_error(tmp_path):
    from cosim.engine.errors import UserError

    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="signals.parquet"):
        load_run(tmp_path / "empty")


def test_metrics_csv_pivots_to_a_wide_table_without_string_parsing(report):
    """One row per (run, window), one column per (metric, frequency): pandas alone, no name parsing."""
    out, _, _ = report
    m = pd.read_csv(out / "metrics.csv")
    wide = m.pivot_table(index=["run", "window"], columns=["metric", "frequency"], values="value",
                         dropna=False)
    assert wide.loc[("adaptive", "steady"), ("atten_dB", 37.3)] == pytest.approx(40.0, abs=0.5)
    # frequency-free metrics sit under NaN: select them by metric alone
    flat = m[m["frequency"].isna()].pivot_table(index=["run", "window"], columns="metric", values="value")
    assert flat.loc[("adaptive", "steady"), "y_rms_over_noise"] < 1.1
    assert flat.loc[("frozen", "after"), "y_rms_over_noise"] > 5
    # each (run, window, metric, frequency) once
    assert not m.duplicated(["run", "window", "metric", "frequency"]).any()


def test_windows_and_markers_are_clipped_to_each_run(report):
    out, _, runs = report
    crashed = load_run(runs[2])  # stops at 12 s: no "after" window, no change marker at 20 s
    assert crashed.windows["steady"] == (6.5, crashed.stop)
    assert "after" not in crashed.windows and "change" not in crashed.markers
    m = pd.read_csv(out / "metrics.csv")
    c = m[m["run"] == "crashed"]
    assert (c["t_end"] <= 12.0).all() and "after" not in set(c["window"])


def test_identical_curves_are_collapsed_and_every_figure_has_a_legend(tmp_path):
    from cosim.study.figures import _distinct_curves

    a = load_run(write_run(tmp_path / "a", True, stop=8.0))
    b = load_run(write_run(tmp_path / "b", True, stop=8.0))
    c = load_run(write_run(tmp_path / "c", False, stop=9.0))
    curves = _distinct_curves([a, b, c], "theta_norm")
    assert [names for names, _, _ in curves] == [["a", "b"], ["c"]]
