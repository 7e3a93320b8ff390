"""The paper's controllers as blocks of the engine: ``AdaptiveController`` and ``FixedController``.

``ControllerBlock`` adapts ``controller.AdaptiveController`` (eqs. (15)-(18))
and ``controller.FixedController`` (theta* of eq. (7)) to the block protocol:
input ``y`` (the measured output), output ``u``, no direct feedthrough (eq.
(10): u is computed from z filtered by alpha(s), strictly causal in the
discrete loop).  ``G0`` in a scenario is a plant name of ``fmus.plants``, a
model JSON file, or ``"identified"`` (the model an ``[identify]`` table made).
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

import numpy as np

from cosim.controller.sections import Section, cascade_abcd
from cosim.engine.errors import UserError, missing_input
from cosim.engine.model import plugins
from cosim.engine.model.blocks import ScalarBlock, call_with_params
from cosim.engine.model.suggest import did_you_mean
from cosim.fmus import plants

#: Block kinds this module registers, and the controller class each wraps ("module:class": imported
#: when a scenario uses the kind, so the theta* design's cvxpy loads only for a FixedController).
CONTROLLERS = {
    "AdaptiveController": "cosim.controller.adaptive:AdaptiveController",
    "FixedController": "cosim.controller.design:FixedController",
}


class ControllerBlock(ScalarBlock):
    """A controller of ``controller`` as a block; every ``ctrl.signal_names`` entry can be recorded.

    The master copies ``ctrl.signal_values`` (updated in place) into the
    recording, so recording the controller's signals allocates nothing.
    """

    inputs = ("y",)
    outputs = ("u",)

    def __init__(self, ctrl: Any) -> None:
        self.ctrl = ctrl
        self.signal_names = tuple(ctrl.signal_names)
        self.output_scalar = ctrl.output
        self.update_scalar = ctrl.update

    @property
    def signal_values(self) -> np.ndarray:
        """The controller's internal signals (a float64 array updated in place; names in ``signal_names``)."""
        return self.ctrl.signal_values

    @property
    def settable(self) -> tuple[str, ...]:
        """The controller's parameters a ``set`` event may change (e.g. ``delta0``)."""
        return tuple(getattr(self.ctrl, "settable", ()))

    def set(self, name: str, value: float) -> None:
        """Change a settable parameter of the controller (a ``set`` event).

        Parameters
        ----------
        name : str
            The parameter (``delta0``, ``u_max``, ``tau0``, ``theta_max``, ``sigma``).
        value : float
            Its new value.
        """
        self.ctrl.set(name, value)
    def native_scalar(self) -> tuple[int, int, int]:
        """The controller's C law for the native run loop: (output function, update function, handle)."""
        return self.ctrl.native_functions()

    def freeze(self) -> None:
        """Stop adapting: theta keeps its value (Fig. 4)."""
        self.ctrl.freeze()

    def unfreeze(self) -> None:
        """Adapt again."""
        self.ctrl.unfreeze()

    def enable(self) -> None:
        """Switch the control on (u = K[y] from now on)."""
        self.ctrl.enable()

    def disable(self) -> None:
        """Switch the control off (u = 0)."""
        self.ctrl.disable()


def resolve_G0(value: Any, base: Path, where: str, identified: Path | None = None):
    """:func:`resolve_G0_abcd` as a python-control ``StateSpace``."""
    import control  # noqa: PLC0415 - for callers that want its object; the blocks use the arrays

    return control.ss(*resolve_G0_abcd(value, base, where, identified))


def resolve_G0_abcd(value: Any, base: Path, where: str, identified: Path | None = None):
    """A controller's nominal model G0 from a scenario value (eq. (20) by default), as (A, B, C, D).

    ``value`` is a name in ``fmus.plants.PLANTS``, a path to a model JSON file
    (``{"sections": [{"num": [...], "den": [...]}, ...]}``, relative to the
    scenario file) or ``"identified"`` (the model ``[identify]`` produced).
    """
    if value == "identified":
        if identified is None:
            raise UserError(
                f"{where} key 'parameters.G0': G0 = \"identified\" needs an [identify] table in the scenario."
            )
        value = str(identified)
    if not isinstance(value, str):
        raise UserError(
            f"{where} key 'parameters.G0': must be a plant name or a model JSON path, got {value!r}."
        )
    return cascade_abcd(resolve_G0_sections(value, base, where))


def resolve_G0_sections(value: str, base: Path, where: str) -> list[Section]:
    """G0 as its sections: a plant name of ``fmus.plants`` or a model JSON path (relative to ``base``).

    Parameters
    ----------
    value : str
        A plant name or a model JSON path.
    base : Path
        The folder a relative path is resolved against.
    where : str
        Start of the message.
    """
    if value in plants.PLANTS:
        return list(plants.PLANTS[value]())
    path = Path(value)
    if not path.is_absolute():
        path = base / path
    if not path.is_file():
        hint = did_you_mean(value, plants.PLANTS, False)
        if hint == "." and value.endswith(".json"):  # a path: say which one was tried
            raise UserError(f"{where} key 'parameters.G0': {missing_input('model JSON file', value, base)}")
        raise UserError(
            f"{where} key 'parameters.G0': {value!r} is neither a plant name "
            f"({', '.join(plants.PLANTS)}) nor an existing model JSON file "
            f"({(base / value).resolve()}){hint}"
        )
    try:
        doc = json.loads(path.read_text())
        sections = [
            Section(tuple(map(float, s["num"])), tuple(map(float, s["den"])), s.get("name", ""))
            for s in doc["sections"]
        ]
    except (ValueError, KeyError, TypeError) as exc:
        raise UserError(
            f"{where} key 'parameters.G0': model file {str(path)!r} is not a valid model JSON "
            f'({exc}); expected {{"sections": [{{"num": [...], "den": [...]}}, ...]}}.'
        ) from None
    return sections


#: AdaptiveController parameters the controller FMU has under the same name (cosim.fmus.controller_fmu)
_FMU_SCALARS = ("N", "lam", "delta0", "P0", "p_min", "theta_max", "sigma", "u_max", "t_on", "t_freeze",
                "tau0", "monitor_every", "reset_below")


def g0_fmu_parameters(G0: Any, base: Path, where: str, identified: Path | None) -> dict[str, Any]:
    """G0 (a plant name, a model JSON relative to ``base``, or ``"identified"``) as the controller FMU's
    section parameters ``G0_sections``, ``G0_order_k``, ``G0_num_k_j``, ``G0_den_k_j``.

    Parameters
    ----------
    G0 : str
        The scenario's value.
    base : Path
        The folder of the scenario file (a relative model JSON).
    where : str
        Start of the message.
    identified : Path or None
        The model ``[identify]`` wrote, if the scenario has one.
    """
    from cosim.fmus.controller_fmu import g0_parameters  # noqa: PLC0415

    if G0 == "identified":
        if identified is None:
            raise UserError(f"{where} key 'parameters.G0': G0 = \"identified\" needs an [identify] table "
                            "in the scenario.")
        G0 = str(identified)
    if not isinstance(G0, str):
        raise UserError(f"{where} key 'parameters.G0': a plant name or a model JSON path, got {G0!r}.")
    try:
        return dict(g0_parameters(resolve_G0_sections(G0, base, where)))
    except ValueError as exc:
        raise UserError(f"{where} key 'parameters.G0': {exc}") from None


def adaptive_fmu_parameters(params: dict[str, Any], base: Path, where: str,
                            context: dict[str, Any] | None) -> dict[str, Any]:
    """``fmu = "AdaptiveController"`` with ``G0 = "<model JSON>"`` or a plant name: the FMU's parameters.

    ``G0`` is replaced by the section parameters of ``cosim.fmus.controller_fmu`` (the FMU's G0 of
    eq. (10)), so a user writes one line instead of 13 coefficients.  Registered with the engine
    (``plugins.register_fmu_parameters``), called when the system is built.

    Parameters
    ----------
    params : dict
        The component's parameters (not changed).
    base : Path
        The folder of the scenario file.
    where : str
        Start of the message.
    context : dict or None
        What the scenario's tables prepared (``identified``); None: only check the value.
    """
    params = dict(params)
    G0 = params.pop("G0")
    given = sorted(k for k in params if k.startswith("G0_"))
    if given:
        raise UserError(f"{where} key 'parameters.G0': give G0 or its section parameters, not both "
                        f"(also given: {', '.join(given[:3])}{', ...' if len(given) > 3 else ''}).")
    if context is None and G0 == "identified":
        return params  # a check: the model exists once the run's [identify] has run
    ident = None if context is None else context.get("identified")
    params.update(g0_fmu_parameters(G0, base, where, ident))
    return params


def adaptive_fmu_form(params: dict[str, Any], h: float, base: Path, where: str):
    """``block = "AdaptiveController"`` as the AdaptiveController FMU, for ``cosim export-ssp``.

    The FMU runs the same C law (``controller/c/adaptive_law.c``); G0 (a plant name or a model JSON)
    becomes its section parameters (``cosim.fmus.controller_fmu.g0_parameters``), ``h`` the run's step.

    Parameters
    ----------
    params : dict
        The block's parameters (consumed).
    h : float
        The run's communication step.
    base : Path
        The scenario's folder (a relative model JSON).
    where : str
        Start of the message.
    """
    from cosim.controller._kernel import SIGNAL_NAMES  # noqa: PLC0415
    from cosim.fmus.controller_fmu import NMAX  # noqa: PLC0415

    if params.get("G0") == "identified":
        raise UserError('G0 = "identified" is made by a run; export the scenario with G0 = the model '
                        "JSON that run wrote (<run>/identify/model.json)")
    out = g0_fmu_parameters(params.pop("G0", "NominalPlant3"), base, where, None)
    out["h"] = float(h)
    theta0 = params.pop("theta0", None)
    if theta0 is not None:
        theta0 = [float(x) for x in np.ravel(theta0)]
        if len(theta0) > NMAX + 1:
            raise UserError(f"parameters.theta0: the FMU takes at most {NMAX + 1} values")
        out.update({f"theta0_{i}": x for i, x in enumerate(theta0)})
    if params.get("regressor", "loop") != "loop":
        raise UserError("the controller FMU has the regressor of the sampled loop only (regressor = 'loop')")
    params.pop("regressor", None)
    other = [k for k in params if k not in _FMU_SCALARS]
    if other or isinstance(params.get("P0"), list):
        raise UserError(f"the controller FMU has no parameter {(other or ['P0 (a matrix)'])[0]!r}")
    out.update({k: v for k, v in params.items() if v is not None})
    ports = {"y": "y", "u": "u", **{n: n for n in SIGNAL_NAMES if n not in ("u", "y")}}
    return "AdaptiveController", out, ports


def make_controller(
    kind: str, params: dict[str, Any], h: float, base: Path, where: str, context: dict[str, Any]
) -> ControllerBlock:
    """The factory registered for ``block = "AdaptiveController"`` / ``"FixedController"``."""
    identified = context.get("identified")
    G0 = resolve_G0_abcd(params.pop("G0", "NominalPlant3"), base, where, identified)
    if isinstance(params.get("G"), str):  # FixedController's robust design against a full-order G
        params["G"] = resolve_G0_abcd(params["G"], base, where, identified)
    for key in ("P0", "theta"):
        if isinstance(params.get(key), list):
            params[key] = np.asarray(params[key], float)
    cls = plugins.resolve(CONTROLLERS[kind])
    return ControllerBlock(call_with_params(functools.partial(cls, G0), params, h, where, kind))


def make_adaptive(params: dict[str, Any], h: float, base: Path, where: str, context: dict[str, Any]):
    """The factory of ``block = "AdaptiveController"``."""
    return make_controller("AdaptiveController", params, h, base, where, context)


def make_fixed(params: dict[str, Any], h: float, base: Path, where: str, context: dict[str, Any]):
    """The factory of ``block = "FixedController"``."""
    return make_controller("FixedController", params, h, base, where, context)
