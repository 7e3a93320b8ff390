"""Robustness figures of a run: the theta* design of eq. (7) and the checks of eqs. (3)-(9), (19).

For a run whose plant and nominal model are ours (``fmus.plants``) and whose
controller is adaptive or a theta* design, :func:`robustness_of` computes
``controller.robustness.robustness_table`` for the theta* that run describes
(a convex design of a few seconds, cached per plant/G0/design).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from cosim.study.metrics import Run, _block_kind, _components


@dataclass
class Robustness:
    """The robustness figures of one (plant, G0, theta) combination and the runs it describes."""

    key: tuple
    label: str
    table: pd.DataFrame
    runs: list[str] = field(default_factory=list)


_ROBUSTNESS_CACHE: dict[tuple, Robustness] = {}


def _robustness_inputs(run: Run) -> tuple | None:
    """(plant, G0, controller kind, N, lam, frequencies, v0, h) when the figures are computable, else None.

    Computable means: the plant is one of ours (``fmus.plants.PLANTS``, so G is
    known exactly) and so is the controller's G0.  The frequencies are the
    controller's design frequencies (theta* block) or, for an adaptive
    controller, the disturbance frequencies present from the start: the theta*
    whose existence Theorem 2 assumes.
    """
    from cosim.fmus import plants  # noqa: PLC0415

    scenario = run.info.get("scenario", {}) or {}
    comps = _components(scenario)
    plant = next((c.get("fmu") for c in comps.values() if c.get("fmu") in plants.PLANTS), None)
    ctrl = next((c for c in comps.values() if _block_kind(c).endswith("Controller")), None)
    if plant is None or ctrl is None:
        return None
    kind = _block_kind(ctrl).rpartition(":")[2]
    params = ctrl.get("parameters", {}) or {}
    g0 = params.get("G0", "NominalPlant3")
    if g0 not in plants.PLANTS or kind not in ("AdaptiveController", "FixedController"):
        return None
    dist = next((c for c in comps.values() if _block_kind(c) == "Disturbance"), {})
    dp = dist.get("parameters", {}) or {}
    on = run.markers.get("control_on", 0.0)
    if kind == "FixedController":
        freqs = tuple(float(w) for w in params.get("omegas", ()))
    else:
        freqs = tuple(sorted(
            float(v) for k, v in dp.items()
            if k.startswith("omega_") and float(dp.get("a_" + k[6:], 0.0)) != 0.0
            and float(dp.get("t_on_" + k[6:], 0.0)) <= on
        ))
    if not freqs:
        return None
    h = float((scenario.get("run", {}) or {}).get("step", 1e-4))
    return (plant, g0, kind, int(params.get("N", 50)), params.get("lam"), params.get("rho"), freqs,
            float(dp.get("v0", 0.0)), h)


def robustness_of(run: Run) -> Robustness | None:
    """Robustness figures (``controller.robustness.robustness_table``) for a run, or None.

    For a theta* controller (``FixedController`` with ``omegas``) they describe
    the controller that ran.  For an adaptive run they describe the reference
    theta* of the run's initial frequencies (the final theta-hat is not in the
    run folder, which records |theta-hat| only).  Cached: runs that share plant,
    G0 and design share one computation (a convex program of a few seconds).
    """
    key = _robustness_inputs(run)
    if key is None:
        return None
    if key not in _ROBUSTNESS_CACHE:
        plant, g0, kind, N, lam, rho, freqs, v0, h = key
        table, shift = _robustness_table(plant, g0, N, lam, rho, freqs, v0, h)
        design = (f"eq. (7) design for w = {', '.join(f'{w:g}' for w in freqs)} rad/s, N = {N}; "
                  f"plant {plant}, G0 = {g0}; continuous-time figures")
        if kind == "FixedController":
            label = (f"theta* of this controller: {design} (the run uses theta* moved onto the sampled "
                     f"loop's constraints at h = {h:g} s, |dtheta|/|theta| = {shift:.2g})")
        else:
            label = (f"reference theta* whose existence Theorem 2 assumes (not the run's final theta-hat, "
                     f"which the run folder does not hold): {design}")
        _ROBUSTNESS_CACHE[key] = Robustness(key, label, table)
    return _ROBUSTNESS_CACHE[key]


@functools.lru_cache(maxsize=16)
def _robustness_table(plant, g0, N, lam, rho, freqs, v0, h) -> tuple[pd.DataFrame, float]:
    """theta* design (``controller.design.FixedController``) and its table, shared by the runs needing it."""
    import warnings  # noqa: PLC0415

    from cosim.controller.design import FixedController  # noqa: PLC0415
    from cosim.controller.robustness import robustness_table  # noqa: PLC0415
    from cosim.controller.sections import cascade_abcd  # noqa: PLC0415
    from cosim.fmus import plants  # noqa: PLC0415

    # the cascades as arrays (the matrices plants.cascade wraps): no python-control in a report
    G0 = cascade_abcd(plants.PLANTS[g0]())
    G = cascade_abcd(plants.PLANTS[plant]())
    kw = {} if lam is None else {"lam": lam}
    if rho is not None:
        kw.update(G=G, rho=rho)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # solver's "may be inaccurate": the table re-checks the result
        ctrl = FixedController(G0, h, omegas=list(freqs), N=N, **kw)
        # continuous-time figures of the continuous design (the sampled theta differs by O(w h))
        table = robustness_table(G0, G, ctrl.design, omegas=list(freqs), v0=v0)
    shift = np.linalg.norm(ctrl.theta - ctrl.design.theta) / np.linalg.norm(ctrl.design.theta)
    return table, float(shift)


#: (equation, quantity) of ``controller.robustness.robustness_table`` -> the metric's plain name
METRIC_NAMES = {
    ("(1)", "max |Delta_m(jw)|"): "Dm_max",
    ("(3)/(8)", "||G0 K Delta_m||_inf"): "G0KDm_inf",
    ("(4)", "max |S(jw)|"): "S_peak",
    ("(4)", "max |S(jw_i)|"): "S_at_w_i",
    ("LTI loop", "max Re(closed-loop pole)"): "cl_pole_re_max",
    ("(9)", "||S||_1 v0 (bound on limsup |y|)"): "bound9",
    ("(19)", "theta_bar_max ||tau0 alpha||_1 ||G0 Delta_m||_1"): "cond19_lhs",
}
#: the robustness metrics by plain name -> what they are (for tables and the sweep's plots)
DESCRIPTIONS = {v: f"{eq} {q}" for (eq, q), v in METRIC_NAMES.items()}


def metric_name(equation: str, quantity: str) -> str:
    """The plain metric name of a robustness-table row (``G0KDm_inf`` for eq. (3)/(8), ...)."""
    return METRIC_NAMES.get((equation, quantity), f"robust {equation} {quantity}")


def robustness_metrics(rob: Robustness) -> dict[str, float]:
    """The table's values as metrics with plain names (:data:`METRIC_NAMES`)."""
    return {metric_name(r.equation, r.quantity): float(r.value) for r in rob.table.itertuples()}

