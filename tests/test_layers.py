"""The import graph of cosim/, controller/ and fmus/ obeys ARCHITECTURE.md, and has no cycle.

Every ``import`` and ``from ... import`` is an edge, wherever it stands: at
module level, inside functions and under ``if TYPE_CHECKING:``, because an
import placed in a function is a dependency all the same.  The allowed edges
are read from the fenced ``layers`` table of ARCHITECTURE.md, so the document
and this test cannot drift apart.  The checker is run on a copy of the tree
with a forbidden import (and a cycle) injected, to show that it fails.
"""

from __future__ import annotations

import ast
import functools
import re
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("cosim", "controller", "fmus")


def read_layers(architecture: Path) -> dict[str, tuple[str, ...]]:
    """The ``layers`` table of ARCHITECTURE.md: layer -> the modules (prefixes) it may import."""
    m = re.search(r"^```layers\n(.*?)^```", architecture.read_text(), re.M | re.S)
    assert m, f"{architecture}: no ```layers block"
    layers = {}
    for line in m.group(1).splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            layer, *allowed = line.replace("->", " ").split()
            layers[layer] = tuple(allowed)
    return layers


def module_name(root: Path, path: Path) -> str:
    """The import name: the top-level folders controller/, fmus/ install as cosim.controller, cosim.fmus."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    if parts[0] != "cosim":
        parts.insert(0, "cosim")
    return ".".join(parts)


def modules(root: Path) -> dict[str, Path]:
    """Dotted name -> file, for every Python file of our packages (build output excluded)."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            if "_build" in path.parts or "__pycache__" in path.parts:
                continue
            out[module_name(root, path)] = path
    return out


def _resolve(name: str, known: dict[str, Path]) -> str | None:
    """The longest known module that ``name`` is or lies in (None: not ours)."""
    while name:
        if name in known:
            return name
        name = name.rpartition(".")[0]
    return None


@functools.cache
def _import_nodes(text: str) -> tuple[tuple[int, tuple[str, ...], int, str | None], ...]:
    """(line, names, level, module) of every import statement in ``text``; level -1: ``import a.b``.

    Keyed by the file's text: the checker tests below copy the tree and change two files, so the
    other files are read once per session instead of once per call (the parse is most of its time).
    """
    out = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            out.append((node.lineno, tuple(a.name for a in node.names), -1, None))
        elif isinstance(node, ast.ImportFrom):
            out.append((node.lineno, tuple(a.name for a in node.names), node.level, node.module))
    return tuple(out)


def imports(root: Path) -> dict[str, list[tuple[str, int]]]:
    """Module -> [(imported module of ours, line)], counting every import statement in the file."""
    known = modules(root)
    graph: dict[str, list[tuple[str, int]]] = {}
    for mod, path in known.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        edges = []
        text = path.read_text()
        try:
            nodes = _import_nodes(text)
        except SyntaxError:
            ast.parse(text, str(path))  # the same error, naming the file
            raise
        for lineno, names, level, module in nodes:
            targets: list[str] = []
            if level < 0:  # import a.b
                targets = list(names)
            else:
                if level:
                    base = package.split(".")
                    base = base[: len(base) - level + 1]
                    src = ".".join(base + ([module] if module else []))
                else:
                    src = module or ""
                # `from pkg import mod` imports the module pkg.mod; `from mod import name` imports mod
                targets = [f"{src}.{a}" if f"{src}.{a}" in known else src for a in names]
            for t in targets:
                r = _resolve(t, known)
                if r is not None and r != mod:
                    edges.append((r, lineno))
        graph[mod] = edges
    return graph


def layer_of(mod: str, layers: dict[str, tuple[str, ...]]) -> str:
    best = [name for name in layers if mod == name or mod.startswith(name + ".")]
    assert best, f"module {mod} is in no layer of ARCHITECTURE.md"
    return max(best, key=len)


def _within(mod: str, prefix: str) -> bool:
    return mod == prefix or mod.startswith(prefix + ".")


def forbidden_edges(root: Path, layers: dict[str, tuple[str, ...]]) -> list[str]:
    """Imports that the layers table does not allow, as ``file:line: a -> b (layer x may import ...)``."""
    known = modules(root)
    out = []
    for mod, edges in imports(root).items():
        layer = layer_of(mod, layers)
        for target, line in edges:
            if not any(_within(target, allowed) for allowed in layers[layer]):
                rel = known[mod].relative_to(root)
                out.append(f"{rel}:{line}: {mod} -> {target} (layer {layer} may import only "
                           f"{', '.join(layers[layer])})")
    return out


def cycles(root: Path) -> list[list[str]]:
    """One cycle path (a -> b -> ... -> a) per strongly connected component of more than one module."""
    graph = {m: sorted({t for t, _ in e}) for m, e in imports(root).items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[list[str]] = []

    def strong(v: str) -> None:  # Tarjan
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    paths = []
    for comp in comps:  # a shortest way back to the start, to show the cycle
        start, members = comp[0], set(comp)
        prev: dict[str, str] = {}
        todo, seen = [start], {start}
        while todo:
            v = todo.pop(0)
            for w in graph[v]:
                if w == start:
                    path = [start]
                    while v != start:
                        path.insert(1, v)
                        v = prev[v]
                    paths.append([*path, start])
                    todo = []
                    break
                if w in members and w not in seen:
                    seen.add(w)
                    prev[w] = v
                    todo.append(w)
    return paths


LAYERS = read_layers(ROOT / "ARCHITECTURE.md")


def test_every_module_is_in_a_layer():
    for mod in modules(ROOT):
        layer_of(mod, LAYERS)


def test_imports_follow_architecture_md():
    bad = forbidden_edges(ROOT, LAYERS)
    assert bad == [], "imports ARCHITECTURE.md does not allow:\n" + "\n".join(bad)


def test_no_import_cycles():
    found = cycles(ROOT)
    assert found == [], "import cycles:\n" + "\n".join(" -> ".join(c) for c in found)


def test_imports_inside_functions_and_type_checking_count():
    graph = imports(ROOT)
    # cosim.commands.run imports cosim inside run(); cosim.api imports the engine's run loop
    # in functions and under TYPE_CHECKING only
    assert any(t == "cosim" for t, _ in graph["cosim.commands.run"])
    api = {t for t, _ in graph["cosim.api"]}
    assert {"cosim.engine.run", "cosim.study.paper", "cosim.engine.model.system"} <= api
    # relative: from . import package
    assert any(t == "cosim.fmus.package" for t, _ in graph["cosim.fmus.build"])


def _copy_tree(tmp: Path) -> Path:
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, tmp / pkg, ignore=shutil.ignore_patterns("_build", "__pycache__", "*.so"))
    return tmp


def _inject(path: Path, code: str) -> None:
    path.write_text(path.read_text() + "\n\n" + code + "\n")


def test_checker_fails_on_a_forbidden_import_in_a_function(tmp_path):
    root = _copy_tree(tmp_path)
    assert forbidden_edges(root, LAYERS) == [] and cycles(root) == []
    _inject(root / "cosim" / "engine" / "model" / "system.py",
            "def _sneaky():\n    from cosim.study.report import write_report\n    return write_report")
    _inject(root / "controller" / "sections.py",
            "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import cosim.fmus.plants")
    bad = sorted(forbidden_edges(root, LAYERS))
    assert len(bad) == 2, bad
    assert bad[0].startswith("controller/sections.py:")
    assert "cosim.controller.sections -> cosim.fmus.plants" in bad[0]
    assert bad[1].startswith("cosim/engine/model/system.py:")
    assert "cosim.engine.model.system -> cosim.study.report" in bad[1]
    assert "layer cosim.engine may import only cosim.engine, cosim._cbuild" in bad[1]


def test_checker_fails_on_a_cycle_and_shows_it(tmp_path):
    root = _copy_tree(tmp_path)
    # allowed edges (both in the engine), but round: errors -> suggest -> errors
    _inject(root / "cosim" / "engine" / "errors.py",
            "def _f():\n    from cosim.engine.model import suggest\n")
    _inject(root / "cosim" / "engine" / "model" / "suggest.py",
            "def _g():\n    from cosim.engine.errors import UserError\n")
    assert forbidden_edges(root, LAYERS) == []
    assert cycles(root) == [["cosim.engine.errors", "cosim.engine.model.suggest", "cosim.engine.errors"]]


def test_pyproject_installs_every_package_folder():
    """The wheel's explicit package list (pyproject.toml) names every folder with an ``__init__.py``."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    folders = {m for m, p in modules(ROOT).items() if p.name == "__init__.py"}
    assert (ROOT / "scenarios" / "__init__.py").is_file()  # data, so outside the layers, but a package
    assert folders | {"cosim.scenarios"} == listed


@pytest.mark.process
def test_importing_the_engine_loads_neither_the_controller_nor_the_fmus_package():
    """Transitively: importing a module runs its packages' ``__init__`` and everything they import,
    which the static edges above do not show (issue 21: the engine reached the adaptive law and
    the plant definitions through ``controller._cbuild`` and ``fmus``)."""
    import json
    import subprocess
    import sys

    code = ("import json, sys\n"
            "import cosim.engine.run, cosim.engine.process.isolate, cosim.engine.process.child\n"
            "import cosim.engine.ssp.write, cosim.engine.step.native_loop\n"
            "print(json.dumps(sorted(m for m in sys.modules\n"
            "                        if m.startswith(('cosim.controller', 'cosim.fmus', 'cosim.study')))))")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout) == []
