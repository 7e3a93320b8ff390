"""Old module paths of ``cosim`` (before the engine/study split), kept importable for one release.

``import cosim.run`` gives the module now at ``cosim.engine.run`` (the same
object, so monkeypatching either name works) with a DeprecationWarning;
``python -m cosim.run_child`` still runs the isolated child.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import types
import warnings

#: old dotted path -> new dotted path
MOVED = {
    "cosim.errors": "cosim.engine.errors",
    "cosim.suggest": "cosim.engine.suggest",
    "cosim.archive": "cosim.engine.archive",
    "cosim.fmu": "cosim.engine.fmu",
    "cosim.native": "cosim.engine.native",
    "cosim.blocks": "cosim.engine.blocks",
    "cosim.system": "cosim.engine.system",
    "cosim.master": "cosim.engine.plan",
    "cosim.recorder": "cosim.engine.recorder",
    "cosim.scenario": "cosim.engine.scenario",
    "cosim.run": "cosim.engine.run",
    "cosim.run_child": "cosim.engine.child",
    "cosim.identify": "cosim.study.identify",
    "cosim.paper": "cosim.study.paper",
    "cosim.report": "cosim.study.report",
    "cosim.figures": "cosim.study.figures",
    "cosim.sweep": "cosim.study.sweep",
    "cosim.sweep_exec": "cosim.study.sweep.execute",
    "cosim.sweep_plots": "cosim.study.sweep.plots",
    "cosim.static_check": "cosim.study.sweep.check",
}


class MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Resolve an old path to the module at its new path."""

    def find_spec(self, fullname, path=None, target=None):  # noqa: D102 - importlib protocol
        if fullname not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):  # noqa: D102
        new = MOVED[spec.name]
        warnings.warn(f"{spec.name} moved to {new}; the old path goes away in the next release",
                      DeprecationWarning, stacklevel=2)
        return importlib.import_module(new)

    def exec_module(self, module) -> None:  # noqa: D102 - the module is already executed
        return None

    def get_code(self, fullname):  # noqa: D102 - for ``python -m <old path>``
        new = MOVED[fullname]
        return importlib.util.find_spec(new).loader.get_code(new)


class Package(types.ModuleType):
    """The ``cosim`` package's module type: an old path never replaces a public API name.

    ``import cosim.report`` (the old module path) makes the import system set
    the attribute ``cosim.report`` to the module, which would hide the function
    ``cosim.report``; the same holds for ``cosim.sweep`` and ``cosim.paper``.
    Those assignments are dropped: the old module is still in ``sys.modules``
    (so ``import cosim.report as r`` and ``from cosim.report import x`` work),
    while ``cosim.report(...)`` stays the API.
    """

    def __setattr__(self, name: str, value) -> None:
        if (isinstance(value, types.ModuleType) and f"{self.__name__}.{name}" in MOVED
                and name in self.__dict__.get("__all__", ())):
            return
        super().__setattr__(name, value)


def install(package: types.ModuleType | None = None) -> None:
    """Make the old paths importable; with ``package`` (``cosim``), protect its API names from them."""
    if package is not None:
        package.__class__ = Package
    if not any(isinstance(f, MovedModules) for f in sys.meta_path):
        sys.meta_path.append(MovedModules())
