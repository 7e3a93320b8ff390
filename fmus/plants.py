"""The plant definitions: nominal model G0 of eq. (20) and the 19th-order G.

This is the one readable model file of the project.  Every number here has a
physical meaning; change them here and rebuild (``python -m cosim.fmus build``).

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

from typing import TYPE_CHECKING

import numpy as np

# the section type and its algebra live with the controller's LTI tools; re-exported here
from cosim.controller.sections import Section, cascade, freqresp  # noqa: F401

if TYPE_CHECKING:
    import control

# python-control is imported where its objects are made (G0(), G(), the 2 x 2 models, the Pade
# coefficients), not here: the plant names and sections are read on the run-time path of every
# scenario, which must not pay for python-control's imports (scipy.signal, matplotlib).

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


def _mode_section(f: float, r: float, zp: float, zz: float, k: int) -> Section:
    wp = 2 * np.pi * f
    wz = r * wp
    g = wp**2 / wz**2
    return Section((g, g * 2 * zz * wz, g * wz**2), (1.0, 2 * zp * wp, wp**2), f"M{k}")


def pade_denominator(order: int) -> list[float]:
    """Denominator of the (order, order) Pade approximant of exp(-x), highest power first, monic.

    d(x) = sum_k c_k x^k with c_0 = 1, c_k = c_{k-1} (order - k + 1) / (2 order - k + 1) / k
    (Golub and van Loan, Matrix Computations, Sec. 11.3); the numerator is d(-x).  Only the
    denominator is needed: its roots are the poles, the zeros are their mirror images.
    """
    c = [1.0]
    for k in range(1, order + 1):
        c.append(c[-1] * ((order - k + 1) / (2 * order - k + 1) / k))
    top = c[-1]
    return [ck / top for ck in reversed(c)]


def _pade_sections(tau: float, order: int) -> list[Section]:
    """Pade approximant of exp(-s tau) as second-order all-pass sections.

    The roots are found in the normalized variable x = s tau, where the
    polynomial's coefficients are O(1), then scaled back: no ill-conditioned
    high-degree polynomial in s is ever factored.
    """
    if order % 2:
        raise ValueError("only even Pade orders are supported")
    den = np.asarray(pade_denominator(order))  # in x = s * tau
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


def G0() -> control.StateSpace:
    """Nominal plant G0(s), eq. (20), order 3."""
    return cascade(nominal_sections())


def G(mode_scale: float = 1.0) -> control.StateSpace:
    """Full-order plant G(s) = G0 (1 + Delta_m), eq. (1), order 19.

    Parameters
    ----------
    mode_scale : float
        Factor on the six mirror-mode frequencies (1: BeamPlant19; sweeps use variants).
    """
    return cascade(beam_sections(mode_scale))


def delta_m(w: np.ndarray, mode_scale: float = 1.0) -> np.ndarray:
    """Multiplicative uncertainty Delta_m(j w) = G/G0 - 1 of eq. (1).

    Parameters
    ----------
    w : numpy.ndarray
        Frequencies (rad/s).
    mode_scale : float
        As :func:`G`.
    """
    return freqresp(beam_sections(mode_scale)[2:], w) - 1.0


#: Name -> sections of the plants we ship as FMUs.
PLANTS = {
    "BeamPlant19": beam_sections,
    "NominalPlant3": nominal_sections,
}


# --- BeamPlant2x2: a tip/tilt fast-steering mirror --------------------------------
# Each axis is BeamPlant19 (G0 P4 M1..M6); the two axes' mount modes are detuned a
# little, as on a real mirror (x: the plant of record, y: modes 3 % higher).  The
# actuator commands are cross-coupled on the inputs by geometry and crosstalk:
#     y = diag(G_x, G_y) [[1, c], [c, 1]] u,
# c = COUPLING by default; c is a *fixed* parameter of the FMU ("c", set before
# initialization like any start value), applied in C as u_eff = (I + c E) u.
AXES = ("x", "y")
AXIS_MODE_SCALE = {"x": 1.0, "y": 1.03}
COUPLING = 0.04
COUPLING_PATTERN = ((0.0, 1.0), (1.0, 0.0))   # E in u_eff = (I + c E) u


def coupling_matrix(c: float = COUPLING) -> np.ndarray:
    """The input coupling [[1, c], [c, 1]] of BeamPlant2x2."""
    return np.eye(2) + c * np.asarray(COUPLING_PATTERN)


def beam2x2_sections() -> list[list[list[Section] | None]]:
    """The uncoupled core diag(G_x, G_y) of BeamPlant2x2 as a 2 x 2 matrix of cascades."""
    return [[beam_sections(AXIS_MODE_SCALE["x"]), None], [None, beam_sections(AXIS_MODE_SCALE["y"])]]


def _diag_ss(gx: control.StateSpace, gy: control.StateSpace, M: np.ndarray) -> control.StateSpace:
    """diag(gx, gy) M as one block-diagonal StateSpace (the realization the FMU uses)."""
    nx = gx.nstates
    A = np.zeros((nx + gy.nstates,) * 2)
    A[:nx, :nx], A[nx:, nx:] = gx.A, gy.A
    B = np.zeros((A.shape[0], 2))
    B[:nx, 0], B[nx:, 1] = np.asarray(gx.B)[:, 0], np.asarray(gy.B)[:, 0]
    C = np.zeros((2, A.shape[0]))
    C[0, :nx], C[1, nx:] = np.asarray(gx.C)[0], np.asarray(gy.C)[0]
    D = np.diag([float(np.asarray(gx.D)[0, 0]), float(np.asarray(gy.D)[0, 0])])
    import control  # noqa: PLC0415

    return control.ss(A, B @ M, C, D @ M)


def G2x2(c: float = COUPLING) -> control.StateSpace:
    """BeamPlant2x2, y = diag(G_x, G_y) [[1, c], [c, 1]] u, order 38 (the FMU's spec)."""
    gx, gy = (cascade(beam_sections(AXIS_MODE_SCALE[a])) for a in AXES)
    return _diag_ss(gx, gy, coupling_matrix(c))


def G0_2x2(c: float = 0.0) -> control.StateSpace:
    """Nominal two-axis model diag(G0, G0) [[1, c], [c, 1]], order 6 (c = 0: one G0 per axis)."""
    g0 = G0()
    return _diag_ss(g0, g0, coupling_matrix(c))


def freqresp2x2(w: np.ndarray, c: float = COUPLING) -> np.ndarray:
    """G(j w) of BeamPlant2x2 from the sections' products, shape (len(w), 2, 2)."""
    w = np.atleast_1d(np.asarray(w, float))
    g = np.zeros((w.size, 2, 2), complex)
    for k, axis in enumerate(AXES):
        g[:, k, k] = freqresp(beam_sections(AXIS_MODE_SCALE[axis]), w)
    return g @ coupling_matrix(c)


#: Name -> 2 x 2 matrix of cascades of the MIMO plants we ship as FMUs (with the coupling c).
MIMO_PLANTS = {
    "BeamPlant2x2": beam2x2_sections,
}
