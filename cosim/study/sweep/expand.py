"""From the points of a sweep to runs: resolved scenarios, plant variants, the resumable run key."""

from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim import fmus
from cosim.engine.errors import UserError
from cosim.engine.model.scenario import load_scenario
from cosim.study.sweep.check import SPEC_KEYS, check_sweep
from cosim.study.sweep.spec import Scalar, Sweep
from cosim.study.sweep.variants import variant_sections


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its position, its parameters, its resolved scenario and key."""

    index: int
    params: dict[str, Scalar]
    scenario: dict[str, Any]
    source: str
    key: str
    fmu_hashes: dict[str, str]

    def run_dir(self, out: Path) -> Path:
        """This run's folder in a study.

        Parameters
        ----------
        out : pathlib.Path
            The study folder.
        """
        return out / "runs" / self.key


_HASHES: dict[tuple[Path, int, int], str] = {}


def _sha256(path: Path) -> str:
    """sha256 of a file, cached per process by (path, size, mtime)."""
    path = path.resolve()
    stat = path.stat()
    cache_key = (path, stat.st_size, stat.st_mtime_ns)
    if cache_key not in _HASHES:
        h = hashlib.sha256()
        with path.open("rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        _HASHES[cache_key] = h.hexdigest()
    return _HASHES[cache_key]


def _variant_fmu(value: str, where: str, spec: dict[str, Any], out: Path) -> Path:
    """Build (once) the FMU of a plant variant such as ``BeamPlant19@mode_scale=0.8``.

    The variant keeps the component's ``fmi_version`` and ``kind``; it is
    written into ``<out>/fmus/`` so that every worker of a cluster sharing
    the study folder finds it.
    """
    name, kwargs, sections = variant_sections(value, where)
    version, kind = int(spec.get("fmi_version", 2)), str(spec.get("kind", "cs"))
    tag = "_".join([name] + [f"{k}{v:g}" for k, v in sorted(kwargs.items())])
    tag = "".join(c if c.isalnum() or c == "_" else "p" for c in tag)
    path = out / "fmus" / f"{tag}_fmi{version}_{kind}.fmu"
    from cosim.fmus import lti

    # build_lti_fmu is content-cached: a no-op when up to date, a rebuild when plants.py changed
    path.parent.mkdir(parents=True, exist_ok=True)
    lti.build_lti_fmu(
        sections,
        path,
        name=f"{name}Variant",
        fmi_version=version,
        kind=kind,
        description=f"{value} (cosim sweep plant variant)",
    )
    return path.resolve()


def _fmu_files(scenario: dict[str, Any], base_dir: Path, cache: dict[tuple, Path]) -> dict[str, Path]:
    """Component -> FMU file of a resolved scenario dict (built-ins built on demand, once)."""
    files = {}
    for comp, spec in (scenario.get("components") or {}).items():
        if not isinstance(spec, dict) or "fmu" not in spec:
            continue
        ref = str(spec["fmu"])
        if ref in fmus.NAMES:
            which = (ref, int(spec.get("fmi_version", 2)), spec.get("kind", "cs"))
            if which not in cache:
                cache[which] = Path(fmus.fmu_path(which[0], fmi_version=which[1], kind=which[2]))
            files[comp] = cache[which]
        else:
            p = Path(ref)
            files[comp] = p if p.is_absolute() else base_dir / p
    return files


def run_key(scenario: dict[str, Any], fmu_hashes: dict[str, str]) -> str:
    """Hash of a resolved scenario and its FMU files: equal keys, equal runs.

    ``run.name`` and ``run.output`` are left out: they say where a run goes,
    not what it computes.  So is the location of each hashed FMU file (a
    plant variant built into another study folder is the same plant).
    """
    d = copy.deepcopy(scenario)
    run = d.get("run")
    if isinstance(run, dict):
        run.pop("name", None)
        run.pop("output", None)
    for comp, digest in fmu_hashes.items():
        spec = (d.get("components") or {}).get(comp)
        if isinstance(spec, dict) and "fmu" in spec and spec["fmu"] not in fmus.NAMES:
            spec["fmu"] = f"sha256:{digest}"
    blob = json.dumps({"scenario": d, "fmus": fmu_hashes}, sort_keys=True, default=str, allow_nan=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def _set(scenario: Any, key: str, value: Any) -> Any:
    """``Scenario.set``: the changed scenario (a new one; the base stays as it is)."""
    return scenario.set(key, value)


def expand(sweep: Sweep, out: Path) -> list[RunSpec]:
    """The sweep's runs, in table order, with resolved scenarios and keys.

    First every [fixed] and swept key is checked against the base scenario's
    components (``cosim.study.sweep.check``: FMU variables from the
    modelDescription.xml, block parameters from constructor signatures), then
    applied with ``Scenario.set``: a key no run could apply stops the sweep
    with a message naming the sweep file, the table and the key, before any
    variant is built or any run starts.
    """

    base = load_scenario(sweep.base)
    check_sweep(sweep, base)
    for k, v in sweep.fixed.items():
        base = _apply(sweep, base, "fixed", k, v, out)
    base_dir = sweep.base.resolve().parent
    tables = {k: a.table for a in sweep.axes for k in a.keys}
    built: dict[tuple, Path] = {}
    specs = []
    for i, params in enumerate(sweep.points()):
        sc = base  # Scenario.set returns a new scenario: the base stays as it is
        # what a component is (fmu, block, ...) first: Scenario.set checks a parameter against it
        for k, v in sorted(params.items(), key=lambda kv: kv[0].partition(".")[2] not in SPEC_KEYS):
            sc = _apply(sweep, sc, tables[k], k, v, out)
        sc = _set(sc, "run.name", f"{sweep.name}-{i:04d}")
        d = sc.to_dict()
        fh = {}
        for comp, f in sorted(_fmu_files(d, base_dir, built).items()):
            if not f.is_file():
                raise UserError(f"{sweep.source}: run {i}: FMU file {f} of component {comp!r} not found")
            fh[comp] = _sha256(f)
        specs.append(RunSpec(i, dict(params), d, str(sweep.base), run_key(d, fh), fh))
    return specs


def _apply(sweep: Sweep, sc: Any, table: str, key: str, value: Any, out: Path) -> Any:
    comp, _, param = key.partition(".")
    if param == "fmu" and isinstance(value, str) and "@" in value:
        spec = sc.to_dict().get("components", {}).get(comp) or {}
        value = str(_variant_fmu(value, f"{sweep.source}: [{table}] {key!r} = {value!r}", spec, out))
    try:
        return _set(sc, key, value)
    except UserError as exc:
        raise UserError(f"{sweep.source}: [{table}] {key!r} = {value!r}: {exc}") from None


