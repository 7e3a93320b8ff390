"""The paper's mathematics: basis, adaptive law eq. (16)-(18), theta* design, robustness figures.

Names are imported lazily, so ``import controller`` stays cheap (cvxpy and
numba load only when a module that needs them is used).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "LaguerreBasis": "controller.basis",
    "AdaptiveController": "controller.adaptive",
    "FixedController": "controller.design",
    "Design": "controller.design",
    "theta_star": "controller.design",
    "lemma1": "controller.design",
    "robustness_table": "controller.robustness",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'controller' has no attribute {name!r}")
