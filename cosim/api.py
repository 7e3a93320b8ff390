"""The public Python API of ``cosim`` (re-exported by ``cosim/__init__.py``; see its docstring).

Every function here is what one ``cosim`` sub-command does, without the
printing: the commands in ``cosim.commands`` call these and format the
result.  Heavy modules (fmpy, scipy, pandas, the study) are imported inside
the functions, so ``import cosim`` stays fast.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from cosim.engine.errors import UserError
from cosim.engine.model.scenario import Scenario
from cosim.engine.model.scenario import load_scenario as _load_scenario

if TYPE_CHECKING:  # only for the annotations: importing them at run time costs seconds
    import pandas as pd

    from cosim.engine.model.system import System
    from cosim.engine.output.result import RunResult
    from cosim.study.identify import Identification
    from cosim.study.paper import PaperRun
    from cosim.study.sweep import Sweep

PathLike = str | os.PathLike


def load_scenario(path: PathLike) -> Scenario:
    """Read a TOML scenario file and check its structure.

    Parameters
    ----------
    path : str or path-like
        The scenario file (see ``scenarios/paper_fig5.toml``).  Relative
        paths inside it (FMU files, model JSON files) are resolved against
        the file's folder.

    Returns
    -------
    Scenario
        An editable scenario: change it with ``Scenario.set`` and
        ``Scenario.add_event`` (both validate at once and return it).

    Raises
    ------
    UserError
        The file is missing, not TOML, or has an unknown table or key (the
        message names the file, table and key and suggests the closest name).

    Examples
    --------
    >>> sc = cosim.load_scenario("scenarios/paper_fig5.toml").set("ctrl.N", 30)  # doctest: +SKIP
    """
    return _load_scenario(path)


def _as_scenario(scenario: Scenario | PathLike) -> Scenario:
    return scenario if isinstance(scenario, Scenario) else _load_scenario(scenario)


def validate(scenario: Scenario | PathLike) -> System:
    """Every check a run makes (FMU archives, variable names, graph, step size), without running.

    Parameters
    ----------
    scenario : Scenario or str or path-like
        A scenario, or the path of a scenario file.

    Returns
    -------
    System
        The checked system: ``components`` (name -> component),
        ``connections`` and ``order`` (the evaluation order as
        ``(component, port)`` pairs).  Its FMUs are already released.

    Raises
    ------
    UserError
        The first problem found, naming the file, table and key (or the
        component and variable) and what to do, with a did-you-mean.
    """
    from cosim.engine.run import validate_scenario

    return validate_scenario(_as_scenario(scenario))


def simulate(
    scenario: Scenario | PathLike,
    out_dir: PathLike | None = None,
    *,
    isolated: bool = True,
    progress: bool = False,
    timeout: float | None = None,
    overwrite: bool = False,
) -> RunResult:
    """Run a scenario and write its run folder (``signals.parquet``, ``run.json``).

    A failing simulation does not raise: the result's ``status`` says
    ``"failed"`` (or ``"crashed"``, ``"interrupted"``), ``message`` says why,
    and what was simulated up to then is in the run folder.

    Parameters
    ----------
    scenario : Scenario or str or path-like
        A scenario, or the path of a scenario file.
    out_dir : str or path-like, optional
        The run folder.  Default: the scenario's ``[run] output``, relative
        to the current folder.
    isolated : bool, default True
        Run in a child process, as ``cosim run`` does, so an FMU that crashes
        the process (a segfault in native code) ends the run with status
        ``"crashed"`` instead of ending the caller.  ``False`` runs in this
        process (faster to start, easier to debug).
    progress : bool, default False
        Show a progress bar.
    timeout : float, optional
        Seconds (isolated runs only; default ``[run] timeout``): a longer run
        is stopped with status ``"timed out"``, its rows kept.
    overwrite : bool, default False
        Replace a run of another scenario in the folder (by default that is
        refused; rerunning the same scenario file into its folder is always allowed).

    Returns
    -------
    RunResult
        ``status``, ``out_dir``, ``message``, ``wall_time``, ``steps``;
        ``signals()`` reads the recorded signals.

    Raises
    ------
    UserError
        Bad input (scenario, FMU, variable name), found before anything runs, or
        a folder holding another scenario's run (without ``overwrite``).
    """
    from cosim.engine.output.runfolder import refuse_other_scenario, run_folder
    from cosim.engine.process.isolate import run_scenario_isolated
    from cosim.engine.run import run_scenario

    sc = _as_scenario(scenario)
    if not overwrite:
        refuse_other_scenario(run_folder(sc, out_dir), sc.source, sc.run["name"])
    if isolated:
        return run_scenario_isolated(sc, out_dir=out_dir, progress=progress, timeout=timeout)
    if timeout is not None:
        raise UserError("simulate: a timeout needs isolated=True (a run in this process cannot be stopped)")
    return run_scenario(sc, out_dir=out_dir, progress=progress)


def read_signals(path: PathLike, columns: list[str] | None = None) -> pd.DataFrame:
    """The signals a run recorded, as a pandas DataFrame.

    Parameters
    ----------
    path : str or path-like
        A run folder (as written by ``simulate`` or ``cosim run``) or its
        ``signals.parquet`` file.  While the folder's run is going (a paced run,
        ``[run] realtime``): the rows it has written so far, about once a second,
        always a prefix of what the finished run holds.
    columns : list of str, optional
        Only these columns (``"time"`` and the ``[record]`` aliases); default all.

    Returns
    -------
    pandas.DataFrame
        One row per recorded point: ``time`` and one column per alias.

    Raises
    ------
    UserError
        No signals file there, or it cannot be read.
    """
    from cosim.engine.output.live import read_signals as _read

    return _read(path, columns)


def report(
    run_dirs: Iterable[PathLike],
    out_dir: PathLike | None = None,
    *,
    signal: str | None = None,
    windows=None,
    robustness: bool = True,
    figures: bool = True,
    progress=None,
) -> Path:
    """Compare run folders: metrics per time window, figures, one HTML page.

    Parameters
    ----------
    run_dirs : iterable of str or path-like
        Run folders written by ``simulate`` or ``cosim run`` (failed runs too:
        their signals up to the failure are reported).
    out_dir : str or path-like, optional
        Where ``metrics.csv``, ``summary.md``, ``report.html`` and
        ``figures/`` go; default ``report`` next to the runs (in the folder
        that holds them: ``runs/report`` for ``runs/n10`` and ``runs/n50``),
        so a report never lands on another one in the current folder.
    signal : str, optional
        The recorded output to measure (default: each scenario's ``[report] signal``, else ``y``).
    windows : dict or list, optional
        Time windows, ``{"steady": (6.5, 15)}`` or ``["2:10"]``; default: each scenario's
        ``[report] windows``, else derived from its events.  Clipped to each run.
    robustness : bool, default True
        Include the theta* robustness figures where they apply (a convex design per design).
    figures : bool, default True
        Draw the figures.
    progress : callable, optional
        Called with a line of text before each step of the report.

    Returns
    -------
    pathlib.Path
        The path of ``report.html``.

    Raises
    ------
    UserError
        A folder is not a run folder (checked for all of them before any
        figure is drawn), or ``out_dir`` exists and is not a folder.
    """
    from cosim.study.report import load_run, write_report

    dirs = [Path(d) for d in run_dirs]
    if not dirs:
        raise UserError("report: give at least one run folder")
    for d in dirs:  # bad input first, with the folder named
        load_run(d)
    if out_dir is None:
        out_dir = default_report_dir(dirs)
    if Path(out_dir).exists() and not Path(out_dir).is_dir():
        raise UserError(f"--out {out_dir}: exists and is not a folder")
    return write_report(dirs, out_dir, signal=signal, windows=windows, robustness=robustness,
                        figures=figures, progress=progress)


def default_report_dir(run_dirs: Iterable[PathLike]) -> Path:
    """``report`` in the folder that holds the runs (their common parent), relative as they were given."""
    parents = [os.path.dirname(os.path.normpath(os.fspath(d))) or "." for d in run_dirs]
    try:
        common = os.path.commonpath(parents)
    except ValueError:  # relative and absolute mixed
        common = os.path.commonpath([os.path.abspath(p) for p in parents])
    return Path(common) / "report"


def sweep(
    sweep: Sweep | PathLike,
    out_dir: PathLike | None = None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
    report: bool = True,
    retry_failed: bool = False,
) -> pd.DataFrame:
    """Run a parameter study on Dask and return its table.

    Every run is its own child process; finished runs are reused when the
    sweep is run again (the run hash covers the scenario and the FMU files).

    Parameters
    ----------
    sweep : Sweep or str or path-like
        A sweep file (see ``scenarios/sweep_small.toml``) or a loaded sweep.
    out_dir : str or path-like, optional
        The study's folder; default: the sweep's ``output``.
    workers : int, optional
        Runs at a time on this machine (default: one per core); each run is a process of its own.
    scheduler : str, optional
        Address of a running Dask scheduler, e.g. ``"tcp://10.0.0.5:8786"``
        (its workers must share the output folder's file system).
    progress : bool, default False
        Show a progress bar over the runs.
    report : bool, default True
        Also write ``report.html`` and ``figures/``.
    retry_failed : bool, default False
        Run again the runs that failed before (a failed run otherwise counts
        as finished).

    Returns
    -------
    pandas.DataFrame
        One row per run: ``run``, the swept parameters, ``status``,
        ``message``, ``wall_time``, ``steps``, ``key``, ``run_dir``, then one
        column per metric named ``"metric@window"``.  ``attrs["executed"]``
        and ``attrs["reused"]`` count the runs run and reused.

    Raises
    ------
    UserError
        A bad sweep file, among them a key the base scenario has no
        component or parameter for (checked before any run).
    """
    from cosim.study.sweep import Sweep, load_sweep, run_sweep

    if workers is not None and workers < 1:
        raise UserError(f"--workers must be at least 1 (got {workers})")
    spec = sweep if isinstance(sweep, Sweep) else load_sweep(sweep)
    return run_sweep(spec, Path(out_dir) if out_dir is not None else spec.output, workers=workers,
                     scheduler=scheduler, progress=progress, report=report, retry_failed=retry_failed)


def paper(
    out_dir: PathLike = "report", *, workers: int = 2, thirdparty: bool = True, progress=None
) -> tuple[list[PaperRun], Path]:
    """Reproduce the paper's Section IV (Figs. 3-5 and the comparisons) and write the report.

    The shipped scenarios run into ``out_dir/runs/<name>/``, each in a child
    process of its own, ``workers`` at a time; a failed or crashed run is
    reported as such and the others still complete.

    Parameters
    ----------
    out_dir : str or path-like, default "report"
        Where the runs and the report go.
    workers : int, default 2
        Scenarios run in parallel.
    thirdparty : bool, default True
        Also run the worked example with a vendor plant FMU
        (``thirdparty_plant``; needs pythonfmu to build that FMU).
    progress : callable, optional
        Called with a line of text as each run ends and for each step of the report.

    Returns
    -------
    runs : list of PaperRun
        ``name``, ``status``, ``out_dir``, ``message``, ``wall_time`` per scenario.
    report : pathlib.Path
        The path of ``report.html``.
    """
    from cosim.study.paper import EXTRA_SCENARIOS, PAPER_SCENARIOS, run_paper

    names = PAPER_SCENARIOS + (EXTRA_SCENARIOS if thirdparty else ())
    return run_paper(out_dir, workers=workers, names=names, progress=progress)


def identify(
    fmu: PathLike,
    input: str,
    output: str,
    *,
    out_dir: PathLike | None = None,
    order: int = 3,
    band: tuple[float, float] = (1.0, 1000.0),
    frequencies: Iterable[float] | None = None,
    N: int = 50,
    lam: float | None = None,
    h: float = 1e-4,
    fmi_version: int = 2,
    kind: str | None = None,
    parameters: dict | None = None,
    **options,
) -> Identification:
    """Identify a nominal model G0 of a plant FMU and check the controller on it (``cosim identify``).

    Drives the FMU through the master with a low-crest-factor multisine, averages periods, fits
    an order-``order`` continuous-time model whose exact ZOH matches the measured response
    (stable by construction), and checks theta* of eq. (7) for ``frequencies`` on it: (3)/(8),
    (4), (9) and a lower bound of (19) on the measured Delta_m of eq. (1).  Writes ``model.json``
    (a controller's ``G0``), ``bode.png``, ``check.md`` and ``check.csv`` into ``out_dir``.

    Parameters
    ----------
    fmu : str or path-like
        A ``.fmu`` file (relative to the current folder) or a built-in name (``BeamPlant19``).
    input : str
        The FMU's input the excitation drives.
    output : str
        The FMU's output that is measured.
    out_dir : str or path-like, optional
        Where the files go (default ``runs/identify_<FMU name>``, relative to the current folder).
    order : int, default 3
        Denominator degree of the model.
    band : (float, float), default (1, 1000)
        Fit band in rad/s.
    frequencies : iterable of float, optional
        Disturbance frequencies (rad/s) of the check's theta*; default the paper's four
        (``cosim.study.identify.DEFAULT_CHECK_FREQUENCIES``); ``[]``: Delta_m only.
    N : int, default 50
        Filter order of the checked controller, eq. (5).
    lam : float, optional
        Its Laguerre pole (default: the controller's, 300 rad/s).
    h : float, default 1e-4
        Communication step (s): the model is fitted to the response sampled at ``h``.
    fmi_version : {2, 3}, default 2
        For built-in names.
    kind : {"cs", "me"}, optional
        Which binary of the FMU.
    parameters : dict, optional
        FMU parameters set for the experiment (``{"c": 0.15}``).
    **options
        Passed on to ``cosim.study.identify.identify_plant`` (``rel_degree``, ``measure_band``,
        ``periods``, ``settle_periods``, ``n_lines``, ``excitation``, ``rms``, ``noise_rms``, ``seed``).

    Returns
    -------
    cosim.study.identify.Identification
        ``fit`` (poles, zeros, gain, ``fit_error``), ``verdict`` (the check as a DataFrame),
        ``paths`` (the files written).

    Raises
    ------
    UserError
        No such FMU or variable, a plant that does not respond or is unstable, a failed fit.
    """
    from cosim.study.identify import identify_plant, plant_component

    name = os.fspath(fmu)
    comp = plant_component(name, fmi_version, kind, parameters)
    out = Path(out_dir) if out_dir is not None else Path(f"runs/identify_{Path(name).stem}")
    return identify_plant(comp, input, output, h=h, order=order, band=band, out_dir=out, base=Path.cwd(),
                          frequencies=None if frequencies is None else [float(w) for w in frequencies],
                          N=N, lam=lam, source=f"cosim identify {name}", source_fmu=name, **options)


def compare(runs, signal: str | None = None, windows=None, reference: str | None = None,
            robustness: bool = False) -> pd.DataFrame:
    """Metrics of any runs in one tidy DataFrame, with the parameters that differ as columns.

    One row per (run, window, metric, frequency); pivot it with pandas, no string parsing::

        df = cosim.compare(["runs/n10", "runs/n50"], signal="los")
        wide = df[df.frequency.isna()].pivot_table(index="ctrl.N", columns=["window", "metric"],
                                                   values="value")

    Parameters
    ----------
    runs : str, path-like or iterable of them
        Run folders written by ``simulate`` or ``cosim run``.
    signal : str, optional
        The recorded output to measure (default: each scenario's ``[report] signal``, else ``y``);
        the metrics named ``y_*`` are of it.
    windows : dict or list, optional
        ``{"steady": (6.5, 15)}``, ``[(2, 10)]`` or ``["2:10"]``; default: each scenario's
        ``[report] windows``, else derived from its markers and events.  Clipped to each run.
    reference : str, optional
        The disturbance the attenuation is measured against (default ``d``).
    robustness : bool, default False
        Add the robustness figures (``G0KDm_inf``, ``S_peak``, ``bound9``, ``cond19_lhs``) where
        the plant and G0 are ours.

    Returns
    -------
    pandas.DataFrame
        Columns ``run``, one per differing scenario parameter (e.g. ``ctrl.N``), then ``window,
        t_start, t_end, metric, frequency, value, unit``.  ``attrs["warnings"]`` lists runs whose
        recorded names do not fit (each also issued as a warning saying how to name them).
    """
    from cosim.study.compare import compare as _compare

    return _compare(runs, signal=signal, windows=windows, reference=reference, robustness=robustness)


def plot(runs, signals=("y",), out: PathLike = "plot.png", window=None) -> Path:
    """Overlay recorded signals of runs on one time axis (one panel per signal) and save a PNG.

    Parameters
    ----------
    runs : str, path-like or iterable of them
        Run folders.
    signals : sequence of str, default ("y",)
        Recorded aliases, one panel each.
    out : str or path-like, default "plot.png"
        The PNG file to write.
    window : tuple or str, optional
        ``(a, b)`` or ``"a:b"`` in seconds.

    Returns
    -------
    pathlib.Path
        The PNG written.
    """
    from cosim.study.compare import load_runs, parse_window
    from cosim.study.figures import plot_overlay

    span = parse_window(window)[0] if window is not None else None
    return plot_overlay(load_runs(runs), list(signals), Path(out), span).path


def export_csv(run: PathLike, out: PathLike | None = None, signals=None, window=None) -> Path:
    """Write a run's recorded signals as CSV (full double precision).

    Parameters
    ----------
    run : str or path-like
        A run folder.
    out : str or path-like, optional
        The CSV file (default: ``signals.csv`` in the run folder).
    signals : sequence of str, optional
        Only these aliases (default: all).
    window : tuple or str, optional
        ``(a, b)`` or ``"a:b"`` in seconds.

    Returns
    -------
    pathlib.Path
        The CSV written.
    """
    from cosim.study.compare import export_csv as _export

    return _export(run, out, signals, window)


def examples(out_dir: PathLike = "cosim_examples", *, overwrite: bool = False) -> list[Path]:
    """Copy the commented example scenarios and sweeps into a folder, for you to edit and run.

    Parameters
    ----------
    out_dir : str or path-like, default "cosim_examples"
        The folder (created if needed).
    overwrite : bool, default False
        Replace files that are already there (by default an existing file
        is an error, so edits are never lost).

    Returns
    -------
    list of pathlib.Path
        The files written.

    Raises
    ------
    UserError
        ``out_dir`` is a file, or holds a file of the same name (without
        ``overwrite``).
    """
    from cosim.study.paper import example_files

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: exists and is not a folder")
    files = example_files()
    clash = [rel for rel in files if (out / rel).exists()]
    if clash and not overwrite:
        raise UserError(f"{out}: already holds {', '.join(map(str, clash[:3]))}"
                        f"{' ...' if len(clash) > 3 else ''}; choose an empty folder or overwrite")
    written = []
    for rel, src in files.items():
        dst = out / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        with src.open("rb") as fin, open(dst, "wb") as fout:
            shutil.copyfileobj(fin, fout)
        written.append(dst)
    return written

