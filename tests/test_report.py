"""The report itself, on run folders written here in the run-folder format of ARCHITECTURE.md.

The signals are synthetic with known content (so the numbers can be checked independently);
the paper's real runs are checked in tests/test_paper.py.
"""

from __future__ import annotations

import importlib.util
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

from cosim.study.report import RUN_WINDOW, attenuation_metric, load_run, run_metrics, write_report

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
    assert list(m.columns) == ["run", "window", "metric", "value"]
    assert set(m["run"]) == {"adaptive", "frozen", "crashed"}
    for name in ("adaptive", "frozen"):
        assert set(m[m["run"] == name]["window"]) == {RUN_WINDOW, "before", "transient", "steady", "after"}
    assert pd.api.types.is_float_dtype(m["value"])


def test_metric_values_match_an_independent_computation(report):
    _, _, runs = report
    m = run_metrics(runs[0])
    s = pd.read_parquet(runs[0] / "signals.parquet")

    def val(window, metric):
        return float(m[(m["window"] == window) & (m["metric"] == metric)]["value"].iloc[0])

    steady = s[(s["time"] >= 6.5) & (s["time"] < 15.0)]
    assert val("steady", "y_rms") == pytest.approx(math.sqrt(np.mean(steady["y"] ** 2)), rel=1e-12)
    assert val("steady", "y_peak") == pytest.approx(steady["y"].abs().max(), rel=1e-12)
    assert val(RUN_WINDOW, "noise_rms") == pytest.approx(math.sqrt(np.mean(s["v"] ** 2)), rel=1e-12)
    # y holds exactly 1 % of each sinusoid in steady state: 40 dB, up to the noise in the fit,
    # whose standard error per amplitude is noise_rms * sqrt(2 / n): allow 4 of them
    def tol(amplitude, window):
        n = int(np.sum((s["time"] >= window[0]) & (s["time"] < window[1])))
        return 20 * math.log10(1 + 4 * 0.05 / math.sqrt(3) * math.sqrt(2 / n) / (0.01 * amplitude))

    for w, a in zip(W, [1.0, 0.8, 0.6, 0.4], strict=True):
        assert val("steady", attenuation_metric(w)) == pytest.approx(40.0, abs=tol(a, (6.5, 15.0)))
        assert val("before", attenuation_metric(w)) == pytest.approx(0.0, abs=1e-9)
    for w, a in zip(W_NEW, [0.7, 0.5, 0.3], strict=True):
        assert math.isnan(val("steady", attenuation_metric(w)))       # not yet switched on
        assert val("after", attenuation_metric(w)) == pytest.approx(40.0, abs=tol(a, (22.0, 30.0)))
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
    if importlib.util.find_spec("fmus.bode") is not None:
        assert "bode_fig2.png" in names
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


def test_summary_links_existing_figures_and_lists_failures(report):
    out, html, _ = report
    md = (out / "summary.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert links and all((out / link).is_file() for link in links)
    for text in (md, html.read_text()):
        assert "lost" in text and "worker process died" in text
        assert "crashed" in text and "doStep failed" in text


def test_cli_report_and_its_bad_input(report, tmp_path):
    _, _, runs = report
    out = str(tmp_path / "r")
    cmd = [sys.executable, "-m", "cosim.cli", "report", str(runs[0]), str(runs[1]), "--out", out]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "adaptive" in done.stdout and "report.html" in done.stdout
    assert (tmp_path / "r" / "report.html").is_file()

    bad = subprocess.run([sys.executable, "-m", "cosim.cli", "report", str(tmp_path / "nope")],
                         capture_output=True, text=True, cwd=REPO, timeout=120)
    assert bad.returncode == 2
    assert "nope" in bad.stderr and "Traceback" not in bad.stderr


def test_a_folder_without_signals_is_a_user_error(tmp_path):
    from cosim.engine.errors import UserError

    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="signals.parquet"):
        load_run(tmp_path / "empty")
