"""The sweep file: parsing, validation messages, and expansion into run points.

Expansion is checked against independent computations: the grid against a
set of all combinations, the random axis against numpy's PCG64 drawn here.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cosim.engine.errors import UserError
from cosim.study.sweep import Sweep, load_sweep

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"


def _sweep(**d) -> Sweep:
    d.setdefault("base", "paper_fig5.toml")
    return Sweep.from_dict(d, source="test.toml", root=SCEN)


def test_grid_is_the_cartesian_product_first_axis_slowest():
    sw = _sweep(
        grid={"ctrl.N": [10, 25, 50], "ctrl.lam": [300.0, 600.0]},
        seeds={"key": "dist.seed", "values": [4, 5]},
    )
    pts = sw.points()
    assert len(pts) == 3 * 2 * 2
    combos = {(p["ctrl.N"], p["ctrl.lam"], p["dist.seed"]) for p in pts}
    assert combos == {(n, lam, s) for n in (10, 25, 50) for lam in (300.0, 600.0) for s in (4, 5)}
    assert [p["ctrl.N"] for p in pts[:4]] == [10] * 4  # first axis varies slowest
    assert [p["dist.seed"] for p in pts[:4]] == [4, 5, 4, 5]  # last axis fastest
    assert sw.parameters == ["ctrl.N", "ctrl.lam", "dist.seed"]


def test_zip_steps_lists_together_and_repetitions_make_seeds():
    sw = _sweep(
        zip=[{"dist.omega_1": [37.3, 41.0, 45.0], "dist.a_1": [1.0, 0.8, 0.6]}],
        seeds={"key": "dist.seed", "repetitions": 2, "first": 7},
    )
    pts = sw.points()
    assert [(p["dist.omega_1"], p["dist.a_1"], p["dist.seed"]) for p in pts] == [
        (37.3, 1.0, 7),
        (37.3, 1.0, 8),
        (41.0, 0.8, 7),
        (41.0, 0.8, 8),
        (45.0, 0.6, 7),
        (45.0, 0.6, 8),
    ]


def test_random_samples_are_seeded_and_match_numpy():
    r = {
        "samples": 5,
        "seed": 3,
        "ctrl.delta0": {"log_uniform": [1e-3, 1e-1]},
        "dist.v0": {"uniform": [0.0, 0.1]},
        "ctrl.N": {"choice": [10, 25, 50]},
        "ctrl.M": {"int_uniform": [2, 4]},
    }
    a, b = _sweep(random=[r]).points(), _sweep(random=[r]).points()
    assert a == b  # same seed, same draw
    rng = np.random.Generator(np.random.PCG64(3))
    for p in a:
        u = rng.random(4)
        assert p["ctrl.delta0"] == pytest.approx(1e-3 * 100 ** u[0], rel=1e-12)
        assert p["dist.v0"] == pytest.approx(0.1 * u[1], rel=1e-12)
        assert p["ctrl.N"] == (10, 25, 50)[int(u[2] * 3)]
        assert p["ctrl.M"] == 2 + math.floor(u[3] * 3)
    other = _sweep(random=[{**r, "seed": 4}]).points()
    assert other != a


@pytest.mark.parametrize(
    ("d", "needle"),
    [
        ({"grdi": {"ctrl.N": [1]}}, "did you mean 'grid'"),
        ({"grid": {"N": [1, 2]}}, "[grid] key 'N'"),
        ({"grid": {"ctrl.N": []}}, "[grid] 'ctrl.N': need a non-empty list"),
        ({"zip": [{"ctrl.N": [1, 2], "ctrl.lam": [1.0]}]}, "[zip #1]: lists must have equal lengths"),
        (
            {"random": [{"samples": 2, "seed": 1, "ctrl.lam": {"normal": [0, 1]}}]},
            "unknown distribution 'normal'",
        ),
        ({"random": [{"samples": 2, "seed": 1, "ctrl.lam": {"log_uniform": [0.0, 1.0]}}]}, "0 < low"),
        ({"random": [{"samples": 2, "ctrl.lam": {"uniform": [0.0, 1.0]}}]}, "'seed' must be"),
        ({"grid": {"ctrl.N": [1, 2]}, "zip": [{"ctrl.N": [3, 4]}]}, "swept twice"),
        ({"seeds": {"key": "dist.seed", "values": [1, 1]}}, "values repeat"),
        ({"base": "nope.toml"}, "nope.toml not found"),
    ],
)
def test_bad_sweep_files_name_the_table_and_key(d, needle):
    with pytest.raises(UserError) as exc:
        _sweep(**d)
    assert needle in str(exc.value)
    assert str(exc.value).startswith("test.toml")


def test_shipped_sweeps_parse(tmp_path):
    small = load_sweep(SCEN / "sweep_small.toml")
    assert len(small.points()) == 8
    assert small.base == SCEN / "paper_fig5.toml"
    big = load_sweep(SCEN / "sweep_parameters.toml")
    assert {"ctrl.N", "ctrl.lam", "ctrl.delta0", "dist.v0"} <= set(big.parameters)
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "x.toml"\n[grid\n')
    with pytest.raises(UserError, match="not valid TOML"):
        load_sweep(bad)
