"""Our FMUs: plant definitions (``fmus.plants``), the LTI-to-FMU generator and the build.

Public API: :func:`fmu_path` (build on demand), :func:`build_all`,
:func:`fmus.lti.build_lti_fmu` (any LTI model), ``python -m cosim.fmus build [--force]``.

The names below are imported on first access (PEP 562): ``cosim.fmus.names`` or
``cosim.fmus.plants`` alone must not load the build machinery.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["NAMES", "BuildError", "build_all", "build_lti_fmu", "fmu_path"]

_HOMES = {
    "NAMES": "cosim.fmus.names",
    "build_all": "cosim.fmus.build",
    "fmu_path": "cosim.fmus.build",
    "build_lti_fmu": "cosim.fmus.lti",
    "BuildError": "cosim.fmus.package",
}


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        return getattr(importlib.import_module(_HOMES[name]), name)
    raise AttributeError(f"module 'cosim.fmus' has no attribute {name!r}")
