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

import itertools
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cosim.engine.errors import UserError
from cosim.engine.model.paramcheck import block_parameters, check_parameter, fmu_archive  # noqa: F401 - tests import block_parameters here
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
            fmu_archive(v, comps[comp], base.base, f"{src}: [{table}] {key!r} = {v!r}", archives)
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
