"""The values a scenario gives an FMU's variables: type, shape, range and settability checks.

Parameters and ``set`` events are checked against the model description before any
binary is loaded, so bad input is a ``UserError`` (exit 2) naming the key.
"""

from __future__ import annotations

import math
import os
from typing import Any

from cosim.engine.errors import UserError
from cosim.engine.fmi.shapes import flatten, shape_of, shape_str
from cosim.engine.fmi.types import CANON, INT_RANGE, INT_TYPES, REAL_TYPES
from cosim.engine.model.suggest import did_you_mean

#: the environment variable of the largest array the master sets up, and its default
MAX_ELEMENTS_ENV, MAX_ELEMENTS = "COSIM_ARRAY_MAX_ELEMENTS", 1_000_000


def max_elements() -> int:
    """The most elements an FMI 3 array variable may have (``COSIM_ARRAY_MAX_ELEMENTS``, default 1e6)."""
    text = os.environ.get(MAX_ELEMENTS_ENV, "")
    try:
        return int(text) if text.strip() else MAX_ELEMENTS
    except ValueError:
        raise UserError(f"environment {MAX_ELEMENTS_ENV}={text!r}: give a whole number.") from None


class Values:
    """The checks of values for one FMU's variables.

    Parameters
    ----------
    md
        The FMU's model description (fmpy).
    parameters
        Variable name -> the scenario's value (``[components.X] parameters``).
    where
        "file: [components.x]" prefix for error messages.
    """

    def __init__(self, md: Any, parameters: dict[str, Any], where: str) -> None:
        self.md, self.parameters, self.where = md, parameters, where
        self.variables = {v.name: v for v in md.modelVariables}
        self.structural = {v.name for v in md.modelVariables if v.causality == "structuralParameter"}
        #: variable name -> shape of each FMI 3 array variable (``shape``, after the structural parameters)
        self.shapes: dict[str, tuple[int, ...]] = {}

    def structural_values(self) -> dict[int, int]:
        """Value reference -> the scenario's value of each structural parameter it sets."""
        given = self.parameters.items()
        return {self.variables[n].valueReference: v for n, v in given if n in self.structural}

    def shape(self, var: Any) -> tuple[int, ...]:
        """``shape_of`` with the scenario's structural parameter values; every dimension at least 1,
        at most :func:`max_elements` elements in all (the master names every element of an
        input or output before the FMU could refuse a size: 1e8 took 15 GB, issue 24 item 17)."""
        shape = shape_of(self.md, var, self.structural_values())
        refs = []
        for d, k in zip(var.dimensions, shape, strict=True):
            ref = None if d.start is not None else next(
                (v.name for v in self.md.modelVariables if v.valueReference == d.valueReference), None)
            key = f" key 'parameters.{ref}'" if ref in self.parameters else ""
            if k < 1:
                raise UserError(
                    f"{self.where}{key}: array variable {var.name!r} would have shape {shape_str(shape)}; "
                    f"every dimension must be at least 1{f' ({ref} = {k})' if ref else ''}."
                )
            refs.append((ref, k, key))
        limit = max_elements()
        if math.prod(shape) > limit:
            given = [(ref, k, key) for ref, k, key in refs if key] or refs
            ref, k, key = max(given, key=lambda r: r[1])
            raise UserError(
                f"{self.where}{key}: array variable {var.name!r} would have shape {shape_str(shape)}, "
                f"{math.prod(shape):.3g} elements{f' ({ref} = {k})' if ref else ''}: more than "
                f"{limit} (environment {MAX_ELEMENTS_ENV} lifts the limit)."
            )
        return shape

    def check_settable(self, vname: str, value: Any, key: str, initial: bool, where: str = "") -> None:
        """``value`` for variable ``vname``: its type, shape, range, and whether it may be set
        ``initial``-ly (before initialization) or during the run (an input or tunable parameter)."""
        where = where or self.where
        var = self.variables.get(vname)
        if var is None:
            raise UserError(
                f"{where} key {key!r}: the FMU has no variable {vname!r}"
                f"{did_you_mean(vname, list(self.variables))}"
            )
        if vname in self.shapes:  # an FMI 3 array: a TOML array, nested or flat (row-major)
            for k, x in enumerate(self.flat_value(var, value, key, where)):
                self.check_scalar(var, x, f"{key}[{k + 1}]", where)
        else:
            self.check_scalar(var, value, key, where)
        if initial:
            settable = var.causality in ("parameter", "input", "structuralParameter") or (
                var.variability != "constant"
                and var.initial in (None, "exact", "approx")
                and var.start is not None
            )
        else:
            settable = var.causality == "input" or (
                var.causality == "parameter" and var.variability == "tunable"
            )
        if not settable:
            when = "before the run" if initial else "during the run (needs an input or a tunable parameter)"
            raise UserError(
                f"{where} key {key!r}: variable {vname!r} (causality {var.causality}, variability "
                f"{var.variability}) cannot be set {when}."
            )

    def flat_value(self, var: Any, value: Any, key: str, where: str) -> list[Any]:
        """An array parameter's value as its elements, row-major; a wrong shape names both shapes."""
        shape = self.shapes[var.name]
        dims = " x ".join(
            str(d.start) if d.start is not None else (d.variable.name if d.variable is not None else "?")
            for d in var.dimensions
        )

        def shape_of_value(x: Any) -> tuple[int, ...] | None:
            if not isinstance(x, list | tuple):
                return ()
            subs = [shape_of_value(e) for e in x]
            if not subs:
                return (0,)
            return (len(x), *subs[0]) if all(sh == subs[0] for sh in subs) and subs[0] is not None else None

        got = shape_of_value(value)
        n = math.prod(shape)
        if got == shape:
            flat = flatten(value)
        elif got is not None and len(got) == 1 and got[0] == n:
            flat = list(value)
        else:
            what = "a ragged array" if got is None else (
                f"a scalar {value!r}" if got == () else f"an array of shape {shape_str(got)}")
            raise UserError(
                f"{where} key {key!r}: variable {var.name!r} is a {var.type} array of shape "
                f"{shape_str(shape)} ({dims}), got {what}; give a TOML array of that shape or its "
                f"{n} elements flat in row-major order."
            )
        return flat

    def check_scalar(self, var: Any, value: Any, key: str, where: str) -> None:
        """One value (or array element) against the variable's type, range and enumeration items."""
        vname = var.name
        if var.type in REAL_TYPES or var.type == "Float32":
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            want = "a number"
        elif var.type in INT_TYPES:
            ok = isinstance(value, int) and not isinstance(value, bool)
            want = "an integer"
        elif var.type == "Boolean":
            ok = isinstance(value, bool)
            want = "true or false"
        elif var.type == "String":
            ok = isinstance(value, str)
            want = "a string"
        elif var.type == "Binary":
            ok = isinstance(value, bytes) or (isinstance(value, str) and hex_bytes(value) is not None)
            want = 'hexadecimal digits in a string, two per byte, as FMI writes Binary values (e.g. "cafe")'
        else:
            ok, want = False, f"a supported type (cosim sets numbers and booleans, not {var.type})"
        if not ok:
            raise UserError(
                f"{where} key {key!r}: variable {vname!r} is {var.type}, so the value must be "
                f"{want}, got {value!r}."
            )
        if var.type == "String" and "\x00" in value:  # the FMU would see the text up to the NUL only
            raise UserError(
                f"{where} key {key!r}: variable {vname!r} is String, a C string to the FMU, which ends at "
                f"the NUL character at position {value.index(chr(0))} of {value!r}; remove it."
            )
        ct = CANON.get(var.type, var.type)
        if ct in INT_RANGE and ct != "Enumeration":
            lo, hi = INT_RANGE[ct]
            if not lo <= value <= hi:
                raise UserError(
                    f"{where} key {key!r}: {value} is outside the range of {var.type} "
                    f"variable {vname!r} [{lo}, {hi}]."
                )
        if ct in INT_RANGE or var.type in REAL_TYPES or var.type == "Float32":
            check_declared_range(var, value, f"{where} key {key!r}")
        dt = getattr(var, "declaredType", None)
        items = getattr(dt, "items", None) if var.type == "Enumeration" else None
        if items and value not in [int(it.value) for it in items]:
            named = ", ".join(f"{it.value} ({it.name})" for it in items)
            raise UserError(
                f"{where} key {key!r}: {value} is not an item of enumeration {dt.name!r} "
                f"of variable {vname!r}: one of {named}."
            )


def check_declared_range(var: Any, value: float | int, where: str) -> None:
    """Refuse a value outside the variable's declared ``min``/``max`` (``UserError``, exit 2)."""
    for attr, word in (("min", "below"), ("max", "above")):
        text = getattr(var, attr, None)
        if text is None:
            dt = getattr(var, "declaredType", None)
            text = getattr(dt, attr, None) if dt is not None else None
        if text is None:
            continue
        try:
            bound = float(text)
        except (TypeError, ValueError):
            continue
        if (value < bound) if attr == "min" else (value > bound):
            raise UserError(
                f"{where}: {value} is {word} its declared {attr} {text} (variable {var.name!r}); "
                f"choose a value within the FMU's range."
            )


def hex_bytes(text: str) -> bytes | None:
    """The bytes of a Binary value written in hexadecimal (``"cafe"``, ``"0xCAFE"``); None if it is not."""
    digits = text[2:] if text[:2] in ("0x", "0X") else text
    try:
        return bytes.fromhex(digits) if " " not in digits else None
    except ValueError:
        return None

