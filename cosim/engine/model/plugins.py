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

A *table* is an extra top-level scenario table (``[identify]``): ``check(d,
source)`` validates it when the scenario is parsed, and ``prepare(scenario,
run_dir) -> dict`` runs before a run builds its system and returns context
entries; ``for_validation(scenario) -> scenario`` gives the scenario that
``validate`` should check instead (a table whose product exists only after
it ran).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

#: The entry-point group studies register under.
GROUP = "cosim.plugins"


@dataclass(frozen=True)
class BlockKind:
    """A named block kind: ``factory`` builds it; ``signature`` lists its scenario parameters."""

    factory: Callable[..., Any]
    signature: Callable[..., Any] | None = None


@dataclass(frozen=True)
class Table:
    """An extra top-level scenario table and its hooks."""

    check: Callable[[dict[str, Any], str], None] | None = None
    prepare: Callable[[Any, Path], dict[str, Any]] | None = None
    for_validation: Callable[[Any], Any] | None = None


BLOCK_KINDS: dict[str, BlockKind] = {}
TABLES: dict[str, Table] = {}
#: block kind -> its FMU form for ``cosim export-ssp``: ``form(params, h, base, where)`` gives
#: ``(built-in FMU name, FMU parameters, block port -> FMU variable)``, or raises ``UserError`` saying
#: why this block cannot be written as that FMU
FMU_FORMS: dict[str, Callable[..., tuple[str, dict[str, Any], dict[str, str]]]] = {}
_loaded = False


def register_block(
    name: str, factory: Callable[..., Any], signature: Callable[..., Any] | None = None
) -> None:
    """Make ``block = "name"`` build ``factory(params, h, base, where, context)``."""
    BLOCK_KINDS[name] = BlockKind(factory, signature)


def register_table(name: str, check=None, prepare=None, for_validation=None) -> None:
    """Accept a top-level scenario table ``[name]`` with these hooks (see the module docstring)."""
    TABLES[name] = Table(check, prepare, for_validation)


def register_fmu_form(name: str, form: Callable[..., tuple[str, dict[str, Any], dict[str, str]]]) -> None:
    """Let ``cosim export-ssp`` write ``block = "name"`` as one of the built-in FMUs (see FMU_FORMS)."""
    FMU_FORMS[name] = form


def fmu_forms() -> dict[str, Callable[..., tuple[str, dict[str, Any], dict[str, str]]]]:
    load()
    return FMU_FORMS


def load() -> None:
    """Call every installed study's ``register()`` once per process."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    for ep in sorted(metadata.entry_points(group=GROUP), key=lambda e: e.name):
        ep.load()()


def block_kinds() -> dict[str, BlockKind]:
    load()
    return BLOCK_KINDS


def tables() -> dict[str, Table]:
    load()
    return TABLES
