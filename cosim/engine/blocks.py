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

Built-ins: ``Sum``, ``Gain``, ``Delay``.  Installed studies add kinds of their
own (``cosim.engine.plugins``); the jitter study adds ``AdaptiveController`` and
``FixedController`` (``cosim.study.controllers``).
"""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path
from typing import Any

from cosim.engine import plugins
from cosim.engine.errors import UserError
from cosim.engine.suggest import did_you_mean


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


class ScalarBlock:
    """Base of one-input, one-output blocks without feedthrough that the step plan calls directly.

    A subclass provides ``output_scalar(t) -> float`` and ``update_scalar(t, x)``;
    the plan then calls those two bound methods with floats, skipping the list
    packing of the general protocol (a controller at every communication step).
    """

    feedthrough: dict[str, tuple[str, ...]] = {}

    def output(self, t: float, u: list[float]) -> tuple[float]:
        return (self.output_scalar(t),)

    def update(self, t: float, u: list[float]) -> None:
        self.update_scalar(t, u[0])


BUILTIN = {"Sum": Sum, "Gain": Gain, "Delay": Delay}
EVENT_METHODS = ("freeze", "unfreeze", "enable", "disable")


def call_with_params(cls: Any, params: dict[str, Any], h: float, where: str, label: str) -> Any:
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
    spec: str, params: dict[str, Any], h: float, base: Path, where: str, context: dict[str, Any] | None = None
) -> Any:
    """Build a block object from a scenario ``block = ...`` and its ``parameters``.

    ``spec`` is a built-in (``Sum``, ``Gain``, ``Delay``), a kind an installed
    study registered (``cosim.engine.plugins``), or ``"module:Class"``.
    """
    kinds = plugins.block_kinds()
    if spec in BUILTIN:
        block = call_with_params(BUILTIN[spec], params, h, where, f"block {spec}")
    elif spec in kinds:
        block = kinds[spec].factory(dict(params), h, base, where, context or {})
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
        block = call_with_params(cls, params, h, where, spec)
    else:
        raise UserError(
            f"{where} key 'block': unknown block {spec!r}"
            f"{did_you_mean(spec, list(BUILTIN) + list(kinds), False)} "
            'Use a built-in name or "module:Class".'
        )
    for attr in ("inputs", "outputs", "output", "update"):
        if not hasattr(block, attr):
            raise UserError(
                f"{where} key 'block': {spec} does not follow the block protocol (no {attr!r}); "
                "see cosim.engine.blocks for the protocol."
            )
    return block


def feedthrough_of(block: Any) -> dict[str, tuple[str, ...]]:
    return dict(getattr(block, "feedthrough", {}) or {})
