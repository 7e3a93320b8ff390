"""What installed studies add to the engine: block kinds and scenario tables.

The engine is generic FMI co-simulation; it knows no controller and no study.
A study (such as ``cosim.study``, the jitter-suppression layer) declares an
entry point in the group ``cosim.plugins`` whose target is a function
``register()``; it calls :func:`register_block` and :func:`register_table`.
Every process that builds a system (the CLI, an isolated run's child, a sweep
worker) loads the installed plugins the first time it needs one, so a study
works wherever the package is installed, with no import of the study in the
engine's code.

A *block kind* maps the scenario's ``block = "Name"`` to a factory
``factory(params, h, base, where, context) -> block``; ``context`` holds what
table hooks produced before the system was built (e.g. an identified model).

A *built-in FMU* maps the scenario's ``fmu = "Name"`` (no ``.fmu`` suffix) to
``resolve(name, fmi_version, kind) -> path`` (building it if needed), so the
engine knows no FMU package either.

Every hook may be given as an import path ``"package.module:name"`` instead of
the object: it is imported the first time it is called.  Registering is then
free, and a scenario that uses no controller never imports the controller's
libraries (what ``register()`` runs in every process must stay light).

*FMU parameters*: a built-in FMU may take parameters that are not variables of its
model description (the controller FMU's ``G0 = "model.json"``): ``expand(params, base,
where, context) -> params`` replaces them by the FMU's own variables when the system is
built (and when ``cosim export-ssp`` writes the FMU).  ``context`` is what table hooks
prepared, or None when a value is only being checked (``Scenario.set``).

A *table* is an extra top-level scenario table (``[identify]``): ``check(d,
source)`` validates it when the scenario is parsed, and ``prepare(scenario,
run_dir) -> dict`` runs before a run builds its system and returns context
entries; ``for_validation(scenario) -> scenario`` gives the scenario that
``validate`` should check instead (a table whose product exists only after
it ran).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

#: The entry-point group studies register under.
GROUP = "cosim.plugins"

#: A hook: the callable itself, or its import path ``"module:attribute"``.
Hook = Callable[..., Any] | str


def resolve(hook: Hook | None) -> Any:
    """The object behind a hook; an import path is imported here (cached by ``sys.modules``)."""
    if not isinstance(hook, str):
        return hook
    module, _, attr = hook.partition(":")
    obj: Any = importlib.import_module(module)
    for part in attr.split(".") if attr else ():
        obj = getattr(obj, part)
    return obj


class _Hooks:
    """Named hooks resolved on first access (``kind.factory``, ``table.check``, ...)."""

    _names: tuple[str, ...] = ()

    def __init__(self, *hooks: Hook | None) -> None:
        self._raw = dict(zip(self._names, hooks, strict=True))
        self._done: dict[str, Any] = {}

    def __getattr__(self, name: str) -> Any:
        raw = self.__dict__.get("_raw", {})
        if name not in raw:
            raise AttributeError(name)
        done = self.__dict__["_done"]
        if name not in done:
            done[name] = resolve(raw[name])
        return done[name]


class BlockKind(_Hooks):
    """A named block kind: ``factory`` builds it; ``signature`` lists its scenario parameters."""

    _names = ("factory", "signature")


class Table(_Hooks):
    """An extra top-level scenario table and its hooks."""

    _names = ("check", "prepare", "for_validation")


class BuiltinFMUs:
    """FMUs a package ships under plain names: ``names`` and ``resolve(name, fmi_version, kind)``."""

    def __init__(self, names: Sequence[str], resolve_path: Hook) -> None:
        self.names = tuple(names)
        self._resolve = resolve_path

    def path(self, name: str, fmi_version: int, kind: str) -> Path:
        """The FMU file of a built-in name, built on demand.

        Parameters
        ----------
        name : str
            The built-in FMU's name.
        fmi_version : int
            2 or 3.
        kind : str
            ``"cs"`` or ``"me"``.
        """
        return Path(resolve(self._resolve)(name, fmi_version=fmi_version, kind=kind))


BLOCK_KINDS: dict[str, BlockKind] = {}
TABLES: dict[str, Table] = {}
#: block kind -> its FMU form for ``cosim export-ssp``: ``form(params, h, base, where)`` gives
#: ``(built-in FMU name, FMU parameters, block port -> FMU variable)``, or raises ``UserError`` saying
#: why this block cannot be written as that FMU
FMU_FORMS: dict[str, Hook] = {}
FMUS: dict[str, BuiltinFMUs] = {}
#: built-in FMU name -> (the parameter names it takes beyond its variables, their ``expand`` hook)
FMU_PARAMETERS: dict[str, tuple[tuple[str, ...], Hook]] = {}
_loaded = False


def register_block(name: str, factory: Hook, signature: Hook | None = None) -> None:
    """Make ``block = "name"`` build ``factory(params, h, base, where, context)``."""
    BLOCK_KINDS[name] = BlockKind(factory, signature)


def register_table(
    name: str, check: Hook | None = None, prepare: Hook | None = None, for_validation: Hook | None = None
) -> None:
    """Accept a top-level scenario table ``[name]`` with these hooks (see the module docstring)."""
    TABLES[name] = Table(check, prepare, for_validation)


def register_fmu_form(name: str, form: Hook) -> None:
    """Let ``cosim export-ssp`` write ``block = "name"`` as one of the built-in FMUs (see FMU_FORMS).

    Parameters
    ----------
    name : str
        The block kind.
    form : callable or str
        ``form(params, h, base, where)``, or its import path ``"module:name"``.
    """
    FMU_FORMS[name] = form


def fmu_forms() -> dict[str, Callable[..., tuple[str, dict[str, Any], dict[str, str]]]]:
    """The registered FMU forms, block kind -> ``form``, after loading the installed plugins.

    An import-path hook is imported here: only an export asks for the forms.
    """
    load()
    return {name: resolve(form) for name, form in FMU_FORMS.items()}


def register_fmus(names: Sequence[str], resolve_path: Hook) -> None:
    """Make ``fmu = "name"`` (each of ``names``) the archive ``resolve_path(name, fmi_version=, kind=)``."""
    entry = BuiltinFMUs(names, resolve_path)
    for name in entry.names:
        FMUS[name] = entry


def register_fmu_parameters(fmu: str, names: Sequence[str], expand: Hook) -> None:
    """Let ``fmu = "<fmu>"`` components take ``names`` as parameters, expanded by ``expand``.

    Parameters
    ----------
    fmu : str
        The built-in FMU's name.
    names : sequence of str
        Parameter names that are not variables of the FMU (``"G0"``).
    expand : callable or str
        ``expand(params, base, where, context) -> params`` (see the module docstring), or its
        import path ``"module:name"``.
    """
    FMU_PARAMETERS[fmu] = (tuple(names), expand)


def fmu_parameters(fmu: str) -> tuple[tuple[str, ...], Callable[..., dict[str, Any]] | None]:
    """(extra parameter names, their ``expand``) of ``fmu = "<fmu>"``; ``((), None)`` for any other FMU.

    The hook is imported only when called (a scenario that does not use the names imports nothing).

    Parameters
    ----------
    fmu : str
        The component's ``fmu`` value (a built-in name, a variant ``name@...`` or a path).
    """
    load()
    entry = FMU_PARAMETERS.get(str(fmu).partition("@")[0])
    if entry is None:
        return (), None
    hook = entry[1]
    return entry[0], lambda *args: resolve(hook)(*args)


def load() -> None:
    """Call every installed study's ``register()`` once per process."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    for ep in sorted(metadata.entry_points(group=GROUP), key=lambda e: e.name):
        ep.load()()


def block_kinds() -> dict[str, BlockKind]:
    """The registered block kinds, name -> :class:`BlockKind`, after loading the installed plugins."""
    load()
    return BLOCK_KINDS


def tables() -> dict[str, Table]:
    """The registered extra scenario tables, name -> :class:`Table`, after loading the installed plugins."""
    load()
    return TABLES


def builtin_fmus() -> dict[str, BuiltinFMUs]:
    """The registered built-in FMU sets, name -> BuiltinFMUs, after loading the installed plugins."""
    load()
    return FMUS
