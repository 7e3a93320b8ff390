"""Check one parameter of a scenario component by name and value type, without running any code.

``Scenario.set`` and a sweep's up-front check (``cosim.study.sweep.check``) both ask here, so a
typo (``ctrl.NN``) or a value of the wrong type (``ctrl.N = "ten"``) is refused the moment it is
written, with a did-you-mean, never at the first step of a run:

* an FMU's settable variables come from its ``modelDescription.xml`` (``cosim.engine.fmi.archive.
  check_fmu_archive`` reads the XML, and ``cosim.engine.fmi.fmu.FMUComponent`` only builds tables from
  it; the binary is loaded at ``instantiate``, which is never called here);
* a block's parameters are its constructor's names and annotated types (``inspect.signature``, as
  ``cosim.engine.model.blocks`` checks them); a user block's names are read from its source with ``ast``,
  never imported.
"""

from __future__ import annotations

import ast
import inspect
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cosim.engine.errors import UserError, missing_input
from cosim.engine.model import blocks, plugins
from cosim.engine.model.suggest import did_you_mean

if TYPE_CHECKING:
    from cosim.engine.fmi.archive import ArchiveInfo

def resolve_fmu_path(spec: str, comp: dict[str, Any], base: Path, where: str) -> Path:
    """A built-in FMU name (registered by a study, :func:`plugins.register_fmus`) or a file path
    relative to the scenario's folder (an input: relative to the file that names it).

    Parameters
    ----------
    spec : str
        The ``fmu`` value.
    comp : dict
        The component's table (``fmi_version``, ``kind``).
    base : Path
        The folder of the scenario file.
    where : str
        Start of the message.
    """
    if not spec.lower().endswith(".fmu"):
        builtin = plugins.builtin_fmus()
        try:
            if spec not in builtin:
                raise KeyError(spec)
            version, kind = comp.get("fmi_version", 2), comp.get("kind", "cs")
            return builtin[spec].path(spec, version, kind)
        except (KeyError, ValueError) as exc:
            # the names once: did_you_mean lists them when none is close
            why = did_you_mean(spec, builtin) if spec not in builtin else f" ({exc})."
            raise UserError(
                f"{where} key 'fmu': {spec!r} is not a built-in FMU{why} "
                "For a file, give a path ending in .fmu."
            ) from None
    p = Path(spec)
    p = p if p.is_absolute() else base / p
    if not p.exists():
        raise UserError(f"{where} key 'fmu': {missing_input('FMU file', spec, base)} Build it first, "
                        "or check the path.")
    return p


def expand_fmu_parameters(
    comp: dict[str, Any], base: Path, where: str, context: dict[str, Any] | None
) -> dict[str, Any]:
    """An FMU component's parameters with the names its built-in FMU takes beyond its variables
    expanded into variables (``plugins.register_fmu_parameters``: the controller FMU's ``G0``).

    Inputs such as a model JSON are relative to ``base`` (the folder of the file that names them).

    Parameters
    ----------
    comp : dict
        The component's table (``fmu``, ``parameters``).
    base : Path
        The folder of the scenario file.
    where : str
        Start of the message.
    context : dict or None
        What the scenario's tables prepared (a run); None: only check the values.
    """
    params = dict(comp.get("parameters", {}))
    names, expand = plugins.fmu_parameters(str(comp.get("fmu", "")))
    if expand is None or not any(n in params for n in names):
        return params
    return expand(params, base, where, context)


#: checked archives by (path, size, mtime): a sweep sets the same FMU's parameters in every run
_ARCHIVES: dict[tuple[Path, int, int], ArchiveInfo] = {}


def check_parameter(
    comp: str,
    spec: dict[str, Any],
    name: str,
    values: Sequence[Any],
    base_dir: Path,
    where: str,
    archives: dict[Path, ArchiveInfo] | None = None,
    search: Sequence[str | Path] = (),
) -> None:
    """Refuse parameter ``name`` of component ``comp`` (defined by ``spec``) as the master would.

    FMU: a variable of that name that may be set before initialization, for
    one value of each Python type in ``values`` (``cosim.engine.fmi.fmu.FMUComponent``'s
    own check).  Block: a constructor parameter, unless it takes ``**kwargs``.
    ``where`` starts the message (the sweep file, table and key).

    Parameters
    ----------
    comp : str
        The component's name.
    spec : dict
        Its ``[components.<comp>]`` table.
    name : str
        The parameter (an FMU variable or a constructor parameter).
    values : sequence
        The values it will take (one of each type is checked).
    base_dir : Path
        The scenario's folder (relative FMU paths).
    where : str
        Start of the message.
    archives : dict, optional
        Checked archives by path, shared between calls.
    search : sequence of path
        Folders looked in for a user block's module.
    """
    archives = {} if archives is None else archives
    if "fmu" in spec:
        from cosim.engine.fmi.fmu import FMUComponent

        extra, _ = plugins.fmu_parameters(str(spec["fmu"]))
        if name in extra:  # not a variable: its expansion checks the value (a model JSON exists, ...)
            for value in values:
                expand_fmu_parameters({**spec, "parameters": {name: value}}, base_dir, where, None)
            return
        info = fmu_archive(str(spec["fmu"]), spec, base_dir, where, archives)
        variables = info.model_description.modelVariables
        if name not in {v.name for v in variables}:
            # suggest what can be set first: 'vo' means v0 (a parameter), not v (an output)
            settable = [v.name for v in variables if v.causality in ("parameter", "input")]
            hint = did_you_mean(name, settable, listing=False)
            raise UserError(
                f"{where}: component {comp!r} (FMU {info.path.name}) has no variable {name!r}"
                f"{hint if hint != '.' else did_you_mean(name, [v.name for v in variables])}"
            )
        first_of_type: dict[type, Any] = {}
        for v in values:
            first_of_type.setdefault(type(v), v)
        for value in first_of_type.values():
            try:  # builds tables from the XML only; no binary is loaded before instantiate()
                FMUComponent(
                    comp, info, None, None, None, {name: value}, f"[components.{comp}] ({info.path.name})"
                )
            except UserError as exc:
                raise UserError(f"{where} = {value!r}: {exc}") from None
        return
    label, names = block_parameters(str(spec["block"]), search)
    if names is not None and name not in names:
        raise UserError(
            f"{where}: component {comp!r} ({label}) has no parameter {name!r}{did_you_mean(name, names)}"
        )
    sig = _block_signature(str(spec["block"]))
    if sig is not None and name in sig.parameters:
        for value in values:
            problem = blocks.value_type_problem(sig.parameters[name], value)
            if problem:
                raise UserError(f"{where}: component {comp!r} ({label}) parameter {name!r}: {problem}")


def _block_signature(block: str) -> inspect.Signature | None:
    """The constructor signature of a built-in or registered block (user blocks: not imported here)."""
    cls = blocks.BUILTIN.get(block)
    if cls is None:
        kind = plugins.block_kinds().get(block)
        cls = None if kind is None else kind.signature
    if cls is None:
        return None
    try:
        return inspect.signature(cls)
    except (TypeError, ValueError):
        return None


def block_parameters(block: str, search: Sequence[str | Path] = ()) -> tuple[str, list[str] | None]:
    """(label, constructor parameter names) of a scenario's ``block = ...``; None: any name (or unknown).

    Mirrors ``cosim.engine.model.blocks.make_block``: a controller gets ``G0`` (which
    ``make_block`` resolves and passes positionally) besides its keywords.  A
    user block (``"module:Class"``) is read from its source with ``ast``, never
    imported: the sweep process runs no user code.  ``search`` lists folders
    looked in before ``sys.path`` (the scenario's folder and ``[run]
    python_path``).  A block that cannot be looked at here (an unknown name, a
    module not found, a class whose constructor it cannot see) gives None: the
    run reports it with its own message.

    Parameters
    ----------
    block : str
        The scenario's ``block`` value (a kind or ``"module:Class"``).
    search : sequence of path
        Folders looked in for a user module before ``sys.path``.
    """
    if block in blocks.BUILTIN:
        return f"block {block}", _signature_names(blocks.BUILTIN[block])
    kinds = plugins.block_kinds()
    if block in kinds:
        sig = kinds[block].signature
        return block, None if sig is None else _signature_names(sig)
    mod_name, colon, cls_name = block.partition(":")
    if not colon:
        return block, None
    return block, _source_init_names(mod_name, cls_name, search)


def _module_file(mod_name: str, search: Sequence[str | Path]) -> Path | None:
    """The source file of ``mod_name`` on ``search`` + ``sys.path``, found without importing anything."""
    parts = mod_name.split(".")
    roots = [Path(folder or ".").joinpath(*parts) for folder in [*search, *sys.path]]
    top = sys.modules.get(parts[0])  # a package already imported (cosim itself, installed editable
    for folder in getattr(top, "__path__", ()):  # through a path finder): its folders, nothing run
        roots.append(Path(folder).joinpath(*parts[1:]))
    for base in roots:
        for candidate in (base.with_suffix(".py"), base / "__init__.py"):
            if candidate.is_file():
                return candidate
    return None


def _source_init_names(mod_name: str, cls_name: str, search: Sequence[str | Path]) -> list[str] | None:
    path = _module_file(mod_name, search)
    if path is None:
        return None
    try:
        tree = ast.parse(path.read_bytes(), str(path))
    except (SyntaxError, ValueError, OSError):
        return None  # the run reports it, with the module's own error
    cls = next((n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == cls_name), None)
    if cls is None:
        return None
    init = next((n for n in cls.body if isinstance(n, ast.FunctionDef) and n.name == "__init__"), None)
    if init is None:
        # no constructor of its own: object's takes no parameters; a base class's cannot be seen here
        return [] if not cls.bases else None
    a = init.args
    if a.kwarg is not None:
        return None
    positional = [x.arg for x in (*a.posonlyargs, *a.args)][1:]  # without self
    return positional + [x.arg for x in a.kwonlyargs]


def _signature_names(cls: Any) -> list[str] | None:
    try:
        params = inspect.signature(cls).parameters.values()
    except (TypeError, ValueError):
        return None
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return None
    return [p.name for p in params if p.name != "self"]


def fmu_archive(
    ref: str, spec: dict[str, Any], base_dir: Path, where: str, archives: dict[Path, ArchiveInfo]
) -> ArchiveInfo:
    """The checked archive (model description) of an FMU reference, cached by path.

    A plant variant (``"BeamPlant19@mode_scale=0.8"``) is not built yet: its
    variables are those of the built-in it varies, since both come from the
    same generator (``fmus.lti``), whose variable names do not depend on the
    section coefficients.

    Parameters
    ----------
    ref : str
        The ``fmu`` value, a built-in name (with ``@`` variant) or a path.
    spec : dict
        The component's table (``fmi_version``, ``kind``).
    base_dir : Path
        The scenario's folder.
    where : str
        Start of the message.
    archives : dict
        Checked archives by path, filled here.
    """
    from cosim.engine.fmi.archive import check_fmu_archive

    path = resolve_fmu_path(ref.partition("@")[0], spec, base_dir, where).resolve()
    if path not in archives:
        try:
            st = os.stat(path)
            key = (path, st.st_size, st.st_mtime_ns)
        except OSError:
            key = None
        if key is None or key not in _ARCHIVES:
            info = check_fmu_archive(path, where)
            if key is not None:
                _ARCHIVES[key] = info
        archives[path] = _ARCHIVES.get(key) if key is not None else info
    return archives[path]
