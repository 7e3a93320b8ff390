"""Reproduce the paper's Section IV: run its scenarios in worker processes, then write the report.

``run_paper(out_dir)`` runs every scenario of :data:`PAPER_SCENARIOS` into
``out_dir/runs/<name>/`` (each run a supervised child process of its own,
``cosim.engine.process.isolate.run_isolated``, ``workers`` at a time: the runs are
independent and CPU-bound) and writes the report comparing them into
``out_dir``.  One failed run (a simulation failure, bad input) is recorded
as failed, one whose FMU crashed the process as crashed (its folder
recovered: results up to the crash); the others still complete and are
reported.
"""

from __future__ import annotations

import functools
import importlib.resources
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

#: The package the shipped scenario files are data of (the repository's scenarios/ folder).
SCENARIO_PACKAGE = "cosim.scenarios"
#: The example files `cosim examples` copies (scenarios/ relative), in this order: first the
#: bring-your-own-plant templates (a vendor plant with its own variable names, the same with G0
#: identified first, the loop with the controller as an FMU for SSP export) and the stand-in vendor
#: FMU they name (``thirdparty/build.py`` builds ``thirdparty/VendorPlant.fmu`` next to them), then
#: the paper's scenarios, the sweeps and the scripting example.
EXAMPLES = (
    "thirdparty_plant.toml",
    "thirdparty_identified.toml",
    "paper_fig5_fmu.toml",
    "thirdparty/build.py",
    "thirdparty/vendor_plant.py",
    "paper_fig3.toml",
    "paper_fig4.toml",
    "paper_fig5.toml",
    "nonadaptive_known.toml",
    "nominal_plant.toml",
    "sweep_small.toml",
    "sweep_parameters.toml",
    "fig5_script.py",
)


@functools.cache
def shipped_dir() -> Path:
    """The folder of the shipped scenario files, found as package data (works from a wheel)."""
    from cosim.engine.errors import UserError  # noqa: PLC0415

    try:
        root = importlib.resources.files(SCENARIO_PACKAGE)
    except ModuleNotFoundError:
        raise UserError(
            "the shipped scenarios (package 'cosim.scenarios') are not installed: reinstall jitter-cosim "
            "(in a checkout: make setup, or pip install -e .)"
        ) from None
    return Path(str(root))


def example_files() -> dict[Path, Path]:
    """What `cosim examples` copies: relative name -> shipped file."""
    root = shipped_dir()
    return {Path(name): root / name for name in EXAMPLES}

#: Scenario files of the paper, in report order (Figs 3-5, then the comparisons of Sec. III-A and Thm 2).
PAPER_SCENARIOS = (
    "paper_fig3",
    "paper_fig4",
    "paper_fig5",
    "nonadaptive_known",
    "nominal_plant",
)
#: The worked example of a swapped-in vendor plant (a pythonfmu FMU stepping in Python; measured
#: about as fast as the C FMUs here, 15-20 s for 40 s on the loaded 2-core machine).
EXTRA_SCENARIOS = ("thirdparty_plant",)
#: What `cosim paper` runs by default.
DEFAULT_SCENARIOS = PAPER_SCENARIOS + EXTRA_SCENARIOS


def _build_vendor_fmu() -> None:
    """The vendor FMU of thirdparty_plant.toml is built by scenarios/thirdparty/build.py, on demand."""
    import importlib.util  # noqa: PLC0415

    spec = importlib.util.spec_from_file_location("_vendor_build", shipped_dir() / "thirdparty" / "build.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.build_vendor_fmu()


#: Scenario name -> what must exist before it can run (done once, in the parent process).
PREPARE = {"thirdparty_plant": _build_vendor_fmu}


@dataclass(frozen=True)
class PaperRun:
    """Outcome of one scenario: where it went and how it ended."""

    name: str
    status: str          # "ok", "failed", "interrupted", "crashed"
    out_dir: Path
    message: str
    wall_time: float


def scenario_path(name: str) -> Path:
    """Path of a shipped scenario file by name (``paper_fig5`` -> scenarios/paper_fig5.toml)."""
    return shipped_dir() / f"{name}.toml"


def _run_one(name: str, path: str, out_dir: str) -> PaperRun:
    """One scenario in a child process of its own; never raises (a failure is an outcome)."""
    t0 = time.perf_counter()
    try:
        from cosim.engine.model.scenario import load_scenario  # noqa: PLC0415
        from cosim.engine.process.isolate import run_isolated  # noqa: PLC0415

        result = run_isolated(load_scenario(path), out_dir=out_dir, progress=False)
        return PaperRun(name, str(result.status), Path(result.out_dir), str(result.message or ""),
                        float(result.wall_time))
    except Exception as exc:  # bad input or a bug: report it, keep the other runs going
        last = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return PaperRun(name, "failed", Path(out_dir), last, time.perf_counter() - t0)


def run_paper(
    out_dir: str | Path,
    workers: int = 2,
    names: tuple[str, ...] | list[str] = DEFAULT_SCENARIOS,
    scenario_dir: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[list[PaperRun], Path]:
    """Run the paper's scenarios in parallel and write the report into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Runs go to ``out_dir/runs/<name>/``; the report (metrics.csv,
        summary.md, report.html, figures/) to ``out_dir``.
    workers : int
        Worker processes (>= 1).  The machine's cores bound the useful number.
    names : sequence of str
        Scenario names (files ``<scenario_dir>/<name>.toml``).
    scenario_dir : path, optional
        Where the scenario files are; default: the shipped ``scenarios/``.
    progress : callable, optional
        Called with a line of text as each run starts and ends and for each step of the report.

    Returns
    -------
    runs : list of PaperRun, in the order of ``names``
    report : Path of report.html
    """
    from cosim.engine.errors import UserError  # noqa: PLC0415

    if workers < 1:
        raise UserError(f"--workers must be at least 1 (got {workers})")
    out = Path(out_dir)
    sdir = Path(scenario_dir) if scenario_dir is not None else shipped_dir()
    missing = [n for n in names if not (sdir / f"{n}.toml").is_file()]
    if missing:
        raise UserError(f"{sdir}: no scenario file for {', '.join(missing)} (expected <name>.toml)")
    from cosim.engine.output import runfolder  # noqa: PLC0415

    # a second `cosim paper --out` the same folder exits 2 naming the holder, as run and sweep do (its
    # runs failed one by one "in use by another cosim run" while the first's succeeded: issue 24 item 15)
    with runfolder.locked(out, "paper folder"):
        return _run_paper_locked(out, sdir, workers, names, progress, scenario_dir is None)


def _run_paper_locked(out: Path, sdir: Path, workers: int, names: tuple[str, ...] | list[str],
                      progress: Callable[[str], None] | None, shipped: bool) -> tuple[list[PaperRun], Path]:
    """:func:`run_paper` once ``out`` is locked."""
    (out / "runs").mkdir(parents=True, exist_ok=True)
    results: dict[str, PaperRun] = {}
    for n in names:
        if n in PREPARE and shipped:
            try:
                PREPARE[n]()
            except Exception as exc:  # its run will fail with a clear "missing FMU"; say why here
                results[n] = PaperRun(n, "failed", out / "runs" / n, f"preparing {n} failed: {exc}", 0.0)
    todo = [n for n in names if n not in results]
    say = progress or (lambda text: None)
    say(f"running {len(todo)} scenarios, {max(1, min(workers, len(todo)))} at a time: {', '.join(todo)}")
    # threads only wait: each run is a process of its own, so a crash in one leaves the others alone
    from cosim.engine.process import isolate  # noqa: PLC0415
    from cosim.study.plugin import RUN_STACK  # noqa: PLC0415 - what the fork servers import

    isolate.clear_stop()
    n_threads = max(1, min(workers, len(todo)))
    # fork servers forked from this process before the threads start: no interpreter start per thread
    with isolate.server_pool(n_threads, RUN_STACK), ThreadPoolExecutor(max_workers=n_threads) as pool:
        futures = {
            pool.submit(_run_one, n, str(sdir / f"{n}.toml"), str(out / "runs" / n)): n for n in todo
        }
        try:
            for fut in as_completed(futures):
                n = futures[fut]
                try:
                    results[n] = fut.result()
                except Exception as exc:
                    results[n] = PaperRun(n, "failed", out / "runs" / n, str(exc), 0.0)
                r = results[n]
                say(f"{n}: {r.status} in {r.wall_time:.1f} s ({len(results)}/{len(names)} done)")
        except KeyboardInterrupt:
            # the waiting threads cannot see the signal: ask their children to stop (killed after a grace)
            isolate.request_stop()
            for f in futures:
                f.cancel()
            raise
    runs = [results[n] for n in names]
    readable = [r.out_dir for r in runs if (r.out_dir / "signals.parquet").is_file()]
    failures = {r.name: r.message for r in runs if not (r.out_dir / "signals.parquet").is_file()}
    say("writing the report")
    from cosim.study.report import write_report  # noqa: PLC0415 - pandas, matplotlib: after the runs

    report = write_report(readable, out, failures=failures, progress=progress)
    return runs, report
