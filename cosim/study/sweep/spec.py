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
    max_runs = 50000              # optional: a study of more than 10000 runs must say so (as allow_long)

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
key is checked against the base scenario (``cosim.study.sweep.check``): the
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
own (``cosim.study.sweep.execute``: forked from a per-worker run server that has the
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
metrics of ``cosim.study.report.run_metrics`` pivoted to ``"metric@window"``
columns (``y_rms_over_noise@steady``, ``convergence_after_change@run``, ...).
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cosim.engine.errors import UserError
from cosim.engine.model.suggest import did_you_mean

#: Top-level keys of a sweep file.
SWEEP_KEYS = ("base", "name", "output", "timeout", "max_runs", "fixed", "grid", "zip", "random", "seeds",
              "report")
#: The most runs a study may have without ``max_runs``: a typo such as ``samples = 1000000000`` took
#: 9 GB before any run started (issue 24 item 18), so a larger study says so, as ``allow_long`` does.
MAX_RUNS = 10_000
#: Distributions of a [[random]] axis.
DISTRIBUTIONS = ("uniform", "log_uniform", "int_uniform", "choice")
#: Columns of the result table besides parameters and metrics.
RUN_COLUMNS = ("status", "message", "wall_time", "metrics_wall_time", "steps", "key", "run_dir")

Scalar = bool | int | float | str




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
    from cosim.engine.model.scenario import read_toml  # noqa: PLC0415

    path = Path(path)
    d = read_toml(path, "sweep file")  # binary, unreadable, nested too deeply: a message, exit 2
    try:
        return Sweep.from_dict(d, source=str(path), root=path.resolve().parent)
    except RecursionError:
        raise UserError(f"{path}: tables or arrays nested too deeply to be a sweep.") from None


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
    cap = d.get("max_runs", MAX_RUNS)
    if isinstance(cap, bool) or not isinstance(cap, int) or cap < 1:
        raise UserError(f"{src}: key 'max_runs' must be a positive integer (the most runs of this study)")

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
        axes.append(_random_axis(src, f"random #{i}", r, cap))

    seeds = d.get("seeds")
    if seeds is not None:
        axes.append(_seeds_axis(src, seeds, cap))
    n_runs = math.prod(len(a.points) for a in axes)
    if n_runs > cap:
        sizes = " x ".join(f"[{a.table}] {len(a.points)}" for a in axes)
        raise UserError(f"{src}: the study would have {n_runs:.4g} runs ({sizes}), {_over(cap)}")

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


def _over(cap: int) -> str:
    """The end of a too-large-study message: the limit and the key that lifts it."""
    return f"more than max_runs = {cap}; set the top-level key max_runs to allow a study this large."


def _random_axis(src: str, table: str, r: Any, cap: int = MAX_RUNS) -> Axis:
    """Seeded random samples: each key drawn independently, sample by sample, in file order."""
    if not isinstance(r, dict):
        raise UserError(f"{src}: [[random]] entries must be tables")
    samples, seed = r.get("samples"), r.get("seed")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise UserError(f"{src}: [{table}] 'samples' must be a positive integer")
    if samples > cap:  # refused before drawing: each sample is a tuple in memory
        raise UserError(f"{src}: [{table}] 'samples' = {samples}: {_over(cap)}")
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


def _seeds_axis(src: str, s: Any, cap: int = MAX_RUNS) -> Axis:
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
        if n > cap:
            raise UserError(f"{src}: [seeds] 'repetitions' = {n}: {_over(cap)}")
        if isinstance(first, bool) or not isinstance(first, int):
            raise UserError(f"{src}: [seeds] first must be an integer")
        values = list(range(first, first + n))
    if len(set(values)) != len(values):
        raise UserError(f"{src}: [seeds] values repeat: repeated runs with one seed are identical")
    return Axis((key,), tuple((v,) for v in values), "seeds")


