"""'Did you mean ...?' for misspelt keys, component, port and variable names."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


def did_you_mean(name: str, options: Iterable[str], listing: bool = True) -> str:
    """A sentence ending an error message: the closest valid name, else (optionally) the valid names."""
    options = [str(o) for o in options]
    best = difflib.get_close_matches(str(name), options, n=1, cutoff=0.6)
    if best:
        return f"; did you mean {best[0]!r}?"
    if listing and options:
        shown = sorted(options)
        more = f" (and {len(shown) - 12} more)" if len(shown) > 12 else ""
        return f"; valid names: {', '.join(shown[:12])}{more}."
    return "."
