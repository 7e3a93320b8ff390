"""The sweep's SVG figures draw what the table holds (in-process: a made-up table, no runs).

``cosim.study.sweep.plots`` writes its figures through ``cosim.study.sweep.svg`` (no matplotlib,
issue 22); every line's data is read back from the SVG and compared with medians computed
here with numpy, independently of the pandas grouping the figures use.
"""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from cosim.study.sweep import svg
from cosim.study.sweep.plots import make_sweep_figures, write_sweep_report

SVG = "{http://www.w3.org/2000/svg}"


def _table() -> pd.DataFrame:
    rows = []
    for i, (n, lam, seed) in enumerate((n, lam, seed) for n in (10, 20, 50) for lam in (100.0, 3000.0)
                                       for seed in (1, 2)):
        rows.append({"run": i, "ctrl.N": n, "ctrl.lam": lam, "dist.seed": seed, "status": "ok",
                     "message": "", "wall_time": 0.1,
                     "y_rms@steady": 1.0 + 0.01 * n + 1e-4 * lam + 0.001 * seed,
                     "cond19_lhs@run": 10.0 ** (n / 10.0) * seed})
    rows[-1]["status"] = "failed"  # not plotted
    rows[-1]["y_rms@steady"] = np.nan
    return pd.DataFrame(rows)


def test_each_line_is_the_median_of_its_runs(tmp_path):
    table = _table()
    figs = make_sweep_figures(table, ["ctrl.N", "ctrl.lam", "dist.seed"], tmp_path,
                              ["y_rms@steady"], seed_key="dist.seed")
    assert [p.name for p, _ in figs] == ["sweep_y_rms_steady.svg", "sweep_cond19_lhs_run.svg"]
    text = figs[0][0].read_text()
    ET.fromstring(text)  # well-formed XML
    lines = svg.data_points(text)
    ok = table[table["status"] == "ok"]
    expected = []
    for x, hue in (("ctrl.N", "ctrl.lam"), ("ctrl.lam", "ctrl.N")):  # panel by panel, line by line
        for h in sorted(ok[hue].unique()):
            part = ok[ok[hue] == h]
            xs = sorted(part[x].unique())
            expected.append([(float(v), float(np.median(part[part[x] == v]["y_rms@steady"]))) for v in xs])
    assert len(lines) == len(expected) == 5
    for got, want in zip(lines, expected, strict=True):
        assert np.allclose(got, want, rtol=0, atol=1e-15)


def test_condition_19_on_a_log_axis_with_its_limit(tmp_path):
    table = _table()
    (path, _), = [f for f in make_sweep_figures(table, ["ctrl.N", "ctrl.lam", "dist.seed"], tmp_path,
                                                ["cond19_lhs@run"], seed_key="dist.seed")]
    root = ET.fromstring(path.read_text())
    labels = [t.text for t in root.iter(f"{SVG}text")]
    assert "(19) holds below 1" in labels
    # 1e1 .. 1e5 spans decades: a log axis, ticks at powers of ten
    assert {"10", "100", "1000", "1e4"} <= set(labels)
    dashed = [e for e in root.iter(f"{SVG}line") if e.get("stroke-dasharray")]
    assert dashed  # the limit line of condition (19)


def test_report_holds_the_figures_inline(tmp_path):
    table = _table()
    sweep = SimpleNamespace(name="t", source="t.toml", base="b.toml", axes=[],
                            parameters=["ctrl.N", "ctrl.lam", "dist.seed"],
                            report={"metrics": ["y_rms@steady"]})
    sweep.axes = [SimpleNamespace(table="seeds", keys=["dist.seed"])]
    page = write_sweep_report(table, sweep, tmp_path).read_text()
    assert page.count("<svg ") == 2 and page.count("</svg>") == 2
    assert sorted(p.name for p in (tmp_path / "figures").iterdir()) == [
        "sweep_cond19_lhs_run.svg", "sweep_y_rms_steady.svg"]


def test_axis_ticks_cover_the_data():
    ax = svg._axis([0.013, 0.097], log=False)
    assert ax.lo < 0.013 and ax.hi > 0.097 and len(ax.ticks) >= 3
    assert all(ax.lo <= t <= ax.hi for t in ax.ticks)
    flat = svg._axis([5.0, 5.0], log=False)  # one value: a span around it
    assert flat.lo < 5.0 < flat.hi
    short = svg._axis([2.0, 7.0], log=True)  # less than a decade: 1-2-5 ticks
    assert short.ticks == [2.0, 5.0]


@pytest.mark.process
def test_a_sweep_report_imports_no_matplotlib(tmp_path):
    """In a fresh interpreter (this one may have imported it for other tests)."""
    code = (
        "import sys, tests.test_sweep_svg as t; from types import SimpleNamespace as N\n"
        "from cosim.study.sweep.plots import write_sweep_report\n"
        f"write_sweep_report(t._table(), N(name='t', source='s', base='b', parameters=['ctrl.N', 'ctrl.lam',"
        f" 'dist.seed'], axes=[N(table='seeds', keys=['dist.seed'])], report={{}}), __import__('pathlib')"
        f".Path({str(tmp_path)!r}))\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('matplotlib', 'PIL')))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         cwd=__import__("pathlib").Path(__file__).resolve().parents[1])
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"
    assert list((tmp_path / "figures").glob("*.svg"))
