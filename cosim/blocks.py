"""Python blocks: the components of a system that are not FMUs.

The block protocol (any class, referenced from a scenario as ``"module:Class"``)::

    class MyBlock:
        inputs = ("in1", "in2")              # input port names, in order
        outputs = ("out",)                   # output port names, in order
        feedthrough = {"out": ("in1",)}      # optional: outputs that depend on the *current* inputs
        def __init__(self, h, **parameters)  # h (communication step) is passed if accepted
        def output(self, t, u): ...          # -> sequence of floats, one per output
        def update(self, t, u): ...          # end of the communication step; advance the state

``u`` is a list of floats in the order of ``inputs`` holding this step's
values (for inputs an output feeds through from, they are current when
``output`` is called; the others still hold the previous step's values).
Optional methods ``freeze``, ``unfreeze``, ``enable``, ``disable`` make the
block a target of those scenario events; ``set(name, value)`` (or a plain
attribute of that name) makes it a target of ``set`` events.

Built-ins: ``Sum``, ``Gain``, ``Delay`` and the controller adapters
``AdaptiveController`` / ``FixedController`` (which wrap ``controller``'s
classes: u = ctrl.output(t), no feedthrough, then ctrl.update(t, y), eq. (18)).
"""

from __future__ import annotations

import functools
import importlib
import inspect
import json
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import UserError
from cosim.suggest import did_you_mean


class Sum:
    """out = sum_i signs[i] * in_{i+1} (direct feedthrough), e.g. y = G[u] + d of eq. (1)."""

    feedthrough: dict[str, tuple[str, ...]]

    def __init__(self, signs: list[float] = (1.0, 1.0)) -> None:
        self.signs = [float(s) for s in signs]
        self.inputs = tuple(f"in{i + 1}" for i in range(len(self.signs)))
        self.outputs = ("out",)
        self.feedthrough = {"out": self.inputs}

    def output(self, t: float, u: list[float]) -> tuple[float]:
        acc = 0.0
        for s, x in zip(self.signs, u, strict=True):
            acc += s * x
        return (acc,)

    def update(self, t: float, u: list[float]) -> None:
        return None


class Gain:
    """out = k * in (direct feedthrough)."""

    inputs = ("in",)
    outputs = ("out",)
    feedthrough = {"out": ("in",)}

    def __init__(self, k: float = 1.0) -> None:
        self.k = float(k)

    def output(self, t: float, u: list[float]) -> tuple[float]:
        return (self.k * u[0],)

    def update(self, t: float, u: list[float]) -> None:
        return None


class Delay:
    """out(t_k) = in(t_{k-1}): a one-communication-step delay (no feedthrough)."""

    inputs = ("in",)
    outputs = ("out",)
    feedthrough: dict[str, tuple[str, ...]] = {}

    def __init__(self, initial: float = 0.0) -> None:
        self.state = float(initial)

    def output(self, t: float, u: list[float]) -> tuple[float]:
        return (self.state,)

    def update(self, t: float, u: list[float]) -> None:
        self.state = u[0]


class ControllerBlock:
    """Adapter of ``controller.AdaptiveController`` / ``FixedController`` to the block protocol.

    Input ``y`` (the measured output), output ``u``; no direct feedthrough
    (eq. (10): u is computed from z filtered by alpha(s), strictly causal in
    the discrete loop).  Every name of ``ctrl.signal_names`` can be recorded
    as ``component.<name>``; the master copies ``ctrl.signal_values``.
    """

    inputs = ("y",)
    outputs = ("u",)
    feedthrough: dict[str, tuple[str, ...]] = {}

    def __init__(self, ctrl: Any) -> None:
        self.ctrl = ctrl
        self.signal_names = tuple(ctrl.signal_names)

    def output(self, t: float, u: list[float]) -> tuple[float]:
        return (self.ctrl.output(t),)

    def update(self, t: float, u: list[float]) -> None:
        self.ctrl.update(t, u[0])

    def freeze(self) -> None:
        self.ctrl.freeze()

    def unfreeze(self) -> None:
        self.ctrl.unfreeze()

    def enable(self) -> None:
        self.ctrl.enable()

    def disable(self) -> None:
        self.ctrl.disable()


BUILTIN = {"Sum": Sum, "Gain": Gain, "Delay": Delay}
CONTROLLERS = ("AdaptiveController", "FixedController")
EVENT_METHODS = ("freeze", "unfreeze", "enable", "disable")


def resolve_G0(value: Any, base: Path, where: str, identified: Path | None = None):
    """A controller's nominal model G0 from a scenario value (eq. (20) by default).

    ``value`` is a name in ``fmus.plants.PLANTS``, a path to a model JSON file
    (``{"sections": [{"num": [...], "den": [...]}, ...]}``, relative to the
    scenario file) or ``"identified"`` (the model ``[identify]`` produced).
    """
    from fmus import plants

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
    if value in plants.PLANTS:
        return plants.cascade(plants.PLANTS[value]())
    path = Path(value)
    if not path.is_absolute():
        path = base / path
    if not path.is_file():
        raise UserError(
            f"{where} key 'parameters.G0': {value!r} is neither a plant name "
            f"({', '.join(plants.PLANTS)}) nor an existing model JSON file"
            f"{did_you_mean(value, plants.PLANTS, False)}"
        )
    try:
        doc = json.loads(path.read_text())
        sections = [
            plants.Section(tuple(map(float, s["num"])), tuple(map(float, s["den"])), s.get("name", ""))
            for s in doc["sections"]
        ]
    except (ValueError, KeyError, TypeError) as exc:
        raise UserError(
            f"{where} key 'parameters.G0': model file {str(path)!r} is not a valid model JSON "
            f'({exc}); expected {{"sections": [{{"num": [...], "den": [...]}}, ...]}}.'
        ) from None
    return plants.cascade(sections)


def _call_with_params(cls: Any, params: dict[str, Any], h: float, where: str, label: str) -> Any:
    try:
        sig = inspect.signature(cls)
    except (TypeError, ValueError):
        sig = None
    kwargs = dict(params)
    if sig is not None:
        names = list(sig.parameters)
        accepts_any = any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values())
        if "h" in sig.parameters and "h" not in kwargs:
            kwargs["h"] = h
        if not accepts_any:
            for key in kwargs:
                if key not in sig.parameters:
                    raise UserError(
                        f"{where} key 'parameters.{key}': {label} has no parameter {key!r}"
                        f"{did_you_mean(key, [n for n in names if n != 'self'])}"
                    )
    try:
        return cls(**kwargs)
    except UserError:
        raise
    except (TypeError, ValueError) as exc:
        raise UserError(f"{where} parameters: {label} rejected them: {exc}") from None


def make_block(
    spec: str, params: dict[str, Any], h: float, base: Path, where: str, identified: Path | None = None
) -> Any:
    """Build a block object from a scenario ``block = ...`` and its ``parameters``."""
    if spec in BUILTIN:
        block = _call_with_params(BUILTIN[spec], params, h, where, f"block {spec}")
    elif spec in CONTROLLERS:
        cls = _controller_class(spec)
        if cls is None:
            raise UserError(f"{where} key 'block': controller.{spec} is not available in this build.")
        params = dict(params)
        G0 = resolve_G0(params.pop("G0", "NominalPlant3"), base, where, identified)
        if isinstance(params.get("G"), str):  # FixedController's robust design against a full-order G
            params["G"] = resolve_G0(params["G"], base, where, identified)
        for key in ("P0", "theta"):
            if isinstance(params.get(key), list):
                params[key] = np.asarray(params[key], float)
        block = ControllerBlock(_call_with_params(functools.partial(cls, G0), params, h, where, spec))
    elif ":" in spec:
        mod_name, _, cls_name = spec.partition(":")
        try:
            mod = importlib.import_module(mod_name)
        except ImportError as exc:
            raise UserError(f"{where} key 'block': cannot import module {mod_name!r} ({exc}).") from None
        cls = getattr(mod, cls_name, None)
        if cls is None:
            raise UserError(
                f"{where} key 'block': module {mod_name!r} has no class {cls_name!r}"
                f"{did_you_mean(cls_name, [n for n in dir(mod) if not n.startswith('_')], False)}"
            )
        block = _call_with_params(cls, params, h, where, spec)
    else:
        raise UserError(
            f"{where} key 'block': unknown block {spec!r}"
            f"{did_you_mean(spec, list(BUILTIN) + list(CONTROLLERS), False)} "
            'Use a built-in name or "module:Class".'
        )
    for attr in ("inputs", "outputs", "output", "update"):
        if not hasattr(block, attr):
            raise UserError(
                f"{where} key 'block': {spec} does not follow the block protocol (no {attr!r}); "
                "see cosim.blocks for the protocol."
            )
    return block


def _controller_class(spec: str) -> Any:
    """``controller.<spec>``; the package may not re-export it yet, so look in its modules too."""
    for mod in ("controller", "controller.adaptive", "controller.design"):
        try:
            cls = getattr(importlib.import_module(mod), spec, None)
        except ImportError:
            cls = None
        if cls is not None:
            return cls
    return None


def feedthrough_of(block: Any) -> dict[str, tuple[str, ...]]:
    return dict(getattr(block, "feedthrough", {}) or {})
