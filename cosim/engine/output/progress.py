"""Progress of a run in simulated seconds, with an ETA: a bar on a terminal, one line per 10 % elsewhere.

A log file or a CI job gets ``cosim run: 30% (12 of 40 s simulated), 2.1 s, ETA 4.9 s`` lines
instead of a bar's carriage returns; a terminal gets tqdm's bar counting simulated seconds.
"""

from __future__ import annotations

import sys
import time
from typing import IO, Any


class SimProgress:
    """Progress over the simulated interval ``[t0, t1]``; call :meth:`update` with the current time."""

    def __init__(self, t0: float, t1: float, name: str = "run", stream: IO[str] | None = None) -> None:
        self.t0, self.t1, self.name = t0, t1, name
        self.stream = stream if stream is not None else sys.stderr
        self.tic = time.perf_counter()
        self.done = t0
        self.next_tenth = 1
        self.bar = None
        if self.stream.isatty():
            self.bar = tqdm_class()(total=t1 - t0, unit="s", unit_scale=False, leave=False, file=self.stream,
                            bar_format="{l_bar}{bar}| {n:.3g}/{total:.3g} s simulated "
                            "[{elapsed}<{remaining}, {rate_fmt}]", desc=name)

    def update(self, t: float) -> None:
        """The simulation has reached time ``t``."""
        if self.bar is not None:
            self.bar.update(t - self.done)
        self.done = t
        if self.bar is None and self.t1 > self.t0:
            frac = (t - self.t0) / (self.t1 - self.t0)
            if frac * 10 >= self.next_tenth and frac < 1.0:
                while frac * 10 >= self.next_tenth:
                    self.next_tenth += 1
                elapsed = time.perf_counter() - self.tic
                eta = elapsed * (1 - frac) / frac if frac > 0 else float("nan")
                print(f"cosim {self.name}: {100 * frac:.0f}% ({t - self.t0:.4g} of {self.t1 - self.t0:.4g} s "
                      f"simulated), {elapsed:.1f} s, ETA {eta:.1f} s", file=self.stream, flush=True)

    def close(self) -> None:
        """Close the progress bar (if one is shown)."""
        if self.bar is not None:
            self.bar.close()


def tqdm_class(auto: bool = False) -> Any:
    """tqdm's bar class (``tqdm.auto``'s with ``auto``: a widget in a notebook), without its monitor thread.

    tqdm starts a monitor thread with its first bar, even a disabled one, and that thread outlives the
    bar: a process with a second thread isolates its later runs through a fork server instead of a
    direct fork (:func:`cosim.engine.process.isolate.default_mode`), which then lives until exit.

    Parameters
    ----------
    auto
        ``tqdm.auto``'s class (a notebook widget where one can be drawn) instead of the terminal's.
    """
    import tqdm  # noqa: PLC0415 - only where a bar is drawn

    tqdm.tqdm.monitor_interval = 0
    if auto:
        from tqdm.auto import tqdm as bar  # noqa: PLC0415

        return bar
    return tqdm.tqdm
