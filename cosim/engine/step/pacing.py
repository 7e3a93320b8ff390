"""Real-time pacing of a run (``[run] realtime``, ``overrun``): the pacer both loops call, its statistics.

``[run] realtime = FACTOR`` (``cosim run --realtime [FACTOR]``) makes simulated time advance at FACTOR
times wall time: the step plan then starts every step with a :class:`cosim.engine.step.instructions.Pace`
instruction, which calls ``cosim_pace`` of ``c/pace.c`` (absolute deadlines on ``CLOCK_MONOTONIC``,
``clock_nanosleep`` with ``TIMER_ABSTIME``) -- the C loop through the function's address, the Python
loop through ctypes, so both backends pace and measure with the same code.  Without ``realtime`` no
Pace instruction exists and the run is the one it always was.

``[run] overrun`` says what a step that starts after its deadline does (it is counted, never skipped):

- ``"catch-up"`` (default): the schedule stays; the steps after it run back to back until on time;
- ``"slip"``: the schedule moves by the overrun (the late step's start is the new origin).

:meth:`Pacer.stats` reads the pacer after the run: lateness percentiles (50, 90, 99, 99.9, max), the
overruns, the achieved real-time factor and the loop's compute time per step (run.json ``timing``).
"""

from __future__ import annotations

import ctypes
import functools
from ctypes import c_double, c_int, c_int32, c_int64
from pathlib import Path
from typing import Any

import numpy as np

from cosim.engine.errors import SimulationError
from cosim.engine.model.scenario import OVERRUN_POLICIES
from cosim.engine.step import native

SOURCE = Path(__file__).resolve().parent / "c" / "pace.c"
POLICIES = OVERRUN_POLICIES
PERCENTILES = (50.0, 90.0, 99.0, 99.9)
_NBINS = 64 + 58 * 64   # NBINS of pace.c


class PaceState(ctypes.Structure):
    """``pace_t`` of pace.c."""

    _fields_ = [
        ("period", c_double), ("policy", c_int32), ("started", c_int32),
        ("n_base", c_int64), ("base", c_int64), ("first", c_int64), ("n_first", c_int64),
        ("last", c_int64), ("n_last", c_int64),
        ("steps", c_int64), ("overruns", c_int64), ("slipped_ns", c_int64),
        ("late_max", c_int64), ("comp_max", c_int64), ("late_max_n", c_int64), ("comp_max_n", c_int64),
        ("late_sum", c_double), ("comp_sum", c_double),
        ("late_hist", c_int64 * _NBINS), ("comp_hist", c_int64 * _NBINS),
    ]


@functools.cache
def library() -> ctypes.CDLL:
    """pace.c, built with the project's compile helper next to the step executor (loaded once)."""
    lib = native.load_built("pace", SOURCE, "real-time pacer")
    lib.cosim_pace.restype = None
    for fn, res, args in (("cosim_pace_bin_lo", c_int64, [c_int]), ("cosim_pace_bins", c_int, []),
                          ("cosim_pace_bin", c_int, [c_int64])):
        getattr(lib, fn).restype, getattr(lib, fn).argtypes = res, args
    if lib.cosim_pace_bins() != _NBINS:
        raise SimulationError(f"{SOURCE.name}: NBINS is not {_NBINS} (pacing.py)")
    return lib


def settings(run: dict[str, Any]) -> tuple[float, str] | None:
    """``(factor, policy)`` of a ``[run]`` table (checked by the scenario loader), None if unpaced.

    Parameters
    ----------
    run : dict
        The scenario's ``[run]`` table (``realtime``, ``overrun``).
    """
    factor = run.get("realtime", False)
    if factor is False:
        return None
    return (1.0 if factor is True else float(factor)), run.get("overrun", POLICIES[0])


class Pacer:
    """The pacer of one run: its ``pace_t`` and the function both loops call (``fn(state, n)``).

    Parameters
    ----------
    t0 : float
        The run's start time (s): the simulated time of step 0.
    h : float
        The communication step (s).
    factor : float
        Simulated time per wall time (``[run] realtime``): a step lasts ``h / factor`` of wall time.
    policy : str
        ``"catch-up"`` or ``"slip"`` (``[run] overrun``).
    """

    def __init__(self, t0: float, h: float, factor: float, policy: str) -> None:
        self.t0, self.h, self.factor, self.policy = t0, h, factor, policy
        self.state = PaceState()
        self.state.period = h / factor * 1e9
        self.state.policy = POLICIES.index(policy)
        self.ptr = ctypes.pointer(self.state)
        self.fn = library().cosim_pace
        self.address = ctypes.cast(self.fn, ctypes.c_void_p).value

    def stats(self) -> dict[str, Any]:
        """The timing statistics of the run so far (run.json ``timing``; times in microseconds)."""
        s = self.state
        lo = _bin_edges()
        out: dict[str, Any] = {"realtime": self.factor, "overrun_policy": self.policy,
                               "paced_steps": int(s.steps), "overruns": int(s.overruns),
                               "slipped_s": s.slipped_ns * 1e-9}
        if s.steps:
            late = np.frombuffer(s.late_hist, dtype=np.int64)
            out["lateness_us"] = {**_percentiles(late, lo), "max": s.late_max * 1e-3,
                                  "mean": s.late_sum / s.steps * 1e-3}
            out["lateness_max_at"] = self.t0 + s.late_max_n * self.h   # simulated time of the worst step
            out["lateness_hist"] = _sparse(late, lo)
        if s.steps > 1:
            comp = np.frombuffer(s.comp_hist, dtype=np.int64)
            out["compute_us"] = {**_percentiles(comp, lo), "max": s.comp_max * 1e-3,
                                 "mean": s.comp_sum / (s.steps - 1) * 1e-3}
            out["compute_max_at"] = self.t0 + s.comp_max_n * self.h
            wall = (s.last - s.first) * 1e-9
            out["achieved_factor"] = (s.n_last - s.n_first) * self.h / wall if wall > 0 else None
        return out


@functools.cache
def _bin_edges() -> np.ndarray:
    """The lower edge (ns) of every histogram bin of pace.c."""
    lib = library()
    return np.array([lib.cosim_pace_bin_lo(b) for b in range(_NBINS)], dtype=np.float64)


def _percentiles(counts: np.ndarray, lo: np.ndarray) -> dict[str, float]:
    """Percentiles (us) of a histogram: the lower edge of the bin holding the p-th value."""
    cum = np.cumsum(counts)
    total = int(cum[-1])
    out = {}
    for p in PERCENTILES:
        b = int(np.searchsorted(cum, p / 100.0 * total, side="left"))
        out[f"p{p:g}"] = float(lo[min(b, len(lo) - 1)]) * 1e-3
    return out


def _sparse(counts: np.ndarray, lo: np.ndarray) -> list[list[float]]:
    """The non-empty bins as [lower edge in us, count] (the report's histogram)."""
    idx = np.flatnonzero(counts)
    return [[float(lo[b]) * 1e-3, int(counts[b])] for b in idx]
