"""Measured speed, side by side with peers: ``python -m benchmarks [--quick] [--out FILE]``.

Never part of the pass/fail test suite: timings on a shared 2-core machine are noisy, and a
benchmark reports how far a target is instead of failing.

Every benchmark module returns rows of one long table (:class:`Row`): an absolute figure, and where
it makes sense a ratio to a reference measured in the same process run, with the target and
whether it was met.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parent.parent

COLUMNS = ["benchmark", "case", "metric", "value", "unit", "ratio", "ratio_to", "target", "met", "how"]


@dataclass
class Row:
    """One measured figure.

    ``ratio`` is ``value / reference`` with ``ratio_to`` naming the reference; ``met`` is None when
    there is no target or the target could not be evaluated.
    """

    benchmark: str
    case: str
    metric: str
    value: float
    unit: str
    ratio: float | None = None
    ratio_to: str = ""
    target: str = ""
    met: bool | None = None
    how: str = ""


def frame(rows: list[Row]) -> pd.DataFrame:
    """Rows as a DataFrame with the standard columns, in order."""
    return pd.DataFrame([asdict(r) for r in rows], columns=COLUMNS)


def median_time(fn: Callable[[], float], repeats: int) -> tuple[float, list[float]]:
    """Median and all values of ``fn()`` (which returns a duration) over ``repeats`` calls."""
    values = [fn() for _ in range(max(1, repeats))]
    return statistics.median(values), values


def wall(fn: Callable[[], object]) -> float:
    """Wall time of one call of ``fn`` in seconds."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def machine() -> str:
    """One line naming this machine: CPU model, CPU count, Python."""
    import platform

    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} CPUs, Python {platform.python_version()}, {platform.system()}"
