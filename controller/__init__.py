"""The paper's mathematics: basis, adaptive law eq. (16)-(18), theta* design, robustness figures.

``AdaptiveController`` is the closed loop of eq. (18); ``FixedController`` the
non-adaptive filter of Sec. III-A with theta* of eq. (7).

Both names are resolved on first access (PEP 562): importing a submodule such
as ``cosim.controller.sections`` or the C-law wrapper must not load the theta*
design (cvxpy) or python-control, which the run-time path never needs.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["AdaptiveController", "FixedController"]

_HOMES = {"AdaptiveController": "cosim.controller.adaptive", "FixedController": "cosim.controller.design"}


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        return getattr(importlib.import_module(_HOMES[name]), name)
    raise AttributeError(f"module 'cosim.controller' has no attribute {name!r}")
