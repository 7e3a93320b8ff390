"""Python blocks: the components of a system that are not FMUs.

The block protocol (any class, referenced from a scenario as ``"module:Class"``)::

    class MyBlock:
        inputs = ("in1", "in2")              # input port names, in order
        outputs = ("out",)                   # output port names, in order
        feedthrough = {"out": ("in1",)}      # optional: outputs that depend on the *current* inputs
        def __init__(self, h, **parameters)  # h (communication step) is passed if accepted
        def output(self, t, u): ...          # -> sequence of floats, one per output
        def update(self, t, u): ...          # end of the communication step; advance the state

``u`` is a list of floats in the order of ``inputs`` holding this step's
values (for inputs an output feeds through from, they are current when
``output`` is called; the others still hold the previous step's values).
Optional methods ``freeze``, ``unfreeze``, ``enable``, ``disable`` make the
block a target of those scenario events.  Optional attributes:

- ``settable = ("k", ...)``: the names ``set`` events may change, applied by
  the block's ``set(name, value)`` if it has one, else as attributes;
- ``signal_names = ("e", ...)`` with ``signal_values``, a float64 numpy array
  of the same length that the block updates *in place*: internal signals the
  ``[record]`` table can name (the recorder reads the array's memory).

The module is imported with the scenario's folder and its ``[run]
python_path`` entries (relative to that folder) on ``sys.path``, in the run,
the validation and every sweep worker alike.  The class must be a class that
declares ``inputs``, ``outputs``, ``output`` and ``update`` itself (checked before it is called:
a function such as ``os:system`` or a class such as ``subprocess:Popen`` is refused unconstructed).  The
protocol is checked when the block is built and at the first step: a block
whose ``output`` returns something other than one finite float per output
fails the run (exit 1) with the component, the time and what was expected;
later steps check the recorded and bus values of block outputs once per
chunk of steps for NaN/inf.

Native forms (optional; the C run loop of ``cosim.engine.step.native_loop`` calls them instead of
``output``/``update``, which must act on the same state: the first step runs in Python)::

        def native_scalar(self):  # one input, one output: (out, upd, handle) as C addresses
            # double out(void *handle, double t);  void upd(void *handle, double x)
        def native_block(self):   # any sizes: (out, upd, handle, n_in, n_out)
            # void out(void *handle, double t, double *y);  void upd(void *handle, const double *u)

A block without one (or with ``native_scalar`` but another shape) runs in the Python engine, and
run.json's ``engine_note`` says why.

Built-ins: ``Sum``, ``Gain``, ``Delay``.  Installed studies add kinds of their
own (``cosim.engine.model.plugins``); the jitter study adds ``AdaptiveController`` and
``FixedController`` (``cosim.study.controllers``).
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import math
import numbers
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cosim.engine.errors import UserError
from cosim.engine.model import plugins
from cosim.engine.model.suggest import did_you_mean
from cosim.engine.model.udp import UdpPeer
from cosim.engine.model.usermodules import import_user_module, plain, user_folders, user_name


class Sum:
    """out = sum_i signs[i] * in_{i+1} (direct feedthrough), e.g. y = G[u] + d of eq. (1)."""

    feedthrough: dict[str, tuple[str, ...]]

    def __init__(self, signs: list[float] = (1.0, 1.0)) -> None:
        self.signs = [float(s) for s in signs]
        self.inputs = tuple(f"in{i + 1}" for i in range(len(self.signs)))
        self.outputs = ("out",)
        self.feedthrough = {"out": self.inputs}

    def output(self, t: float, u: list[float]) -> tuple[float]:
        """The signed sum of the inputs, in their order (eq. (1): y = G[u] + d).

        Parameters
        ----------
        t : float
            Time of the communication point (s).
        u : list of float
            The input values, in the order of ``inputs``.
        """
        acc = 0.0
        for s, x in zip(self.signs, u, strict=True):
            acc += s * x
        return (acc,)

    def update(self, t: float, u: list[float]) -> None:
        """Nothing: a sum has no state.

        Parameters
        ----------
        t : float
            Time of the communication point (s).
        u : list of float
            The input values, in the order of ``inputs``.
        """
        return None


class Gain:
    """out = k * in (direct feedthrough)."""

    inputs = ("in",)
    outputs = ("out",)
    feedthrough = {"out": ("in",)}

    def __init__(self, k: float = 1.0) -> None:
        self.k = float(k)

    def output(self, t: float, u: list[float]) -> tuple[float]:
        """k times the input.

        Parameters
        ----------
        t : float
            Time of the communication point (s).
        u : list of float
            The input values, in the order of ``inputs``.
        """
        return (self.k * u[0],)

    def update(self, t: float, u: list[float]) -> None:
        """Nothing: a gain has no state.

        Parameters
        ----------
        t : float
            Time of the communication point (s).
        u : list of float
            The input values, in the order of ``inputs``.
        """
        return None


class Delay:
    """out(t_k) = in(t_{k-1}): a one-communication-step delay (no feedthrough)."""

    inputs = ("in",)
    outputs = ("out",)
    feedthrough: dict[str, tuple[str, ...]] = {}

    def __init__(self, initial: float = 0.0) -> None:
        self.state = float(initial)

    def output(self, t: float, u: list[float]) -> tuple[float]:
        """The input of the previous step (the held state).

        Parameters
        ----------
        t : float
            Time of the communication point (s).
        u : list of float
            The input values, in the order of ``inputs``.
        """
        return (self.state,)

    def update(self, t: float, u: list[float]) -> None:
        """Hold this step's input for the next step's output.

        Parameters
        ----------
        t : float
            Time of the communication point (s).
        u : list of float
            The input values, in the order of ``inputs``.
        """
        self.state = u[0]


class ScalarBlock:
    """Base of one-input, one-output blocks without feedthrough that the step plan calls directly.

    A subclass provides ``output_scalar(t) -> float`` and ``update_scalar(t, x)``;
    the plan then calls those two bound methods with floats, skipping the list
    packing of the general protocol (a controller at every communication step).
    """

    feedthrough: dict[str, tuple[str, ...]] = {}

    def output(self, t: float, u: list[float]) -> tuple[float]:
        """The wrapped block's scalar output.

        Parameters
        ----------
        t : float
            Time of the communication point (s).
        u : list of float
            The input values, in the order of ``inputs``.
        """
        return (self.output_scalar(t),)

    def update(self, t: float, u: list[float]) -> None:
        """Pass the single input to the wrapped block's scalar update.

        Parameters
        ----------
        t : float
            Time of the communication point (s).
        u : list of float
            The input values, in the order of ``inputs``.
        """
        self.update_scalar(t, u[0])


BUILTIN = {"Sum": Sum, "Gain": Gain, "Delay": Delay, "UdpPeer": UdpPeer}
EVENT_METHODS = ("freeze", "unfreeze", "enable", "disable")


#: annotation names -> the TOML/Python value types they take (an int is a float, a bool is neither)
_TYPES: dict[str, tuple[type, ...]] = {
    "int": (numbers.Integral,), "float": (numbers.Real,), "str": (str,), "bool": (bool, np.bool_)}


def value_type_problem(param: inspect.Parameter, value: Any) -> str | None:
    """Why ``value`` does not fit a constructor parameter's annotation (``int``, ``float | None`` ...).

    Only plain annotations are judged (``int``, ``float``, ``str``, ``bool``, ``list[...]`` and unions of
    them with ``None``); anything else (``Any``, arrays, a model) is left to the constructor.

    Parameters
    ----------
    param : inspect.Parameter
        The constructor parameter, with its annotation.
    value : Any
        The value a scenario gives it.
    """
    ann = param.annotation
    text = ann if isinstance(ann, str) else getattr(ann, "__name__", None)
    if not isinstance(text, str):
        return None
    kinds: list[type] = []
    for part in (p.strip() for p in text.split("|")):
        if part == "None":
            continue
        if part.startswith("list[") or part == "list":
            kinds += [list, tuple]
        elif part in _TYPES:
            kinds += _TYPES[part]
        else:
            return None
    if not kinds:
        return None
    if isinstance(value, bool | np.bool_) and bool not in kinds:
        ok = False
    else:
        ok = isinstance(value, tuple(kinds))
    if ok:
        return None
    return f"expected {text.replace(' | None', '')}, got {value!r} ({type(value).__name__})"


def call_with_params(cls: Any, params: dict[str, Any], h: float, where: str, label: str) -> Any:
    """Build a block class with the scenario's parameters (and ``h`` if its constructor takes it).

    A bad or missing parameter is a UserError naming it.

    Parameters
    ----------
    cls : type
        The block class.
    params : dict
        The component's ``parameters``.
    h : float
        The communication step (s).
    where : str
        Where in the scenario, for messages.
    label : str
        The block's name, for messages.
    """
    try:
        sig = inspect.signature(cls)
    except (TypeError, ValueError):
        sig = None
    kwargs = dict(params)
    if sig is not None:
        names = list(sig.parameters)
        accepts_any = any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values())
        if "h" in sig.parameters and "h" not in kwargs:
            kwargs["h"] = h
        if not accepts_any:
            for key in kwargs:
                if key not in sig.parameters:
                    raise UserError(
                        f"{where} key 'parameters.{key}': {label} has no parameter {key!r}"
                        f"{did_you_mean(key, [n for n in names if n != 'self'])}"
                    )
        for key, value in params.items():
            problem = value_type_problem(sig.parameters[key], value) if key in sig.parameters else None
            if problem:
                raise UserError(f"{where} key 'parameters.{key}': {label}: {problem}")
    try:
        return cls(**kwargs)
    except UserError:
        raise
    except (TypeError, ValueError) as exc:
        raise UserError(f"{where} parameters: {label} rejected them: {exc}") from None
    except (Exception, SystemExit) as exc:  # any other error of the constructor (also sys.exit): bad input
        raise UserError(
            f"{where} parameters: building {label} failed: {type(exc).__name__}: {exc}"
            f"{user_frames(exc.__traceback__)}"
        ) from None


def make_block(
    spec: str, params: dict[str, Any], h: float, base: Path, where: str,
    context: dict[str, Any] | None = None, folders: Sequence[Path] = (),
) -> Any:
    """Build a block object from a scenario ``block = ...`` and its ``parameters``.

    ``spec`` is a built-in (``Sum``, ``Gain``, ``Delay``), a kind an installed
    study registered (``cosim.engine.model.plugins``), or ``"module:Class"``, whose module is
    loaded from the first of ``folders`` holding it (default: ``base``; see
    ``cosim.engine.model.usermodules``).
    """
    kinds = plugins.block_kinds()
    if spec in BUILTIN:
        block = call_with_params(BUILTIN[spec], params, h, where, f"block {spec}")
    elif spec in kinds:
        block = kinds[spec].factory(dict(params), h, base, where, context or {})
    elif ":" in spec:
        cls = import_block_class(spec, where, folders or [Path(base).resolve()])
        block = call_with_params(cls, params, h, where, spec)
    else:
        raise UserError(
            f"{where} key 'block': unknown block {spec!r}"
            f"{did_you_mean(spec, list(BUILTIN) + list(kinds), False)} "
            'Use a built-in name or "module:Class".'
        )
    check_protocol(block, spec, where)
    return block


def add_import_path(scenario: Any) -> list[str]:
    """Put the scenario's folder and its ``[run] python_path`` entries on ``sys.path``, last.

    Called before the blocks are built (``cosim.engine.model.system.build_system``), so ``"module:Class"``
    finds a module next to the scenario in whatever process builds the system: the run's child, the
    validation, each sweep worker.  Relative ``python_path`` entries are relative to the scenario's
    folder.  Only when the scenario names a ``"module:Class"`` block, and after the standard library
    and the installed packages: a stray ``lxml.py`` beside a scenario of built-ins (or beside one that
    names its own blocks) is never imported in their place.  Returns the folders added.
    """
    if not any(":" in str(c.get("block", "")) for c in scenario.components.values()):
        return []
    added = []
    for f in user_folders(scenario):
        s = str(f)
        if s not in sys.path:
            sys.path.append(s)
            added.append(s)
    return added


def import_block_class(spec: str, where: str, folders: Sequence[Path] = ()) -> type:
    """The class of ``"module:Class"``; ``UserError`` when it cannot be imported or is not a class.

    The module is loaded from the first of ``folders`` holding it, by path under a name of its
    own (``cosim.engine.model.usermodules``), else imported by name.  Only classes are accepted,
    and nothing is called here: ``"os:system"`` is refused as a function before its "parameters"
    could reach it.
    """
    mod_name, _, cls_name = spec.partition(":")
    try:
        mod = import_user_module(mod_name, folders)
    except ImportError as exc:
        raise UserError(
            f"{where} key 'block': cannot import module {mod_name!r} ({plain(str(exc))}). The scenario's "
            "folder and [run] python_path = [...] (relative to it) are on the import path."
        ) from None
    except Exception as exc:  # the module's own code failed while importing: say where
        raise UserError(
            f"{where} key 'block': importing module {mod_name!r} failed: {type(exc).__name__}: "
            f"{plain(str(exc))}{user_frames(exc.__traceback__)}"
        ) from None
    cls = getattr(mod, cls_name, None)
    if cls is None:
        raise UserError(
            f"{where} key 'block': module {mod_name!r} has no class {cls_name!r}"
            f"{did_you_mean(cls_name, [n for n in dir(mod) if not n.startswith('_')], False)}"
        )
    if not inspect.isclass(cls):
        raise UserError(
            f"{where} key 'block': {spec} is a {type(cls).__name__}, not a class; a block must be a "
            "class following the block protocol (see cosim.engine.model.blocks). It was not called."
        )
    _check_block_class(cls, spec, where)
    return cls


def _check_block_class(cls: type, spec: str, where: str) -> None:
    """A class is a block only if it declares the protocol on the class itself; checked before it is called.

    Constructing an arbitrary class can run anything (``subprocess:Popen`` with ``shell = true``), so
    ``inputs`` and ``outputs`` (tuples of port names) and the methods ``output`` and ``update`` must be
    attributes of the class, readable without making an instance.
    """
    missing = [a for a in ("inputs", "outputs") if _names(inspect.getattr_static(cls, a, None)) is None]
    missing += [m for m in ("output", "update") if not callable(inspect.getattr_static(cls, m, None))]
    if missing:
        raise UserError(
            f"{where} key 'block': {spec} is not a block class: it does not declare {', '.join(missing)} "
            "(a block class names its ports as class attributes, inputs = (...) and outputs = (...), "
            "and defines output(t, u) and update(t, u); see cosim.engine.blocks). It was not called."
        )


def _names(value: Any) -> tuple[str, ...] | None:
    """``value`` as a tuple of distinct strings, or None if it is not one."""
    if isinstance(value, str) or not isinstance(value, Sequence):
        return None
    if not all(isinstance(v, str) for v in value) or len(set(value)) != len(value):
        return None
    return tuple(value)


def check_protocol(block: Any, spec: str, where: str) -> None:
    """Check a built block against the block protocol; ``UserError`` saying what is wrong."""

    def bad(what: str) -> UserError:
        return UserError(f"{where} key 'block': {spec} does not follow the block protocol: {what} "
                         "(see cosim.engine.model.blocks).")

    for attr in ("inputs", "outputs"):
        if not hasattr(block, attr):
            raise bad(f"no {attr!r} (a tuple of port names)")
        if _names(getattr(block, attr)) is None:
            raise bad(f"{attr!r} must be a tuple of distinct strings, got {getattr(block, attr)!r}")
    for meth in ("output", "update"):
        if not callable(getattr(block, meth, None)):
            raise bad(f"no method {meth}(t, u)")
    ft = getattr(block, "feedthrough", {}) or {}
    if not isinstance(ft, dict):
        raise bad(f"'feedthrough' must be a dict output -> inputs, got {ft!r}")
    for out, ins in ft.items():
        if out not in block.outputs or _names(ins) is None or not set(ins) <= set(block.inputs):
            raise bad(f"'feedthrough' entry {out!r}: {ins!r} must map an output to a tuple of its inputs")
    if hasattr(block, "signal_names"):
        names = _names(block.signal_names)
        if names is None:
            raise bad(f"'signal_names' must be a tuple of distinct strings, got {block.signal_names!r}")
        vals = getattr(block, "signal_values", None)
        if not (isinstance(vals, np.ndarray) and vals.dtype == np.float64 and vals.ndim == 1
                and vals.flags.c_contiguous and vals.size == len(names)):
            raise bad(
                f"'signal_values' must be a float64 numpy array of {len(names)} values (one per "
                f"signal_names entry) updated in place, got {_describe(vals)}; e.g. "
                "self.signal_values = numpy.zeros(len(self.signal_names))"
            )
    if hasattr(block, "settable"):
        names = _names(block.settable)
        if names is None:
            raise bad(f"'settable' must be a tuple of parameter names, got {block.settable!r}")
        missing = [n for n in names if not hasattr(block, "set") and not hasattr(block, n)]
        if missing:
            raise bad(f"'settable' names {missing} but the block has no such attribute and no set()")


def settable_names(block: Any) -> tuple[str, ...]:
    """What ``set`` events may change on a block: its ``settable`` declaration (none without one)."""
    return tuple(getattr(block, "settable", ()) or ())


def set_parameter(block: Any, name: str, value: Any) -> None:
    """Apply a ``set`` event: the block's ``set(name, value)`` if it has one, else the attribute."""
    if callable(getattr(block, "set", None)):
        block.set(name, value)
    else:
        setattr(block, name, value)


def provenance() -> dict[str, str]:
    """For run.json: this project's version and, when run from a git checkout, its commit.

    Read once per process (two ``git`` processes) and inherited by forked children, like
    ``runfolder.versions``: ``cosim.engine.process.isolate.warm_up`` reads it afresh in the
    supervising process before it forks (:func:`start_provenance` first, so that ``git`` runs
    while that process imports the engine), and a run's child starts no ``git`` of its own.
    """
    global _PROVENANCE, _GIT
    if _PROVENANCE is None:
        if _GIT is None:
            start_provenance()
        out: dict[str, str] = {}
        with contextlib.suppress(Exception):
            from importlib import metadata  # noqa: PLC0415

            out["version"] = metadata.version("jitter-cosim")
        head, status = _GIT or (None, None)
        _GIT = None
        commit, dirty = _git_output(head), _git_output(status)
        if commit:
            out["git_commit"] = commit.strip()
            if dirty is not None:
                out["git_dirty"] = bool(dirty.strip())
        _PROVENANCE = out
    return dict(_PROVENANCE)


#: what provenance() read, once per process (None: not yet, or asked afresh by start_provenance)
_PROVENANCE: dict[str, str] | None = None
#: the two git processes start_provenance() started and provenance() has not read yet
_GIT: tuple[Any, Any] | None = None


def start_provenance() -> None:
    """Forget what :func:`provenance` read and start its ``git`` processes, which run meanwhile."""
    import subprocess  # noqa: PLC0415

    global _PROVENANCE, _GIT
    _PROVENANCE = None
    root = Path(__file__).resolve().parents[3]
    if not (root / ".git").exists():
        _GIT = (None, None)
        return

    def git(*args: str) -> Any:
        try:
            return subprocess.Popen(["git", "-C", str(root), *args], stdout=subprocess.PIPE,
                                    stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, text=True)
        except OSError:
            return None

    _GIT = (git("rev-parse", "HEAD"), git("status", "--porcelain", "-uno"))


def _git_output(proc: Any) -> str | None:
    """A started git's output, or None when it failed, could not start or took over 5 s."""
    import subprocess  # noqa: PLC0415

    if proc is None:
        return None
    try:
        out, _ = proc.communicate(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        return None
    return out if proc.returncode == 0 else None


def _describe(x: Any) -> str:
    """A returned value in a few words: its type and, if short, itself."""
    text = repr(x)
    text = text if len(text) <= 60 else text[:57] + "..."
    return f"{type(x).__name__} {text}"


def check_output(value: Any, n: int) -> str | None:
    """What is wrong with a block's ``output()`` result for ``n`` outputs (None: nothing)."""
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        return f"a sequence of {n} float(s), got {_describe(value)}"
    if len(value) != n:
        return f"{n} value(s), one per output, got {len(value)}: {_describe(value)}"
    for j, x in enumerate(value):
        try:
            f = float(x)
        except (TypeError, ValueError):
            return f"floats, got {_describe(x)} at position {j}"
        if not math.isfinite(f):
            return f"finite values, got {f} at position {j}"
    return None


def user_frames(tb: Any, keep: int = 3) -> str:
    """The last ``keep`` frames of a traceback outside this package, formatted (empty if none).

    An exception in a user's block shows where in *their* file it happened, not the master's frames.
    """
    import traceback  # noqa: PLC0415

    ours = str(Path(__file__).resolve().parents[2])
    frames = [f for f in traceback.extract_tb(tb)
              if not f.filename.startswith(("<", ours)) and "importlib" not in f.filename]
    if not frames:
        return ""
    return "\n" + "".join(traceback.format_list(frames[-keep:])).rstrip()


def source_hashes(components: dict[str, Any]) -> dict[str, dict[str, str]]:
    """For run.json: each user block's class and the SHA-256 of its source file.

    Blocks of this project (built-ins, the study's controllers) are covered by the project version and
    commit instead; FMUs are hashed with their archives.
    """
    project = Path(__file__).resolve().parents[3]
    ours = tuple(str(project / d) for d in ("cosim", "controller", "fmus"))
    out = {}
    for name, c in components.items():
        if not (hasattr(c, "output") and hasattr(c, "inputs")) or type(c) in BUILTIN.values():
            continue
        cls = type(getattr(c, "ctrl", c))
        try:
            path = inspect.getsourcefile(cls)
        except TypeError:
            path = None
        if not path or not Path(path).is_file() or str(Path(path).resolve()).startswith(ours):
            continue
        digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        out[name] = {"class": f"{user_name(cls.__module__)}:{cls.__qualname__}",
                     "file": str(Path(path).resolve()), "sha256": digest}
    return out


def feedthrough_of(block: Any) -> dict[str, tuple[str, ...]]:
    """A block's direct feedthrough ``{output: (inputs...)}`` (empty if it declares none).

    Parameters
    ----------
    block : object
        A block instance or class.
    """
    return dict(getattr(block, "feedthrough", {}) or {})
