"""The modules of user blocks (``block = "module:Class"``), loaded from the scenario's folders by path.

A module found in the scenario's folder or its ``[run] python_path`` folders is executed from its
file under a name of its own, ``_cosim_block_<digest>_<name>`` (the digest of the file's resolved
path, size and modification time), never under its bare name: two scenarios in different folders
that each bring a ``myblk.py`` run their own file in one process (``cosim.simulate(...,
isolated=False)`` ran the first folder's cached module for the second, issue 24 item 8), and an
edited file is executed again.  A package (``"mypkg.blocks:G"``) gets the unique name at its top, so
its relative imports work.  A module found in none of these folders is imported by name as usual
(an installed package).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

PREFIX = "_cosim_block_"

#: unique top-level name -> the user's own name of that module (for run.json and messages)
_USER_NAMES: dict[str, str] = {}


def user_folders(scenario: Any) -> list[Path]:
    """The folders a scenario's user blocks are looked up in, resolved.

    Parameters
    ----------
    scenario : Scenario
        The scenario: its own folder first, then its ``[run] python_path`` entries (relative
        ones relative to that folder).
    """
    base = Path(scenario.base)
    folders = [base] + [Path(p) if Path(p).is_absolute() else base / p
                        for p in scenario.run.get("python_path", [])]
    return [f.resolve() for f in folders]


def _top_file(folder: Path, top: str) -> tuple[Path, bool] | None:
    """(the file to execute, is a package) of the top-level module ``top`` in ``folder``, if there."""
    module = folder / f"{top}.py"
    if module.is_file():
        return module, False
    init = folder / top / "__init__.py"
    if init.is_file():
        return init, True
    return None


def import_user_module(mod_name: str, folders: Sequence[Path]) -> ModuleType:
    """``mod_name`` from the first of ``folders`` that holds it, under a unique name; else by name.

    Raises what importing raises (``ImportError``, or the module's own exception).

    Parameters
    ----------
    mod_name : str
        The module as the scenario names it (``myblk``, ``mypkg.blocks``).
    folders : sequence of path
        Where to look for its file (:func:`user_folders`), in order.
    """
    parts = mod_name.split(".")
    found = next(((f, *hit) for f in folders if (hit := _top_file(Path(f), parts[0]))), None)
    if found is None:
        return importlib.import_module(mod_name)
    _, file, package = found
    st = file.stat()
    key = f"{file.resolve()}\0{st.st_size}\0{st.st_mtime_ns}".encode()
    unique = f"{PREFIX}{hashlib.sha256(key).hexdigest()[:16]}_{parts[0]}"
    if unique not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            unique, file, submodule_search_locations=[str(file.parent)] if package else None)
        module = importlib.util.module_from_spec(spec)
        sys.modules[unique] = module
        _USER_NAMES[unique] = parts[0]
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[unique]
            raise
    return importlib.import_module(".".join([unique, *parts[1:]]))


def user_name(module_name: str) -> str:
    """The name the scenario gave a module loaded here (``myblk``), for any other module its own.

    Parameters
    ----------
    module_name : str
        A module's ``__name__`` (a class's ``__module__``).
    """
    top, dot, rest = module_name.partition(".")
    return _USER_NAMES.get(top, top) + dot + rest


def plain(text: str) -> str:
    """``text`` (an import error's message) with the unique names given back as the user's.

    Parameters
    ----------
    text : str
        The message.
    """
    return re.sub(rf"{PREFIX}[0-9a-f]{{16}}_", "", text)
