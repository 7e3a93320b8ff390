"""Compare any runs: a vendor-style study (output recorded as `los`, 10 s, no paper events).

Two real runs of the vendor plant FMU (pythonfmu) under the adaptive controller with N = 10 and
N = 20, through the real CLI; then `cosim compare`, `cosim.study.compare.compare`, `cosim plot`,
`cosim export` and `cosim report` on them.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scenario_text import LOOP_CONNECTIONS

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "scenarios" / "thirdparty"))
from build import build_vendor_fmu  # noqa: E402


def vendor_scenario(fmu: Path, n: int) -> str:
    return textwrap.dedent(f"""
        [run]
        name = "vendor_n{n}"
        stop = 10.0
        step = 5e-4

        [components.plant]
        fmu = "{fmu}"
        inputs = {{ u = "cmd" }}
        outputs = {{ y = "los_x" }}

        [components.dist]
        fmu = "Disturbance"
        parameters = {{ omega_1 = 37.3, a_1 = 1.0, omega_2 = 111.9, a_2 = 0.5, v0 = 0.02, seed = 3 }}

        [components.meas]
        block = "Sum"

        [components.ctrl]
        block = "AdaptiveController"
        parameters = {{ N = {n}, t_on = 1.0 }}

        {LOOP_CONNECTIONS}

        [record]
        los = "meas.out"
        u = "ctrl.u"
        d = "dist.d"
    """)


def cosim(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=900)


@pytest.fixture(scope="module")
def vendor_runs(tmp_path_factory) -> list[Path]:
    base = tmp_path_factory.mktemp("vendor")
    fmu = build_vendor_fmu()
    runs = []
    for n in (10, 20):
        sc = base / f"vendor_n{n}.toml"
        sc.write_text(vendor_scenario(fmu, n))
        out = base / "runs" / f"n{n}"
        done = cosim("run", str(sc), "--out", str(out), "--no-progress")
        assert done.returncode == 0, done.stderr
        runs.append(out)
    return runs


@pytest.mark.process
def test_cosim_compare_of_a_vendor_study(vendor_runs, tmp_path):
    out = tmp_path / "cmp"
    done = cosim("compare", *map(str, vendor_runs), "--signal", "los", "--out", str(out))
    assert done.returncode == 0, done.stderr
    df = pd.read_csv(out / "compare.csv")
    assert list(df.columns) == ["run", "ctrl.N", "window", "t_start", "t_end", "metric", "frequency", "value",
                                "unit"]
    assert sorted(df["ctrl.N"].unique()) == [10, 20]
    assert df["value"].notna().sum() > 10
    steady = df[(df["window"] == "steady") & (df["metric"] == "y_rms")]
    assert len(steady) == 2 and (steady["value"] > 0).all()
    att = df[(df["window"] == "steady") & (df["metric"] == "atten_dB")]
    assert set(att["frequency"]) == {37.3, 111.9} and (att["value"] > 10).all()  # positive dB: rejected
    # windows derived from the scenario (control on at t_on = 1 s), inside the 10 s runs
    assert set(df["window"]) == {"before", "transient", "steady"}  # no "run" rows: they need the noise v
    assert (df["t_start"] >= 0).all() and (df["t_end"] <= 10.0 + 1e-9).all()
    assert not (out / "bode_fig2.png").exists() and (out / "overlay.png").stat().st_size > 5000
    md = (out / "compare.md").read_text()
    assert "ctrl.N" in md and "Window `steady`" in md
    # v was not recorded: one line says what is missing and how to name it
    warn = [ln for ln in done.stderr.splitlines() if ln.startswith("warning:")]
    assert len(warn) == 2 and all("no noise 'v'" in w and '[report] noise = "<alias>"' in w for w in warn)
    assert "cosim compare: computing the metrics" in done.stderr  # progress


@pytest.mark.process
def test_a_missing_output_name_says_how_to_name_it(vendor_runs, tmp_path):
    done = cosim("compare", *map(str, vendor_runs), "--out", str(tmp_path / "c"), "--no-figures")
    assert done.returncode == 0, done.stderr
    warn = [ln for ln in done.stderr.splitlines() if ln.startswith("warning:")]
    assert len(warn) == 2
    assert all("no output signal 'y'" in w and '[report] signal = "los"' in w for w in warn)


@pytest.mark.process
def test_compare_in_pandas(vendor_runs):
    from cosim.study.compare import CompareWarning, compare

    with pytest.warns(CompareWarning, match="no noise 'v'"):
        df = compare(vendor_runs, signal="los", windows=["2:6", "6:10"])
    assert set(df["window"]) == {"2:6", "6:10"}
    flat = df[df["frequency"].isna()]
    wide = flat.pivot_table(index="ctrl.N", columns=["window", "metric"], values="value")
    assert list(wide.index) == [10, 20]
    # the three-line path of the README, checked against a direct computation
    s = pd.read_parquet(vendor_runs[0] / "signals.parquet")
    late = s[(s["time"] >= 6.0) & (s["time"] < 10.0)]["los"]
    assert wide.loc[10, ("6:10", "y_rms")] == pytest.approx(float(np.sqrt(np.mean(late ** 2))), rel=1e-12)


@pytest.mark.process
def test_plot_and_export(vendor_runs, tmp_path):
    png = tmp_path / "p.png"
    done = cosim("plot", *map(str, vendor_runs), "--signals", "los,u", "--window", "0.5:3", "--out", str(png))
    assert done.returncode == 0, done.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    bad = cosim("plot", str(vendor_runs[0]), "--signals", "y")
    assert bad.returncode == 2 and "no run recorded 'y'" in bad.stderr and "los" in bad.stderr
    csv = tmp_path / "s.csv"
    done = cosim("export", str(vendor_runs[0]), "--csv", "--signals", "los", "--out", str(csv))
    assert done.returncode == 0, done.stderr
    back = pd.read_csv(csv)
    orig = pd.read_parquet(vendor_runs[0] / "signals.parquet")
    assert list(back.columns) == ["time", "los"]
    np.testing.assert_array_equal(back["los"].to_numpy(), orig["los"].to_numpy())  # %.17g round-trips


@pytest.mark.process
def test_report_of_a_vendor_study_has_no_paper_only_parts(vendor_runs, tmp_path):
    out = tmp_path / "rep"
    done = cosim("report", *map(str, vendor_runs), "--signal", "los", "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert not (out / "figures" / "bode_fig2.png").exists()
    html = (out / "report.html").read_text()
    assert "Robustness figures" not in html  # the plant is not ours: no theta* figures apply
    m = pd.read_csv(out / "metrics.csv")
    assert (m["t_end"] <= 10.0 + 1e-9).all() and "after" not in set(m["window"])
    assert "cosim report: figure" in done.stderr
    doc = json.loads((vendor_runs[0] / "run.json").read_text())
    assert doc["project"]["version"] and doc["blocks"] == {}  # provenance; no user blocks here


@pytest.mark.process
def test_8_overlay_labels_curves_by_what_differs_marks_events_and_hides_none(vendor_runs):
    """Issue 25 item 8: the compare overlay named curves ``n10: y`` (the folder), drew no event
    marker, and the last curve drawn hid the ones before it."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    from cosim.study.compare import differing_parameters, overlay_labels, run_parameters  # noqa: PLC0415
    from cosim.study.figures import draw_overlay  # noqa: PLC0415
    from cosim.study.metrics import load_run  # noqa: PLC0415

    runs = [load_run(p, signal="los") for p in vendor_runs]   # as `cosim compare --signal los`
    keys = differing_parameters([run_parameters(r) for r in runs])
    assert keys == ["ctrl.N"]
    labels = overlay_labels(runs, keys)
    assert labels == {"n10": "ctrl.N = 10", "n20": "ctrl.N = 20"}   # run names are the folders
    fig = draw_overlay(runs, ["y"], labels=labels)
    ax = fig.axes[0]
    curves = [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2]
    marks = [ln for ln in ax.get_lines()
             if len(ln.get_xdata()) == 2 and ln.get_xdata()[0] == ln.get_xdata()[1]]
    assert [c.get_label() for c in curves] == ["ctrl.N = 10: los", "ctrl.N = 20: los"]  # the output's alias
    assert [float(m.get_xdata()[0]) for m in marks] == [1.0]      # control on at t_on = 1 s
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "ctrl.N = 10: los" in legend and "ctrl.N = 20: los" in legend and "control on" in legend
    # the first curve is drawn on top and the later ones translucent and thinner, so none hides another
    assert curves[0].get_zorder() > curves[1].get_zorder()
    assert curves[1].get_alpha() < 1.0 and curves[1].get_linewidth() < curves[0].get_linewidth()
