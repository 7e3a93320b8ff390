"""Our FMUs: plant definitions (``fmus.plants``), the LTI-to-FMU generator and the build.

Public API: :func:`fmu_path` (build on demand), :func:`build_all`,
:func:`fmus.lti.build_lti_fmu` (any LTI model), ``python -m cosim.fmus build [--force]``.
"""

from .build import NAMES, build_all, fmu_path
from .lti import build_lti_fmu
from .package import BuildError

__all__ = ["NAMES", "BuildError", "build_all", "build_lti_fmu", "fmu_path"]
