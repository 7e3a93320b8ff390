"""SISO cascades of small sections: the well-conditioned form of every model here.

A high-order plant is never expanded into one polynomial (the degree-19
coefficients of ``BeamPlant19`` span ~80 orders of magnitude).  It is kept as a
list of first- and second-order :class:`Section` objects, realized one by one
in a scaled form and connected in series by :func:`cascade`; its response is
the product of the sections' responses (:func:`freqresp`).

Used by ``fmus.plants`` (the plant definitions), ``controller.identify`` (the
fitted G0) and the study layer; it knows nothing of FMUs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import control

__all__ = ["Section", "cascade", "cascade_abcd", "freqresp"]

#: (A, B, C, D) as 2-D float arrays: B (n, 1), C (1, n), D (1, 1)
ABCD = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class Section:
    """A SISO section of order 1 or 2: ``num(s)/den(s)`` with monic ``den``.

    ``num`` and ``den`` are coefficient tuples, highest power first, of equal
    length (a proper section).  Low degree keeps them well conditioned.
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    name: str = ""

    def __post_init__(self) -> None:
        if len(self.num) != len(self.den) or len(self.den) not in (2, 3):
            raise ValueError(f"section {self.name!r}: need proper order-1 or order-2 num/den")
        if self.den[0] != 1.0:
            raise ValueError(f"section {self.name!r}: den must be monic")

    @property
    def order(self) -> int:
        """Order of the section (degree of its denominator)."""
        return len(self.den) - 1

    def ss(self) -> control.StateSpace:
        """:meth:`abcd` as a python-control ``StateSpace``."""
        import control  # noqa: PLC0415 - python-control only for callers that want its objects

        return control.ss(*self.abcd())

    def abcd(self) -> ABCD:
        """Scaled realization: for order 2, A = [[0, w], [-w, -a1]], w = sqrt(a0).

        Entries of A are O(w) instead of O(w^2) as in companion form, and the
        gain is split evenly between B and C.
        """
        num = np.asarray(self.num, float)
        den = np.asarray(self.den, float)
        d = num[0]
        r = num - d * den  # strictly proper remainder, r[0] == 0
        if self.order == 1:
            A = np.array([[-den[1]]])
            B = np.array([[1.0]])
            C = np.array([[r[1]]])
        else:
            a1, a0 = den[1], den[2]
            if a0 <= 0:
                raise ValueError(f"section {self.name!r}: need a0 > 0 for the scaled form")
            w = np.sqrt(a0)
            A = np.array([[0.0, w], [-w, -a1]])
            B = np.array([[0.0], [1.0]])
            C = np.array([[r[2] / w, r[1]]])
        # Share the gain between B and C so neither is large (the Pade sections'
        # C is ~1e5 otherwise); the transfer function is unchanged.
        beta = np.sqrt(np.abs(C).max()) if np.abs(C).max() > 0 else 1.0
        return A, B * beta, C / beta, np.array([[d]])

    def freqresp(self, w: np.ndarray) -> np.ndarray:
        """Complex response at s = j w, evaluated from the low-degree factors."""
        s = 1j * np.asarray(w, float)
        return np.polyval(self.num, s) / np.polyval(self.den, s)


def cascade(sections: list[Section]) -> control.StateSpace:
    """Series connection u -> s1 -> s2 -> ... -> y as one block-triangular StateSpace."""
    import control  # noqa: PLC0415 - python-control only for callers that want its objects

    return control.ss(*cascade_abcd(sections))


def cascade_abcd(sections: list[Section]) -> ABCD:
    """:func:`cascade` as numpy arrays (A, B, C, D), without python-control."""
    A = np.zeros((0, 0))
    B = np.zeros((0, 1))
    C = np.zeros((1, 0))
    D = np.ones((1, 1))
    for sec in sections:
        a, b, c, d = (np.asarray(m, float) for m in sec.abcd())
        n, m = A.shape[0], a.shape[0]
        A_new = np.zeros((n + m, n + m))
        A_new[:n, :n] = A
        A_new[n:, :n] = b @ C
        A_new[n:, n:] = a
        B = np.vstack([B, b @ D])
        C = np.hstack([d @ C, c])
        D = d @ D
        A = A_new
    return A, B, C, D


def freqresp(sections: list[Section], w: np.ndarray) -> np.ndarray:
    """Product of the sections' responses at j w (never an expanded polynomial)."""
    out = np.ones(np.shape(w), complex)
    for sec in sections:
        out = out * sec.freqresp(w)
    return out
