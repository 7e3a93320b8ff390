"""The plant definitions: nominal model G0 of eq. (20) and the 19th-order G.

This is the one readable model file of the project.  Every number here has a
physical meaning; change them here and rebuild (``python -m fmus build``).

The paper publishes only the reduced model G0(s), eq. (20), and says it was
identified from a 19th-order G(s).  We *define* G as

    G(s) = G0(s) * P4(s) * M1(s) * ... * M6(s)        (order 3 + 4 + 12 = 19)

so that G = G0 (1 + Delta_m) as in eq. (1), with Delta_m small below ~520 rad/s
(where the disturbances live) and large between 1000 and 3000 rad/s.

Numerics: G is never expanded into a degree-19 polynomial (its coefficients
span ~80 orders of magnitude).  It is kept as a cascade of first- and
second-order *sections*, each realized in a scaled form whose entries are of
the order of the section's natural frequency.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

# --- G0(s), eq. (20) -----------------------------------------------------------
G0_GAIN = 0.0018            # high-frequency gain of G0 (tau0 = 1 / G0_GAIN)
G0_ZEROS = (0.1442, -710.2, 960.0)  # rad/s; two right-half-plane zeros: G0 is non-minimum phase
G0_REAL_POLE = -162.4       # rad/s
G0_QUADRATIC = (1781.0, 8.357e5)    # s^2 + 1781 s + 8.357e5: poles at about -890 +/- 168j rad/s

# --- P4(s): (4,4) Pade approximant of exp(-s tau) ------------------------------
DELAY = 40e-6               # s; sensor read-out and computation delay
PADE_ORDER = 4

# --- M_k(s): structural modes of the mirror mount ------------------------------
# M_k(s) = (wp^2/wz^2) (s^2 + 2 zz wz s + wz^2) / (s^2 + 2 zp wp s + wp^2),
# unit DC gain, wp = 2 pi f, wz = r wp.
#          f (Hz)  r     zeta_p zeta_z
MODES = (
    (180.0, 1.04, 0.02, 0.03),
    (420.0, 0.97, 0.02, 0.03),
    (700.0, 1.05, 0.03, 0.04),
    (1100.0, 0.96, 0.02, 0.03),
    (1600.0, 1.03, 0.03, 0.04),
    (2300.0, 0.97, 0.02, 0.03),
)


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
        return len(self.den) - 1

    def ss(self) -> control.StateSpace:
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
        return control.ss(A, B * beta, C / beta, np.array([[d]]))

    def freqresp(self, w: np.ndarray) -> np.ndarray:
        """Complex response at s = j w, evaluated from the low-degree factors."""
        s = 1j * np.asarray(w, float)
        return np.polyval(self.num, s) / np.polyval(self.den, s)


def _mode_section(f: float, r: float, zp: float, zz: float, k: int) -> Section:
    wp = 2 * np.pi * f
    wz = r * wp
    g = wp**2 / wz**2
    return Section((g, g * 2 * zz * wz, g * wz**2), (1.0, 2 * zp * wp, wp**2), f"M{k}")


def _pade_sections(tau: float, order: int) -> list[Section]:
    """Pade approximant of exp(-s tau) as second-order all-pass sections.

    The roots are found in the normalized variable x = s tau, where the
    polynomial's coefficients are O(1), then scaled back: no ill-conditioned
    high-degree polynomial in s is ever factored.
    """
    if order % 2:
        raise ValueError("only even Pade orders are supported")
    num, den = control.pade(1.0, order)  # in x = s * tau
    den = np.asarray(den) / den[0]
    poles = np.roots(den) / tau
    upper = sorted((p for p in poles if p.imag > 0), key=lambda p: abs(p))
    if len(upper) != order // 2:
        raise ValueError("unexpected real Pade poles")
    sections = []
    for i, p in enumerate(upper, 1):
        a1, a0 = -2 * p.real, abs(p) ** 2
        sections.append(Section((1.0, -a1, a0), (1.0, a1, a0), f"P{order}_{i}"))
    return sections


def nominal_sections() -> list[Section]:
    """G0(s) of eq. (20) as a cascade of a first- and a second-order section."""
    z1, z2, z3 = G0_ZEROS
    first = Section((G0_GAIN, -G0_GAIN * z1), (1.0, -G0_REAL_POLE), "G0_1")
    second = Section((1.0, -(z2 + z3), z2 * z3), (1.0, *G0_QUADRATIC), "G0_2")
    return [first, second]


def beam_sections(mode_scale: float = 1.0, delay: float = DELAY) -> list[Section]:
    """The 19th-order G(s) as sections: G0, P4 (delay), M1..M6.

    Parameters
    ----------
    mode_scale
        Multiplies every mode frequency; 1.0 is the plant of record.  Used by
        parameter studies ("BeamPlant19 with its modes moved").
    delay
        The read-out delay tau of the Pade factor, in seconds.
    """
    modes = [_mode_section(f * mode_scale, r, zp, zz, k) for k, (f, r, zp, zz) in enumerate(MODES, 1)]
    return nominal_sections() + _pade_sections(delay, PADE_ORDER) + modes


def cascade(sections: list[Section]) -> control.StateSpace:
    """Series connection u -> s1 -> s2 -> ... -> y as one block-triangular StateSpace."""
    A = np.zeros((0, 0))
    B = np.zeros((0, 1))
    C = np.zeros((1, 0))
    D = np.ones((1, 1))
    for sec in sections:
        s = sec.ss()
        a, b, c, d = (np.asarray(m, float) for m in (s.A, s.B, s.C, s.D))
        n, m = A.shape[0], a.shape[0]
        A_new = np.zeros((n + m, n + m))
        A_new[:n, :n] = A
        A_new[n:, :n] = b @ C
        A_new[n:, n:] = a
        B = np.vstack([B, b @ D])
        C = np.hstack([d @ C, c])
        D = d @ D
        A = A_new
    return control.ss(A, B, C, D)


def freqresp(sections: list[Section], w: np.ndarray) -> np.ndarray:
    """Product of the sections' responses at j w (never an expanded polynomial)."""
    out = np.ones(np.shape(w), complex)
    for sec in sections:
        out = out * sec.freqresp(w)
    return out


def G0() -> control.StateSpace:
    """Nominal plant G0(s), eq. (20), order 3."""
    return cascade(nominal_sections())


def G(mode_scale: float = 1.0) -> control.StateSpace:
    """Full-order plant G(s) = G0 (1 + Delta_m), eq. (1), order 19."""
    return cascade(beam_sections(mode_scale))


def delta_m(w: np.ndarray, mode_scale: float = 1.0) -> np.ndarray:
    """Multiplicative uncertainty Delta_m(j w) = G/G0 - 1 of eq. (1)."""
    return freqresp(beam_sections(mode_scale)[2:], w) - 1.0


#: Name -> sections of the plants we ship as FMUs.
PLANTS = {
    "BeamPlant19": beam_sections,
    "NominalPlant3": nominal_sections,
}
