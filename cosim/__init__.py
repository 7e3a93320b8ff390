"""Co-simulation of FMUs with adaptive laser-beam jitter suppression (Jafari, Ioannou, Fitzpatrick, Wang).

A scenario (a TOML file, or a ``Scenario`` built in code) names FMUs and
blocks, connects them and says what to record; ``simulate`` runs it into a
run folder (``signals.parquet`` + ``run.json``); ``identify`` fits a nominal
model G0 of a plant FMU and checks the controller on it; ``compare`` puts the
metrics of any runs in one tidy DataFrame, ``plot`` overlays their signals,
``export_csv`` writes them as CSV; ``report`` writes the HTML report of run
folders; ``sweep`` runs a parameter study on Dask.  The same functions are
behind the ``cosim`` command line (``cosim run``, ``validate``, ``identify``,
``compare``, ``plot``, ``export``, ``report``, ``sweep``, ``paper``, ``examples``).

Examples
--------
>>> import cosim
>>> sc = cosim.load_scenario("scenarios/paper_fig5.toml").set("ctrl.N", 30)  # new  # doctest: +SKIP
>>> cosim.validate(sc)                                   # raises cosim.UserError  # doctest: +SKIP
>>> res = cosim.simulate(sc, out_dir="runs/n30")         # in a child process  # doctest: +SKIP
>>> df = res.signals()                                   # pandas DataFrame  # doctest: +SKIP
>>> df = cosim.compare([res.out_dir, "runs/n50"])  # tidy metrics  # doctest: +SKIP
>>> cosim.report([res.out_dir, "runs/n50"])          # runs/report/  # doctest: +SKIP
>>> table = cosim.sweep("scenarios/sweep_small.toml", workers=2)  # doctest: +SKIP

The packages below this API: ``cosim.engine`` (the generic FMI
co-simulation), ``cosim.study`` (the jitter-suppression study: controller
blocks, identification, paper, metrics, sweeps), ``cosim.controller`` (the adaptive
law) and ``cosim.fmus`` (our FMUs from C).  ARCHITECTURE.md says who may import whom.
"""

from importlib import metadata as _metadata

from cosim.api import (
    examples,
    identify,
    load_scenario,
    paper,
    read_signals,
    report,
    simulate,
    sweep,
    validate,
)
from cosim.engine.errors import SimulationError, UserError
from cosim.engine.model.scenario import Scenario
from cosim.engine.output.result import RunResult

try:
    __version__ = _metadata.version("jitter-cosim")
except _metadata.PackageNotFoundError:  # a checkout that was never installed
    __version__ = "0+unknown"

# --- comparing runs: the compare/plot/export helpers are added here ---------------------------------
from cosim.api import compare, export_csv, plot  # noqa: E402

__all__ = [
    # scenarios
    "Scenario",
    "load_scenario",
    "validate",
    # runs
    "simulate",
    "RunResult",
    "read_signals",
    # studies
    "identify",
    "report",
    "sweep",
    "paper",
    "examples",
    # errors
    "UserError",
    "SimulationError",
    # comparing runs (see the marked place above)
    "compare",
    "plot",
    "export_csv",
]

