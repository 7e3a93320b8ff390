"""Parameter studies on Dask: the sweep file, its expansion into runs, and the study.

The sweep file's format is documented in :mod:`cosim.study.sweep.spec`.
"""

from cosim.study.sweep.execute import FINISHED, MARKER
from cosim.study.sweep.expand import RunSpec, expand, run_key
from cosim.study.sweep.spec import Axis, Sweep, load_sweep
from cosim.study.sweep.study import run_sweep, save_table
from cosim.study.sweep.variants import variant_sections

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
    "save_table",
    "variant_sections",
]
