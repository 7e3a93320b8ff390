"""Check a sweep's addresses against its base scenario before any run: names only, no native code.

A sweep key such as ``"ctrl.Nq"`` or ``"dist.omgea_1"`` passes
``Scenario.set`` (any name is a parameter there) and would then fail every
run with the master's message.  This module refuses it up front, without
instantiating anything:

* an FMU's settable variables come from its ``modelDescription.xml``
  (``cosim.engine.fmi.archive.check_fmu_archive`` reads the XML, and
  ``cosim.engine.fmi.fmu.FMUComponent`` only builds tables from it; the binary is
  loaded at ``instantiate``, which is never called here), so a vendor FMU
  that crashes in native code cannot take the sweep process down;
* a block's parameters are its constructor's names (``inspect.signature``,
  as ``cosim.engine.model.blocks`` checks them); a controller's are those of
  ``controller.AdaptiveController`` / ``FixedController``, ``G0`` included.

Each component is checked against every definition it has in some run: a
sweep over ``"plant.fmu"`` changes the plant, so a parameter of the plant
must exist in each of them.  The runs' component definitions are the
product of only the axes that touch ``fmu``, ``block``, ``fmi_version`` or
``kind``, so the check costs the same for 8 runs or 8000.
"""

from __future__ import annotations

import ast
import inspect
import itertools
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cosim.engine.errors import UserError
from cosim.engine.model import blocks, plugins
from cosim.engine.model.suggest import did_you_mean
from cosim.study.sweep.variants import variant_sections

if TYPE_CHECKING:
    from cosim.engine.fmi.archive import ArchiveInfo
    from cosim.engine.model.scenario import Scenario
    from cosim.study.sweep.spec import Sweep

#: Component keys that choose what a component is (``Scenario.set`` sets them directly).
SPEC_KEYS = ("fmu", "block", "fmi_version", "kind")


def check_sweep(sweep: Sweep, base: Scenario) -> None:
    """Refuse any [fixed] or swept key that no run could apply; ``UserError`` naming file, table, key.

    Parameters
    ----------
    sweep
        The parsed sweep (``cosim.study.sweep.Sweep``).
    base
        Its base scenario, as loaded (before [fixed] is applied).
    """
    from cosim.engine.model.scenario import RUN_KEYS

    src = sweep.source
    # (table, key, values) of every address, [fixed] first as expand applies it
    addressed = [("fixed", k, (v,)) for k, v in sweep.fixed.items()]
    for axis in sweep.axes:
        for j, k in enumerate(axis.keys):
            addressed.append((axis.table, k, tuple(p[j] for p in axis.points)))
    comps = base.components
    for table, key, _ in addressed:
        comp, _, name = key.partition(".")
        if comp == "run":
            if name not in RUN_KEYS:
                raise UserError(
                    f"{src}: [{table}] {key!r}: [run] has no key {name!r}{did_you_mean(name, RUN_KEYS)}"
                )
        elif comp not in comps:
            raise UserError(
                f"{src}: [{table}] {key!r}: the base scenario {sweep.base.name} has no component "
                f"{comp!r}{did_you_mean(comp, [*comps, 'run'])}"
            )
    archives: dict[Path, ArchiveInfo] = {}
    base_dir = Path(base.base)
    search = [base_dir, *(base_dir / q for q in base.run.get("python_path", []))]  # as blocks.add_import_path
    for table, key, values in addressed:  # the FMUs first: the parameters are looked up in them
        comp, _, name = key.partition(".")
        if comp == "run" or name != "fmu":
            continue
        for v in dict.fromkeys(x for x in values if isinstance(x, str)):  # others: Scenario.set refuses
            if "@" in v:
                variant_sections(v, f"{src}: [{table}] {key!r} = {v!r}")
            _fmu_archive(v, comps[comp], base.base, f"{src}: [{table}] {key!r} = {v!r}", archives)
    for table, key, values in addressed:
        comp, _, name = key.partition(".")
        if comp == "run" or name in SPEC_KEYS:
            continue  # fmi_version, kind, block: Scenario.set and the runs check their values
        for spec in _definitions(sweep, comp, comps[comp]):
            check_parameter(comp, spec, name, values, base.base, f"{src}: [{table}] {key!r}", archives,
                            search)


def _definitions(sweep: Sweep, comp: str, spec: dict[str, Any]) -> list[dict[str, Any]]:
    """Every distinct definition (fmu/block/fmi_version/kind) the component takes in some run."""
    own = {k: spec[k] for k in SPEC_KEYS if k in spec}
    for k, v in sweep.fixed.items():
        c, _, name = k.partition(".")
        if c == comp and name in SPEC_KEYS:
            own[name] = v
    choices: list[list[dict[str, Any]]] = []
    for axis in sweep.axes:
        idx = [(j, k.partition(".")[2]) for j, k in enumerate(axis.keys) if k.partition(".")[0] == comp]
        idx = [(j, name) for j, name in idx if name in SPEC_KEYS]
        if idx:
            points = {tuple(p[j] for j, _ in idx): None for p in axis.points}
            choices.append([dict(zip((n for _, n in idx), pt, strict=True)) for pt in points])
    out: dict[tuple, dict[str, Any]] = {}
    for combo in itertools.product(*choices):
        d = dict(own)
        for part in combo:
            d.update(part)
        if _well_formed(d):
            out.setdefault(repr(sorted(d.items())), d)
    return list(out.values())


def _well_formed(d: dict[str, Any]) -> bool:
    """A definition ``Scenario.set`` accepts; any other is left to its message (it comes first in a run)."""
    if ("fmu" in d) == ("block" in d):
        return False
    return (
        isinstance(d.get("fmu", d.get("block")), str)
        and d.get("fmi_version", 2) in (2, 3)
        and d.get("kind", "cs") in ("cs", "me")
    )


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
    """
    archives = {} if archives is None else archives
    if "fmu" in spec:
        from cosim.engine.fmi.fmu import FMUComponent

        info = _fmu_archive(str(spec["fmu"]), spec, base_dir, where, archives)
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
    for folder in [*search, *sys.path]:
        base = Path(folder or ".").joinpath(*parts)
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


def _fmu_archive(
    ref: str, spec: dict[str, Any], base_dir: Path, where: str, archives: dict[Path, ArchiveInfo]
) -> ArchiveInfo:
    """The checked archive (model description) of an FMU reference, cached by path.

    A plant variant (``"BeamPlant19@mode_scale=0.8"``) is not built yet: its
    variables are those of the built-in it varies, since both come from the
    same generator (``fmus.lti``), whose variable names do not depend on the
    section coefficients.
    """
    from cosim.engine.fmi.archive import check_fmu_archive
    from cosim.engine.model.system import resolve_fmu_path

    path = resolve_fmu_path(ref.partition("@")[0], spec, base_dir, where).resolve()
    if path not in archives:
        archives[path] = check_fmu_archive(path, where)
    return archives[path]
