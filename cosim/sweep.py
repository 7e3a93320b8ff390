"""Parameter studies: a sweep file, its runs, and their execution on Dask.

The paper asks "under what conditions jitter suppression can be achieved and
what parameters contribute to the performance" (Sec. I).  A sweep answers that
with many runs of one base scenario, each with some parameters changed: the
filter order ``N`` and pole ``lam`` of eq. (5), ``delta0`` of eq. (17), ``P0``,
``theta_max`` and ``u_max`` of eq. (18), the noise bound ``v0`` of eq. (9), the
disturbance, or the plant itself.

Sweep file (TOML)
-----------------
::

    base = "paper_fig5.toml"      # the scenario every run starts from (relative to this file)
    name = "my_study"             # optional, default: the file's stem
    output = "runs/my_study"      # optional, relative to the current directory; --out overrides
    timeout = 600.0               # optional, seconds per run (a run over it fails)

    [fixed]                       # set in every run, before the axes
    "run.stop" = 10.0

    [grid]                        # one axis per key; all [grid] axes form a cartesian product
    "ctrl.N" = [10, 25, 50, 100]
    "ctrl.lam" = [300.0, 600.0]

    [[zip]]                       # one axis: equal-length lists stepped together
    "dist.omega_1" = [37.3, 41.0, 45.0]
    "dist.a_1" = [1.0, 0.8, 0.6]

    [[random]]                    # one axis: `samples` points drawn with numpy's PCG64(seed)
    samples = 8
    seed = 1
    "ctrl.delta0" = { log_uniform = [1e-3, 1e-1] }
    "dist.v0" = { uniform = [0.0, 0.1] }
    "ctrl.N" = { choice = [10, 25, 50] }

    [seeds]                       # repetitions: one axis over a seed parameter
    key = "dist.seed"
    values = [1, 2, 3]            # or: repetitions = 3 (and optional first = 1)

    [report]                      # optional: what the sweep's figures show
    metrics = ["y_rms@steady", "convergence_after_control_on@run", "u_peak@steady"]
    robustness = true             # add the robustness figures of each run's design (eq. (19), ...)

The runs are the cartesian product of all axes, in file order ([grid] keys
first, then each [[zip]], each [[random]], then [seeds]); the first axis
varies slowest.  Keys are scenario addresses as ``Scenario.set`` takes them:
``"component.parameter"`` or ``"run.stop"``.  Before anything runs, every
key is checked against the base scenario (``cosim.static_check``): the
component exists, and the parameter is a settable variable of its FMU (read
from the modelDescription.xml, the binary is not loaded) or a constructor
parameter of its block; a misspelt key stops the sweep with exit 2.

Plant variants: a value of a ``"<component>.fmu"`` key is a built-in FMU name
(``"BeamPlant19"``, ``"NominalPlant3"``), a path to a ``.fmu``, or a built-in
plant with keyword arguments of its section function in ``fmus.plants.PLANTS``
after an ``@``: ``"BeamPlant19@mode_scale=0.8"`` (the 19th-order plant with
every structural mode moved to 0.8 times its frequency), several separated by
commas.  Such a variant is built once with ``fmus.lti.build_lti_fmu`` into
``<out>/fmus/`` and reused.

Execution
---------
Each run executes inside a Dask worker process, and there in a process of its
own (``cosim.sweep_exec``: forked from a per-worker run server that has the
simulation stack imported, or spawned): native FMU code that crashes (a
segfault) fails that run only, with the signal and the end of its log as
message.  A run's folder is
``<out>/runs/<key>/`` as the master writes it, plus ``sweep_result.json`` (the
completion marker: status, message, metrics) written last, atomically.

Resumability: the key is a hash of the resolved scenario (without its name
and output folder) and of the sha256 of every FMU file it loads.  Re-running
a sweep skips runs whose marker holds a finished status (``ok`` or
``failed``; ``--retry-failed`` redoes the failed ones) and reads their
results back; interrupted or missing runs are run again, and so are
``stale`` ones (an FMU file was rebuilt between computing the key and
loading it).  With a remote scheduler, ``<out>`` must be on a file system the
workers share, and the workers must be able to import this package (e.g.
``PYTHONPATH=/path/to/repo dask worker tcp://host:8786``).

The table (``run_sweep``'s return value, ``results.parquet``/``.csv``): one
row per run in sweep order, columns ``run``, the swept parameters (as
written in the sweep file: a plant variant keeps its ``Name@...`` label),
``status``, ``message``, ``wall_time`` (the run, s), ``metrics_wall_time``
(computing its metrics, s), ``steps``, ``key``, ``run_dir``, then the
metrics of ``cosim.report.run_metrics`` pivoted to ``"metric@window"``
columns (``y_rms_over_noise@steady``, ``convergence_after_change@run``, ...).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cosim.errors import UserError
from cosim.suggest import did_you_mean
from cosim.sweep_exec import FINISHED, MARKER, execute_run, read_result, robustness_task

__all__ = [
    "FINISHED",
    "MARKER",
    "Axis",
    "RunSpec",
    "Sweep",
    "expand",
    "load_sweep",
    "run_key",
    "run_sweep",
    "variant_sections",
]

#: Top-level keys of a sweep file.
SWEEP_KEYS = ("base", "name", "output", "timeout", "fixed", "grid", "zip", "random", "seeds", "report")
#: Distributions of a [[random]] axis.
DISTRIBUTIONS = ("uniform", "log_uniform", "int_uniform", "choice")
#: Columns of the result table besides parameters and metrics.
RUN_COLUMNS = ("status", "message", "wall_time", "metrics_wall_time", "steps", "key", "run_dir")

Scalar = bool | int | float | str


# --- the sweep file -------------------------------------------------------------


@dataclass(frozen=True)
class Axis:
    """One dimension of a sweep: ``points[j]`` sets ``keys`` to those values together.

    ``table`` names where it came from in the sweep file (for messages).
    """

    keys: tuple[str, ...]
    points: tuple[tuple[Scalar, ...], ...]
    table: str


@dataclass
class Sweep:
    """A parsed, validated sweep file (see the module docstring)."""

    base: Path
    name: str
    output: Path
    axes: list[Axis]
    fixed: dict[str, Scalar] = field(default_factory=dict)
    timeout: float | None = None
    report: dict[str, Any] = field(default_factory=dict)
    source: str = "<dict>"

    @property
    def parameters(self) -> list[str]:
        """The swept keys in axis order (the table's parameter columns)."""
        seen: dict[str, None] = {}
        for axis in self.axes:
            for k in axis.keys:
                seen.setdefault(k, None)
        return list(seen)

    def points(self) -> list[dict[str, Scalar]]:
        """The runs' parameter values, cartesian product of the axes, first axis slowest."""
        out = []
        for combo in itertools.product(*(a.points for a in self.axes)):
            values: dict[str, Scalar] = {}
            for axis, point in zip(self.axes, combo, strict=True):
                values.update(zip(axis.keys, point, strict=True))
            out.append(values)
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "<dict>", root: Path | None = None) -> Sweep:
        """Validate a sweep given as a dict (as ``tomllib`` returns it).

        ``root`` is the folder ``base`` is relative to (the sweep file's); the
        current directory if None.
        """
        return _parse(d, source, Path(root) if root is not None else Path.cwd())


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and validate a sweep file; errors name the file, table and key."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: sweep file not found")
    try:
        d = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML: {exc}") from None
    return Sweep.from_dict(d, source=str(path), root=path.resolve().parent)


def _is_scalar(v: Any) -> bool:
    return isinstance(v, bool | int | float | str)


def _check_key(src: str, table: str, key: Any) -> str:
    if not isinstance(key, str) or "." not in key or key.startswith(".") or key.endswith("."):
        raise UserError(
            f'{src}: [{table}] key {key!r}: address a parameter as "component.parameter" or "run.stop"'
        )
    return key


def _check_list(src: str, table: str, key: str, v: Any) -> list[Scalar]:
    if not isinstance(v, list) or not v:
        raise UserError(f"{src}: [{table}] {key!r}: need a non-empty list of values, got {v!r}")
    bad = [x for x in v if not _is_scalar(x)]
    if bad:
        raise UserError(
            f"{src}: [{table}] {key!r}: values must be numbers, strings or booleans, got {bad[0]!r}"
        )
    return v


def _parse(d: dict[str, Any], src: str, root: Path) -> Sweep:
    if not isinstance(d, dict):
        raise UserError(f"{src}: a sweep is a TOML table")
    for k in d:
        if k not in SWEEP_KEYS:
            raise UserError(f"{src}: unknown top-level key {k!r}{did_you_mean(k, SWEEP_KEYS)}")
    if "base" not in d or not isinstance(d["base"], str):
        raise UserError(
            f'{src}: missing key "base": the scenario file the runs start from, e.g. base = "x.toml"'
        )
    base = Path(d["base"])
    if not base.is_absolute():
        base = root / base
    if not base.is_file():
        raise UserError(f"{src}: key 'base': scenario file {base} not found")
    name = d.get("name", Path(src).stem if src != "<dict>" else "sweep")
    if not isinstance(name, str) or not name:
        raise UserError(f"{src}: key 'name' must be a non-empty string")
    output = d.get("output", f"runs/{name}")
    if not isinstance(output, str):
        raise UserError(f"{src}: key 'output' must be a string (a folder)")
    timeout = d.get("timeout")
    if timeout is not None and (
        isinstance(timeout, bool) or not isinstance(timeout, int | float) or timeout <= 0
    ):
        raise UserError(f"{src}: key 'timeout' must be a positive number of seconds")

    fixed = d.get("fixed", {})
    if not isinstance(fixed, dict):
        raise UserError(f"{src}: [fixed] must be a table of key = value")
    for k, v in fixed.items():
        _check_key(src, "fixed", k)
        if not _is_scalar(v) and not isinstance(v, list):
            raise UserError(f"{src}: [fixed] {k!r}: need a value, got a table")

    axes: list[Axis] = []
    grid = d.get("grid", {})
    if not isinstance(grid, dict):
        raise UserError(f'{src}: [grid] must be a table of "component.parameter" = [values]')
    for k, v in grid.items():
        _check_key(src, "grid", k)
        axes.append(Axis((k,), tuple((x,) for x in _check_list(src, "grid", k, v)), "grid"))

    zips = d.get("zip", [])
    if isinstance(zips, dict):
        zips = [zips]
    if not isinstance(zips, list):
        raise UserError(f"{src}: [[zip]] must be an array of tables")
    for i, z in enumerate(zips, 1):
        table = f"zip #{i}"
        if not isinstance(z, dict) or not z:
            raise UserError(f"{src}: [[zip]] #{i} must be a non-empty table of equal-length lists")
        cols = {_check_key(src, table, k): _check_list(src, table, k, v) for k, v in z.items()}
        lengths = {k: len(v) for k, v in cols.items()}
        if len(set(lengths.values())) != 1:
            raise UserError(f"{src}: [{table}]: lists must have equal lengths, got {lengths}")
        axes.append(Axis(tuple(cols), tuple(zip(*cols.values(), strict=True)), table))

    randoms = d.get("random", [])
    if isinstance(randoms, dict):
        randoms = [randoms]
    if not isinstance(randoms, list):
        raise UserError(f"{src}: [[random]] must be an array of tables")
    for i, r in enumerate(randoms, 1):
        axes.append(_random_axis(src, f"random #{i}", r))

    seeds = d.get("seeds")
    if seeds is not None:
        axes.append(_seeds_axis(src, seeds))

    seen: dict[str, str] = {}
    for axis in axes:
        for k in axis.keys:
            if k in seen:
                raise UserError(f"{src}: {k!r} is swept twice, in [{seen[k]}] and [{axis.table}]")
            seen[k] = axis.table
    report = d.get("report", {})
    if not isinstance(report, dict):
        raise UserError(f"{src}: [report] must be a table")
    for k in report:
        if k not in ("metrics", "robustness"):
            raise UserError(f"{src}: [report] unknown key {k!r}{did_you_mean(k, ['metrics', 'robustness'])}")
    if not isinstance(report.get("robustness", False), bool):
        raise UserError(f"{src}: [report] robustness must be true or false")
    if "metrics" in report and (
        not isinstance(report["metrics"], list) or not all(isinstance(m, str) for m in report["metrics"])
    ):
        raise UserError(f'{src}: [report] metrics: need a list of "metric@window" names')
    return Sweep(base, name, Path(output), axes, dict(fixed), timeout, dict(report), src)


def _random_axis(src: str, table: str, r: Any) -> Axis:
    """Seeded random samples: each key drawn independently, sample by sample, in file order."""
    if not isinstance(r, dict):
        raise UserError(f"{src}: [[random]] entries must be tables")
    samples, seed = r.get("samples"), r.get("seed")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise UserError(f"{src}: [{table}] 'samples' must be a positive integer")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise UserError(
            f"{src}: [{table}] 'seed' must be a non-negative integer (it makes the draw repeatable)"
        )
    dists = {k: v for k, v in r.items() if k not in ("samples", "seed")}
    if not dists:
        raise UserError(
            f'{src}: [{table}] has no parameters: add e.g. "ctrl.delta0" = {{ uniform = [a, b] }}'
        )
    for k, v in dists.items():
        _check_key(src, table, k)
        if not isinstance(v, dict) or len(v) != 1:
            raise UserError(
                f"{src}: [{table}] {k!r}: need one distribution, e.g. {{ uniform = [a, b] }}; "
                f"one of {', '.join(DISTRIBUTIONS)}"
            )
        ((kind, arg),) = v.items()
        if kind not in DISTRIBUTIONS:
            raise UserError(
                f"{src}: [{table}] {k!r}: unknown distribution {kind!r}{did_you_mean(kind, DISTRIBUTIONS)}"
            )
        if kind == "choice":
            _check_list(src, table, k, arg)
            continue
        ok = (
            isinstance(arg, list)
            and len(arg) == 2
            and all(isinstance(x, int | float) and not isinstance(x, bool) for x in arg)
        )
        if not ok or not arg[0] <= arg[1]:
            raise UserError(f"{src}: [{table}] {k!r}: {kind} needs [low, high] with low <= high, got {arg!r}")
        if kind == "log_uniform" and arg[0] <= 0:
            raise UserError(f"{src}: [{table}] {k!r}: log_uniform needs 0 < low, got {arg!r}")
        if kind == "int_uniform" and not all(isinstance(x, int) for x in arg):
            raise UserError(f"{src}: [{table}] {k!r}: int_uniform needs integer bounds, got {arg!r}")
    rng = np.random.Generator(np.random.PCG64(seed))
    points = []
    for _ in range(samples):
        point: list[Scalar] = []
        for v in dists.values():
            ((kind, arg),) = v.items()
            point.append(_draw(rng, kind, arg))
        points.append(tuple(point))
    return Axis(tuple(dists), tuple(points), table)


def _draw(rng: np.random.Generator, kind: str, arg: list) -> Scalar:
    u = float(rng.random())
    if kind == "uniform":
        return arg[0] + (arg[1] - arg[0]) * u
    if kind == "log_uniform":
        return math.exp(math.log(arg[0]) + (math.log(arg[1]) - math.log(arg[0])) * u)
    if kind == "int_uniform":  # inclusive bounds
        return min(int(arg[0] + math.floor(u * (arg[1] - arg[0] + 1))), arg[1])
    return arg[min(int(u * len(arg)), len(arg) - 1)]  # choice


def _seeds_axis(src: str, s: Any) -> Axis:
    if not isinstance(s, dict):
        raise UserError(
            f'{src}: [seeds] must be a table: key = "dist.seed" and values = [...] or repetitions = n'
        )
    seed_keys = ("key", "values", "repetitions", "first")
    for k in s:
        if k not in seed_keys:
            raise UserError(f"{src}: [seeds] unknown key {k!r}{did_you_mean(k, seed_keys)}")
    key = _check_key(src, "seeds", s.get("key"))
    if ("values" in s) == ("repetitions" in s):
        raise UserError(f"{src}: [seeds] give either 'values' (a list of seeds) or 'repetitions' (a count)")
    if "values" in s:
        values = _check_list(src, "seeds", "values", s["values"])
        if not all(isinstance(x, int) and not isinstance(x, bool) for x in values):
            raise UserError(f"{src}: [seeds] values must be integers")
    else:
        n, first = s["repetitions"], s.get("first", 1)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise UserError(f"{src}: [seeds] repetitions must be a positive integer")
        if isinstance(first, bool) or not isinstance(first, int):
            raise UserError(f"{src}: [seeds] first must be an integer")
        values = list(range(first, first + n))
    if len(set(values)) != len(values):
        raise UserError(f"{src}: [seeds] values repeat: repeated runs with one seed are identical")
    return Axis((key,), tuple((v,) for v in values), "seeds")


# --- from points to runs ----------------------------------------------------------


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


def _parse_variant(value: str, where: str) -> tuple[str, dict[str, float]]:
    """``"BeamPlant19@mode_scale=0.8,delay=5e-5"`` -> ("BeamPlant19", {...}); ``where`` starts messages."""
    from fmus import plants

    name, _, args = value.partition("@")
    if name not in plants.PLANTS:
        raise UserError(f"{where}: unknown plant {name!r}{did_you_mean(name, list(plants.PLANTS))}")
    kwargs: dict[str, float] = {}
    for part in filter(None, (p.strip() for p in args.split(","))):
        k, eq, v = part.partition("=")
        try:
            kwargs[k.strip()] = float(v)
        except ValueError:
            eq = ""
        if not eq:
            raise UserError(f"{where}: write variants as Name@arg=number[,arg=number]")
    return name, kwargs


def variant_sections(value: str, where: str) -> tuple[str, dict[str, float], list]:
    """Parse a plant variant such as ``BeamPlant19@mode_scale=0.8``: (name, kwargs, sections).

    Python only (``fmus.plants``), nothing is built: the sweep's static check
    calls it for every variant before the first run.  ``where`` starts the
    messages (sweep file, table, key).
    """
    import inspect

    from fmus import plants

    name, kwargs = _parse_variant(value, where)
    try:
        return name, kwargs, plants.PLANTS[name](**kwargs)
    except TypeError as exc:
        params = list(inspect.signature(plants.PLANTS[name]).parameters)
        raise UserError(f"{where}: {exc}; {name} takes {params}") from None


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
    from fmus import lti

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


_BUILTIN_FMUS = ("BeamPlant19", "NominalPlant3", "Disturbance")


def _fmu_files(scenario: dict[str, Any], base_dir: Path, cache: dict[tuple, Path]) -> dict[str, Path]:
    """Component -> FMU file of a resolved scenario dict (built-ins built on demand, once)."""
    import fmus

    files = {}
    for comp, spec in (scenario.get("components") or {}).items():
        if not isinstance(spec, dict) or "fmu" not in spec:
            continue
        ref = str(spec["fmu"])
        if ref in _BUILTIN_FMUS:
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
        if isinstance(spec, dict) and "fmu" in spec and spec["fmu"] not in _BUILTIN_FMUS:
            spec["fmu"] = f"sha256:{digest}"
    blob = json.dumps({"scenario": d, "fmus": fmu_hashes}, sort_keys=True, default=str, allow_nan=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def _set(scenario: Any, key: str, value: Any) -> Any:
    """``Scenario.set`` whether it mutates in place or returns the changed scenario."""
    res = scenario.set(key, value)
    return scenario if res is None else res


def expand(sweep: Sweep, out: Path) -> list[RunSpec]:
    """The sweep's runs, in table order, with resolved scenarios and keys.

    First every [fixed] and swept key is checked against the base scenario's
    components (``cosim.static_check``: FMU variables from the
    modelDescription.xml, block parameters from constructor signatures), then
    applied with ``Scenario.set``: a key no run could apply stops the sweep
    with a message naming the sweep file, the table and the key, before any
    variant is built or any run starts.
    """
    from cosim.scenario import load_scenario
    from cosim.static_check import check_sweep

    base = load_scenario(sweep.base)
    check_sweep(sweep, base)
    for k, v in sweep.fixed.items():
        base = _apply(sweep, base, "fixed", k, v, out)
    base_dir = sweep.base.resolve().parent
    tables = {k: a.table for a in sweep.axes for k in a.keys}
    built: dict[tuple, Path] = {}
    specs = []
    for i, params in enumerate(sweep.points()):
        sc = copy.deepcopy(base)
        for k, v in params.items():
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


# --- the study -------------------------------------------------------------------------


def _client(workers: int | None, scheduler: str | None, n_tasks: int) -> Iterator[Any]:
    import contextlib
    import logging

    from dask.distributed import Client, LocalCluster

    @contextlib.contextmanager
    def ctx() -> Iterator[Any]:
        if scheduler:
            try:
                client = Client(scheduler, timeout="20s")
            except OSError as exc:
                raise UserError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
            with client:
                yield client
            return
        n = workers or max(1, min(os.cpu_count() or 1, n_tasks))
        with (
            LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",  # a local study listens on loopback only
                dashboard_address=None,
                # the scheduler's HTTP server (health routes) exists even without a dashboard:
                # a free loopback port, not 8787, which another study may hold
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                silence_logs=logging.ERROR,
            ) as cluster,
            Client(cluster) as client,
        ):
            yield client

    return ctx()


def run_sweep(
    sweep_path_or_obj: str | os.PathLike | Sweep,
    out_dir: str | os.PathLike | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    report: bool = True,
    retry_failed: bool = False,
) -> pd.DataFrame:
    """Run a sweep on Dask and return its table (one row per run, in sweep order).

    Parameters
    ----------
    sweep_path_or_obj
        A sweep file or a ``Sweep``.
    out_dir
        The study's folder; the sweep's ``output`` if None.  Holds
        ``results.parquet``, ``results.csv``, ``runs/<key>/`` and the report.
    workers
        Worker processes of the local cluster (default: one per core, at
        most one per run).  Ignored with ``scheduler``.
    scheduler
        Address of a running Dask scheduler (``tcp://host:8786``).
    progress
        Show a tqdm bar over runs.
    report
        Write the figures and ``report.html`` (``cosim.sweep_plots``).
    retry_failed
        Run again the runs that failed last time (by default a failed run is
        finished: the same inputs fail the same way).

    Returns
    -------
    pandas.DataFrame
        Columns ``run``, the swept parameters, ``status``, ``message``,
        ``wall_time``, ``metrics_wall_time``, ``steps``, ``key``, ``run_dir`` (relative to out_dir),
        then one column per metric of ``cosim.report.run_metrics`` named
        ``"metric@window"``.  ``df.attrs["executed"]`` counts the runs this
        call ran, ``df.attrs["reused"]`` those read back from their folders.
    """

    sweep = sweep_path_or_obj if isinstance(sweep_path_or_obj, Sweep) else load_sweep(sweep_path_or_obj)
    out = Path(out_dir if out_dir is not None else sweep.output).resolve()
    specs = expand(sweep, out)  # a bad sweep stops here, before the study folder exists
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[str, Any]] = {}
    pending: dict[str, RunSpec] = {}
    for s in specs:
        if s.key in results or s.key in pending:
            continue
        done = read_result(s.run_dir(out), s.key, retry_failed)
        if done is not None:
            results[s.key] = done
        else:
            pending[s.key] = s
    reused = len(results)
    try:
        _dispatch(sweep, out, pending, results, reused, workers, scheduler, progress)
    except KeyboardInterrupt:
        save_table(_table(sweep, specs, results, out), out)  # what finished is on disk and in the table
        raise
    table = _table(sweep, specs, results, out)
    table.attrs["executed"] = len(pending)
    table.attrs["reused"] = reused
    save_table(table, out)
    if report:
        from cosim.sweep_plots import write_sweep_report

        write_sweep_report(table, sweep, out)
    return table


def _dispatch(
    sweep: Sweep,
    out: Path,
    pending: dict[str, RunSpec],
    results: dict[str, dict[str, Any]],
    reused: int,
    workers: int | None,
    scheduler: str | None,
    progress: bool,
) -> None:
    """Submit the pending runs to Dask; fill ``results`` (key -> marker dict) as they finish."""
    from tqdm.auto import tqdm

    if pending:
        tasks = [
            {
                "index": s.index,
                "key": s.key,
                "scenario": s.scenario,
                "source": s.source,
                "run_dir": str(s.run_dir(out)),
                "fmu_hashes": s.fmu_hashes,
                "timeout": sweep.timeout,
                "cwd": os.getcwd(),
            }
            for s in pending.values()
        ]
        with (
            _client(workers, scheduler, len(tasks)) as client,
            tqdm(
                total=len(pending) + reused, initial=reused, desc=sweep.name, unit="run", disable=not progress
            ) as bar,
        ):
            from dask.distributed import as_completed

            # The study folder is part of the task key: two studies of one run on a shared cluster
            # must not be merged by the scheduler, each writes its own folder.
            tag = hashlib.sha256(str(out).encode()).hexdigest()[:8]
            futures = [
                client.submit(execute_run, t, key=f"sweep-run-{t['key']}-{tag}", pure=False) for t in tasks
            ]
            by_future = {f.key: t for f, t in zip(futures, tasks, strict=True)}
            for fut in as_completed(futures):
                t = by_future[fut.key]
                if fut.status == "error":
                    exc = fut.exception()
                    res = {
                        "key": t["key"],
                        "index": t["index"],
                        "status": "failed",
                        "steps": 0,
                        "message": f"task failed on the cluster: {type(exc).__name__}: {exc}",
                        "metrics": {},
                        "wall_time": float("nan"),
                    }
                else:
                    res = fut.result()
                results[t["key"]] = res
                bar.update(1)
                fut.release()
    if sweep.report.get("robustness"):
        _add_robustness(sweep, out, results, workers, scheduler, progress)


def _add_robustness(
    sweep: Sweep,
    out: Path,
    results: dict[str, dict[str, Any]],
    workers: int | None,
    scheduler: str | None,
    progress: bool,
) -> None:
    """Robustness figures for the finished runs whose markers do not hold them yet (Dask tasks)."""
    from dask.distributed import as_completed
    from tqdm.auto import tqdm

    todo = sorted(k for k, r in results.items() if r.get("status") == "ok" and "robustness" not in r)
    if not todo:
        return
    with (
        _client(workers, scheduler, len(todo)) as client,
        tqdm(total=len(todo), desc=f"{sweep.name} robustness", unit="run", disable=not progress) as bar,
    ):
        futures = {client.submit(robustness_task, str(out / "runs" / k), pure=False): k for k in todo}
        for fut in as_completed(futures):
            if fut.status == "error":
                results[futures[fut]]["robustness_error"] = str(fut.exception())
            else:
                results[futures[fut]] = fut.result()
            bar.update(1)


def _column(values: list[Any]) -> pd.Series:
    """A column Parquet can hold: numbers stay numbers, anything mixed becomes text."""
    s = pd.Series(values)
    if s.dtype == object and not all(isinstance(v, str) for v in values):
        s = s.map(str)
    return s


def _table(sweep: Sweep, specs: list[RunSpec], results: dict[str, dict[str, Any]], out: Path) -> pd.DataFrame:
    params = sweep.parameters
    metric_names: dict[str, None] = {}
    for s in specs:
        r = results.get(s.key, {})
        for m in [*r.get("metrics", {}), *r.get("robustness", {})]:
            metric_names.setdefault(m, None)
    cols: dict[str, list[Any]] = {"run": [s.index for s in specs]}
    for p in params:
        cols[p] = [s.params[p] for s in specs]
    res = [results.get(s.key, {"status": "interrupted", "message": "not run"}) for s in specs]
    cols["status"] = [r.get("status", "failed") for r in res]
    cols["message"] = [r.get("message", "") or "" for r in res]
    cols["wall_time"] = [float(r.get("wall_time", float("nan"))) for r in res]
    cols["metrics_wall_time"] = [float(r.get("metrics_wall_time", float("nan"))) for r in res]
    cols["steps"] = [int(r.get("steps", 0) or 0) for r in res]
    cols["key"] = [s.key for s in specs]
    cols["run_dir"] = [str(s.run_dir(out).relative_to(out)) for s in specs]
    for m in sorted(metric_names):  # one column order, however the markers were written
        cols[m] = [
            float({**r.get("metrics", {}), **r.get("robustness", {})}.get(m, float("nan"))) for r in res
        ]
    return pd.DataFrame({k: _column(v) for k, v in cols.items()})


def save_table(table: pd.DataFrame, out: Path) -> tuple[Path, Path]:
    """Write ``results.parquet`` and ``results.csv`` (atomically) into ``out``."""
    pq, csv = out / "results.parquet", out / "results.csv"
    plain = table.copy()
    plain.attrs = {}
    tmp = out / f".results.{os.getpid()}.parquet"
    plain.to_parquet(tmp, index=False)
    os.replace(tmp, pq)
    tmp = out / f".results.{os.getpid()}.csv"
    plain.to_csv(tmp, index=False)
    os.replace(tmp, csv)
    return pq, csv
