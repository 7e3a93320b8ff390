"""Per-axis disturbances for the two-axis plant: two Disturbance FMU instances (issue 17, item 2).

Independent axes: different seeds give uncorrelated noises.  Correlated axes: the same seed gives
the same noise sequence on both (fully correlated); partial correlation is a Sum block of a shared
and a per-axis instance (documented in scenarios/two_axis_decentralized.toml).
"""

from __future__ import annotations

import numpy as np

from cosim import fmus

H = 1e-4


def noise(open_fmu, name: str, seed: int, n: int = 20000) -> np.ndarray:
    inst = open_fmu(fmus.fmu_path("Disturbance", 2), name=name, parameters={"v0": 0.05, "seed": seed})
    v = np.empty(n)
    for k in range(n):
        v[k] = inst.get("v")[0]
        inst.step(k * H, H)
    return v


def test_two_instances_with_different_seeds_are_uncorrelated(open_fmu):
    vx, vy = noise(open_fmu, "dist_x", 1), noise(open_fmu, "dist_y", 2)
    r = np.corrcoef(vx, vy)[0, 1]
    assert abs(r) < 4 / np.sqrt(len(vx)), r        # 4 sigma of the sample correlation of independent noise
    assert abs(np.std(vx) - 0.05 / np.sqrt(3)) < 1e-3 and abs(np.std(vy) - 0.05 / np.sqrt(3)) < 1e-3


def test_the_same_seed_gives_fully_correlated_noise(open_fmu):
    np.testing.assert_array_equal(noise(open_fmu, "a", 7), noise(open_fmu, "b", 7))
