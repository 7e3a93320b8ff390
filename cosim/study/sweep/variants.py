"""Plant variants in a sweep: ``"BeamPlant19@mode_scale=0.8"`` is BeamPlant19 built with other arguments."""

from __future__ import annotations

import inspect
import math

import numpy as np

from cosim.engine.errors import UserError
from cosim.engine.model.suggest import did_you_mean
from cosim.fmus import plants


def _parse_variant(value: str, where: str) -> tuple[str, dict[str, float]]:
    """``"BeamPlant19@mode_scale=0.8,delay=5e-5"`` -> ("BeamPlant19", {...}); ``where`` starts messages."""
    name, _, args = value.partition("@")
    if name not in plants.PLANTS:
        raise UserError(f"{where}: unknown plant {name!r}{did_you_mean(name, list(plants.PLANTS))}")
    kwargs: dict[str, float] = {}
    for part in filter(None, (p.strip() for p in args.split(","))):
        k, eq, v = part.partition("=")
        try:
            kwargs[k.strip()] = float(v)
        except ValueError:
            eq = ""
        if not eq:
            raise UserError(f"{where}: write variants as Name@arg=number[,arg=number]")
        if not math.isfinite(kwargs[k.strip()]):
            raise UserError(f"{where}: {k.strip()} must be a finite number, got {v.strip()!r}")
    return name, kwargs


def variant_sections(value: str, where: str) -> tuple[str, dict[str, float], list]:
    """Parse a plant variant such as ``BeamPlant19@mode_scale=0.8``: (name, kwargs, sections).

    Python only (``fmus.plants``), nothing is built: the sweep's static check
    calls it for every variant before the first run.  ``where`` starts the
    messages (sweep file, table, key).
    """
    from cosim.controller.sections import cascade  # noqa: PLC0415

    name, kwargs = _parse_variant(value, where)
    try:
        sections = plants.PLANTS[name](**kwargs)
        model = cascade(sections)  # the realization the FMU is built from: refuse what it cannot be
        if not all(np.all(np.isfinite(m)) for m in (model.A, model.B, model.C, model.D)):
            raise ValueError("its state-space matrices are not finite")
    except TypeError as exc:
        params = list(inspect.signature(plants.PLANTS[name]).parameters)
        raise UserError(f"{where}: {exc}; {name} takes {params}") from None
    except (ArithmeticError, ValueError) as exc:  # mode_scale = 0, delay = 1e300, ...
        near = f"mode_scale = 1, delay = {plants.DELAY:g} s"
        raise UserError(f"{where}: this plant variant cannot be built ({exc}); choose arguments "
                        f"nearer those of {name} itself ({near})") from None
    return name, kwargs, sections


