"""FMI 3 array variables: shapes from Dimensions and structural parameters, element names, flattening.

Elements are named as FMI writes them, 1-based and row-major (``y[2]``, ``A[1,3]``).
"""

from __future__ import annotations

import itertools
import re
from typing import Any


def shape_of(md: Any, var: Any, structural: dict[int, int] | None = None) -> tuple[int, ...]:
    """The shape of an FMI 3 array variable from its Dimensions: a fixed start, or a structural
    parameter's value (``structural``: value reference -> the scenario's value) or start value."""
    by_vr = {v.valueReference: v for v in md.modelVariables}
    dims = []
    for d in getattr(var, "dimensions", None) or ():
        if d.start is not None:
            dims.append(int(d.start))
        elif structural and d.valueReference in structural:
            dims.append(int(structural[d.valueReference]))
        else:
            ref = d.variable or by_vr.get(d.valueReference)
            dims.append(int(ref.start) if ref is not None and ref.start is not None else 0)
    return tuple(dims)


#: an element port name: its array's name and its 1-based indices
ELEMENT = re.compile(r"^(?P<base>.+)\[(?P<index>[0-9, ]*)\]$")


def element_names(base: str, shape: tuple[int, ...]) -> list[str]:
    """``base[i]`` / ``base[i,j]`` for every element, 1-based, row-major."""
    return [f"{base}[{','.join(str(i + 1) for i in idx)}]" for idx in itertools.product(*map(range, shape))]


def shape_str(shape: tuple[int, ...]) -> str:
    """``[2x3]``."""
    return "[" + "x".join(str(n) for n in shape) + "]"


def flatten(value: Any) -> list[Any]:
    """A nested list's scalars, row-major."""
    if isinstance(value, list | tuple):
        return [x for e in value for x in flatten(e)]
    return [value]


def shape_text(md: Any, var: Any) -> str:
    """The shape of ``var`` as ``[2x3]`` (its Dimensions' start values)."""
    return "[" + "x".join(str(n) for n in shape_of(md, var)) + "]"


def n_states(md: Any, structural: dict[int, int] | None = None) -> int:
    """Number of continuous states: the derivatives' elements (an array derivative counts all of them,
    its shape after the ``structural`` parameter values, value reference -> value, if given)."""
    n = 0
    for d in md.derivatives:
        k = 1
        for m in shape_of(md, d.variable, structural):
            k *= m
        n += k
    return n

