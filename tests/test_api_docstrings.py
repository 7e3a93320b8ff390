"""Every name ``cosim`` exports is documented, NumPy style, with every parameter of its signature.

In the manner of python-control's docstring test: the "Parameters" section of
each public function (and of each exported class and its public methods) is
parsed, and every parameter of the signature must appear in it; a documented
name the signature does not have is an error as well.  The checker is shown to
fail on small functions defined here.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import pydoc
import re
from pathlib import Path

import pytest

import cosim

_HEADER = re.compile(r"^(\w[\w ]*)\n-{3,}$", re.M)
_SECTIONS_FOR_CLASS = ("Parameters", "Attributes")


def sections(doc: str) -> dict[str, str]:
    """NumPy-style docstring sections: title -> body (up to the next ``Title\\n-----``)."""
    doc = inspect.cleandoc(doc)
    heads = list(_HEADER.finditer(doc))
    out = {"": doc[: heads[0].start()] if heads else doc}
    for i, m in enumerate(heads):
        end = heads[i + 1].start() if i + 1 < len(heads) else len(doc)
        out[m.group(1).strip()] = doc[m.end():end]
    return out


def documented_names(body: str) -> set[str]:
    """Names of a Parameters/Attributes body: its unindented lines, ``a, b : type`` style."""
    names: set[str] = set()
    for line in body.splitlines():
        if not line.strip() or line[0].isspace():
            continue
        for part in line.split(" : ", 1)[0].split(","):
            part = part.strip().lstrip("*")
            if part:
                names.add(part)
    return names


def signature_names(fn) -> list[str]:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return []
    names = list(sig.parameters)
    # a method's self/cls is not documented; a module function may take a parameter called cls
    if names and names[0] in ("self", "cls") and "." in getattr(fn, "__qualname__", ""):
        names = names[1:]
    return names


def check_callable(qualname: str, fn, sections_: tuple[str, ...] = ("Parameters",)) -> list[str]:
    """Problems of one function's docstring (empty: fine)."""
    doc = inspect.getdoc(fn)
    if not doc or not doc.strip():
        return [f"{qualname}: no docstring"]
    params = signature_names(fn)
    secs = sections(doc)
    documented = set().union(*(documented_names(secs.get(s, "")) for s in sections_))
    problems = []
    if params and not any(s in secs for s in sections_):
        problems.append(f"{qualname}: has parameters {params} but no {' or '.join(sections_)} section")
    else:
        problems += [f"{qualname}: parameter {p!r} is not documented" for p in params if p not in documented]
        if "Parameters" in secs:
            extra = documented_names(secs["Parameters"]) - set(params)
            problems += [f"{qualname}: documents {p!r}, which it does not have" for p in sorted(extra)]
    return problems


def check_class(name: str, cls: type) -> list[str]:
    """The class docstring documents the constructor; each public method is checked like a function."""
    if not (inspect.getdoc(cls) or "").strip() or cls.__doc__ is None:
        return [f"{name}: no docstring"]
    problems = []
    if "__init__" in vars(cls) or hasattr(cls, "__dataclass_fields__"):
        init_params = signature_names(cls.__init__)
        secs = sections(cls.__doc__)
        documented = set().union(*(documented_names(secs.get(s, "")) for s in _SECTIONS_FOR_CLASS))
        problems += [f"{name}: constructor parameter {p!r} is not documented"
                     for p in init_params if p not in documented]
    for attr, value in vars(cls).items():
        if attr.startswith("_"):
            continue
        if isinstance(value, property):
            if not (value.__doc__ or "").strip():
                problems.append(f"{name}.{attr}: property without a docstring")
            continue
        fn = value.__func__ if isinstance(value, classmethod | staticmethod) else value
        if inspect.isfunction(fn):
            problems += check_callable(f"{name}.{attr}", fn)
    return problems


def check(name: str, obj) -> list[str]:
    if inspect.isclass(obj):
        return check_class(name, obj)
    if callable(obj):
        return check_callable(name, obj)
    return []


# --- the checker itself can fail ---------------------------------------------------------------------


def _good(a: int, b: str = "x", *rest, flag: bool = False) -> None:
    """Fine.

    Parameters
    ----------
    a, b : int, str
        Two.
    *rest
        More.
    flag : bool
        A flag.
    """


def _missing(a: int, forgotten: float) -> None:
    """Forgets one.

    Parameters
    ----------
    a : int
        Documented.

    Returns
    -------
    forgotten
        (named in Returns, which does not count)
    """


def _no_section(a: int) -> None:
    """Says nothing about ``a``."""


def _stale(a: int) -> None:
    """Documents one it no longer has.

    Parameters
    ----------
    a : int
    b : int
        Removed long ago.
    """


class _Klass:
    """A class whose constructor argument is undocumented.

    Parameters
    ----------
    x : int
    """

    def __init__(self, x: int, y: int) -> None:
        self.x, self.y = x, y

    def method(self, z: int) -> None:
        """Undocumented z."""


def test_checker_accepts_a_documented_function():
    assert check_callable("_good", _good) == []


def test_checker_fails_on_an_undocumented_parameter():
    assert check_callable("_missing", _missing) == ["_missing: parameter 'forgotten' is not documented"]


def test_checker_fails_without_a_parameters_section():
    assert check_callable("_no_section", _no_section) == [
        "_no_section: has parameters ['a'] but no Parameters section"
    ]


def test_checker_fails_on_a_parameter_the_signature_lost():
    assert check_callable("_stale", _stale) == ["_stale: documents 'b', which it does not have"]


def test_checker_fails_on_a_class_and_its_methods():
    assert check_class("_Klass", _Klass) == [
        "_Klass: constructor parameter 'y' is not documented",
        "_Klass.method: has parameters ['z'] but no Parameters section",
    ]


# --- the real API ------------------------------------------------------------------------------------


def test_all_is_declared_and_resolves():
    assert isinstance(cosim.__all__, list) and len(set(cosim.__all__)) == len(cosim.__all__)
    for name in cosim.__all__:
        assert getattr(cosim, name) is not None, name
    for name in ("load_scenario", "validate", "simulate", "read_signals", "report", "sweep",
                 "Scenario", "RunResult", "UserError", "SimulationError"):
        assert name in cosim.__all__


@pytest.mark.parametrize("name", cosim.__all__)
def test_every_exported_name_is_documented(name):
    problems = check(name, getattr(cosim, name))
    assert problems == [], "\n".join(problems)


def test_help_shows_the_api_and_nothing_internal():
    text = pydoc.render_doc(cosim, renderer=pydoc.plaintext)
    funcs = text.split("\nFUNCTIONS\n", 1)[1].split("\nDATA\n", 1)[0]
    shown = set(re.findall(r"^    (\w+)\(", funcs, re.M))
    assert shown == {n for n in cosim.__all__ if inspect.isfunction(getattr(cosim, n))}
    contents = text.split("\nPACKAGE CONTENTS\n", 1)[1].split("\n\n", 1)[0].split()
    # the rooms and the front end (a wheel also lists controller, fmus and scenarios, installed
    # under cosim; an editable install maps them from the checkout's top-level folders)
    rooms = [c for c in contents if c not in ("(package)", "controller", "fmus", "scenarios")]
    # peer: the reference peer of the UdpPeer block (python -m cosim.peer), a front end like cli
    assert rooms == ["_cbuild", "api", "cli", "commands", "engine", "peer", "study"]
    for internal in ("run_child", "native", "suggest", "plan", "recorder"):
        assert not re.search(rf"^    {internal}\b", text, re.M), internal


@pytest.mark.process
def test_import_cosim_stays_light():
    # the API's heavy parts (fmpy, scipy, control, pandas) load on first use
    import subprocess
    import sys

    heavy = "('fmpy', 'scipy', 'control', 'pandas')"
    code = f"import sys, cosim; print(sorted(m for m in {heavy} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


# --- the public modules of the engine, the study and the controller ------------------------------------

#: the packages whose public modules users reach (``cosim.fmus`` has its own API names above and below)
PUBLIC_PACKAGES = ("cosim.engine", "cosim.study", "cosim.controller")
#: definitions whose NumPy sections are still incomplete (one qualified name a line); the test fails on
#: a gap not listed here and on a listed name that no longer has one, so this list only shrinks
GAPS_FILE = Path(__file__).with_name("docstring_gaps.txt")


def public_modules() -> list[str]:
    names = []
    for pkg in PUBLIC_PACKAGES:
        names.append(pkg)
        for info in pkgutil.walk_packages(importlib.import_module(pkg).__path__, pkg + "."):
            if not any(part.startswith("_") for part in info.name.split(".")):
                names.append(info.name)
    return names


def definitions(modname: str):
    """(qualified name, object) of each public function and class a module defines (not imports)."""
    mod = importlib.import_module(modname)
    for attr, obj in sorted(vars(mod).items()):
        if attr.startswith("_") or getattr(obj, "__module__", None) != modname:
            continue
        if inspect.isfunction(obj) or inspect.isclass(obj):
            yield f"{modname}.{attr}", obj


def missing_docstrings(qualname: str, obj) -> list[str]:
    """A definition, or a public method or property of a class, without any docstring."""
    if not (inspect.getdoc(obj) or "").strip() or obj.__doc__ is None:
        return [qualname]
    out = []
    if inspect.isclass(obj):
        for attr, value in vars(obj).items():
            if attr.startswith("_"):
                continue
            fn = value.fget if isinstance(value, property) else value
            fn = fn.__func__ if isinstance(fn, classmethod | staticmethod) else fn
            # an override without its own docstring shows its base class's (as autodoc does)
            if (inspect.isfunction(fn) or isinstance(value, property)) and not (
                    inspect.getdoc(getattr(obj, attr)) or "").strip():
                out.append(f"{qualname}.{attr}")
    return out


def test_the_walk_finds_the_rooms():
    mods = public_modules()
    for m in ("cosim.engine.model.scenario", "cosim.engine.step.plan", "cosim.study.sweep.spec",
              "cosim.controller.adaptive"):
        assert m in mods
    assert not any("._" in m for m in mods)
    assert len(mods) > 50


@pytest.mark.parametrize("modname", public_modules())
def test_every_public_definition_has_a_docstring(modname):
    mod = importlib.import_module(modname)
    assert (mod.__doc__ or "").strip(), f"{modname}: no module docstring"
    missing = [m for q, obj in definitions(modname) for m in missing_docstrings(q, obj)]
    assert missing == [], f"{modname}: no docstring on {missing}"


def test_numpy_sections_complete_except_the_listed_gaps():
    lines = GAPS_FILE.read_text().splitlines()
    listed = {ln.strip() for ln in lines if ln.strip() and not ln.startswith("#")}
    gaps: dict[str, list[str]] = {}
    for modname in public_modules():
        for q, obj in definitions(modname):
            for problem in check(q, obj):
                gaps.setdefault(problem.split(":", 1)[0], []).append(problem)
    new = sorted(q for q in gaps if q not in listed)
    assert new == [], "undocumented parameters:\n" + "\n".join(p for q in new for p in gaps[q])
    fixed = sorted(q for q in listed if q not in gaps)
    assert fixed == [], f"now documented, remove from {GAPS_FILE.name}: {fixed}"


def test_the_api_pages_names_have_complete_numpy_sections():
    """What the API reference shows of ``cosim.controller`` and ``cosim.fmus`` is fully documented."""
    problems = []
    for line in (Path(__file__).parents[1] / "docs" / "api.rst").read_text().splitlines():
        m = re.match(r"\.\. auto(?:function|class|exception):: (cosim\.(?:controller|fmus)\.\S+)", line)
        if m:
            modname, _, attr = m.group(1).rpartition(".")
            problems += check(m.group(1), getattr(importlib.import_module(modname), attr))
    assert problems == [], "\n".join(problems)
