"""Unit conversion between connectors and parameters (SSP ``ssc:Unit``, FMI ``UnitDefinitions``).

Both standards define a unit by its SI base-unit exponents and
``value_SI = factor * value + offset``.  A value moves from unit ``a`` to unit
``b`` as ``v_b = (factor_a v_a + offset_a - offset_b) / factor_b``; units with
different exponents cannot be converted.  A conversion is an affine map
``(scale, shift)``; the identity is exactly ``(1.0, 0.0)``, so values that need
no conversion are passed bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
IDENTITY = (1.0, 0.0)


@dataclass(frozen=True)
class Unit:
    name: str
    exponents: tuple[int, ...]
    factor: float = 1.0
    offset: float = 0.0


def from_ssc(node) -> Unit:
    """An ``ssc:Unit`` element (with its ``ssc:BaseUnit``)."""
    base = node.find("ssc:BaseUnit")
    attrs = base.attrib if base is not None else {}
    try:
        return Unit(
            node.get("name"),
            tuple(int(attrs.get(k, 0)) for k in _BASE),
            float(attrs.get("factor", 1.0)),
            float(attrs.get("offset", 0.0)),
        )
    except ValueError:
        raise node.refuse("has a non-numeric exponent, factor or offset.") from None


def from_fmu(md) -> dict[str, Unit]:
    """The units an FMU's modelDescription defines (``UnitDefinitions``), by name."""
    out = {}
    for u in getattr(md, "unitDefinitions", []) or []:
        b = u.baseUnit
        if b is None:
            continue
        out[u.name] = Unit(
            u.name, tuple(int(getattr(b, k, 0)) for k in _BASE), float(b.factor), float(b.offset)
        )
    return out


def conversion(a: Unit | None, b: Unit | None) -> tuple[float, float] | None:
    """The affine map from unit ``a`` to unit ``b``: IDENTITY if either is unknown or they are equal,
    None if they have different base-unit exponents (not convertible)."""
    if a is None or b is None or a.name == b.name:
        return IDENTITY
    if a.exponents != b.exponents:
        return None
    if a.factor == b.factor and a.offset == b.offset:
        return IDENTITY
    return a.factor / b.factor, (a.offset - b.offset) / b.factor


def compose(first: tuple[float, float], then: tuple[float, float]) -> tuple[float, float]:
    """``then(first(v))`` for affine maps ``v -> s v + o``, exact when either is the identity."""
    if first == IDENTITY:
        return then
    if then == IDENTITY:
        return first
    s1, o1 = first
    s2, o2 = then
    return s2 * s1, s2 * o1 + o2
