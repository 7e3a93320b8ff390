"""The coupled two-axis controller as a block of the engine: ``CoupledAdaptiveController``.

Inputs ``y_x``, ``y_y`` (the measured outputs of both axes), outputs ``u_x``,
``u_y``, no direct feedthrough (u is computed from past z, as in the SISO
controller).  Every ``signal_names`` entry of ``controller.mimo`` (z_x, eps_y,
theta_norm_x, lambda_min_P, ...) can be recorded.  The decentralized
alternative needs no block of its own: one ``AdaptiveController`` per axis.

Scenario parameters: ``G0`` is the one-axis nominal model (a plant name, a model
JSON file or ``"identified"``, as for ``AdaptiveController``); ``coupling`` is
the controller's model of the input cross-coupling c, so that its 2 x 2 G0 is
diag(G0, G0) [[1, c], [c, 1]] (``fmus.plants.G0_2x2`` for the nominal G0).  Or
``G0`` is a 2 x 2 model JSON as ``cosim identify`` writes for two inputs and
outputs (``model2x2.json``: one fitted model per channel, coupling included).
The other parameters are those of ``controller.mimo.CoupledAdaptiveController``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from cosim.controller.mimo import CommonFactor, CoupledAdaptiveController
from cosim.engine.errors import UserError
from cosim.engine.model.blocks import EVENT_METHODS, call_with_params
from cosim.fmus import plants
from cosim.study.controllers import resolve_G0_abcd

KIND = "CoupledAdaptiveController"


class CoupledControllerBlock:
    """``controller.mimo.CoupledAdaptiveController`` behind the block protocol (two in, two out)."""

    inputs = ("y_x", "y_y")
    outputs = ("u_x", "u_y")
    feedthrough: dict[str, tuple[str, ...]] = {}

    def __init__(self, ctrl: CoupledAdaptiveController) -> None:
        self.ctrl = ctrl
        self.signal_names = tuple(ctrl.signal_names)
        self.signal_values = ctrl.signal_values

    def output(self, t: float, u: list[float]) -> np.ndarray:
        """u_x, u_y of the coupled law at t.

        Parameters
        ----------
        t : float
            Time (s).
        u : list of float
            y_x, y_y (not needed: no feedthrough).
        """
        return self.ctrl.output(t)

    def update(self, t: float, u: list[float]) -> None:
        """One step of the coupled law with the measured y_x, y_y.

        Parameters
        ----------
        t : float
            Time (s).
        u : list of float
            y_x, y_y.
        """
        self.ctrl.update(t, u)

    def native_block(self) -> tuple[int, int, int, int, int]:
        """The vector native block (out, upd, handle, n_in, n_out) of the C law: out(handle, t, y[2])
        writes (u_x, u_y), upd(handle, u[2]) takes (y_x, y_y); see ``controller.mimo``."""
        return self.ctrl.native_block()

    def __getattr__(self, name: str) -> Any:
        # scenario events (freeze, unfreeze, enable, disable) go straight to the controller
        if name in EVENT_METHODS:
            return getattr(self.ctrl, name)
        raise AttributeError(name)


def scenario_parameters(G0: str = "NominalPlant3", coupling: float | None = None, N: int = 50,
                        lam: float = 300.0, delta0: float = 0.01, P0: Any = 1e6, theta_max: float = 1e3,
                        u_max: Any = np.inf,
                        p_min: float = 1e-6, t_on: float = 0.0, t_freeze: float | None = None,
                        monitor_every: int | None = None, tau0: Any = None, theta0: Any = None) -> None:
    """The block's scenario parameters (for the static checks of sweeps and validate)."""


def make_coupled_controller(params: dict[str, Any], h: float, base: Path, where: str,
                            context: dict[str, Any]) -> CoupledControllerBlock:
    """The factory registered for ``block = "CoupledAdaptiveController"``."""
    value = params.pop("G0", "NominalPlant3")
    c = params.pop("coupling", None)
    if c is not None and (not isinstance(c, (int, float)) or not np.isfinite(c)):
        raise UserError(f"{where} key 'parameters.coupling': must be a number (the model's c), got {c!r}.")
    model = _two_by_two_json(value, base)
    if model is not None:
        if c is not None:
            raise UserError(f"{where} key 'parameters.coupling': G0 {value!r} is a 2 x 2 model (the coupling "
                            "is in its entries); remove 'coupling'.")
        from cosim.study.identify_mimo import entries_from_json  # noqa: PLC0415 - pandas, the fit: not for a run

        G0 = entries_from_json(model, where)
    else:
        g0 = resolve_G0_abcd(value, base, where, context.get("identified"))   # arrays: no python-control
        # G0_ki = M_ki g0: the common-factor form of the law (one realization of g0, as the SISO
        # controller and the AdaptiveController2x2 FMU realize it)
        G0 = CommonFactor(g0, plants.coupling_matrix(float(c or 0.0)))
    for key in ("P0", "theta0", "u_max", "tau0"):
        if isinstance(params.get(key), list):
            params[key] = np.asarray(params[key], float)

    def build(**kw: Any) -> CoupledAdaptiveController:
        return CoupledAdaptiveController(G0, **kw)

    build.__signature__ = _signature()  # type: ignore[attr-defined]
    return CoupledControllerBlock(call_with_params(build, params, h, where, KIND))


def _two_by_two_json(value: Any, base: Path) -> dict[str, Any] | None:
    """The document of a 2 x 2 model JSON (``cosim identify`` with two inputs and outputs), else None."""
    if not isinstance(value, str) or not value.endswith(".json"):
        return None
    path = Path(value) if Path(value).is_absolute() else base / value
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return None               # resolve_G0_abcd reports a missing or malformed file
    return doc if isinstance(doc, dict) and "entries" in doc else None


def _signature():
    import inspect

    sig = inspect.signature(CoupledAdaptiveController)
    return sig.replace(parameters=[p for n, p in sig.parameters.items() if n != "G0"])

