"""Small LTI helpers shared by the controller modules: realization, ZOH, responses.

Everything works on (A, B, C, D) arrays of a *SISO* system realized in a
well-conditioned (balanced) form; nothing here expands a polynomial.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .expm import expm

SS = tuple[np.ndarray, np.ndarray, np.ndarray, float]


def is_lti(obj: Any) -> bool:
    """Whether ``obj`` is a python-control LTI object, without importing python-control.

    An object of that class can exist only once the package is imported, so
    the run-time path (tuples and sections) never loads it and its imports
    (scipy.signal, matplotlib).
    """
    control = sys.modules.get("control")
    return control is not None and isinstance(obj, control.LTI)


def as_ss(sys: Any) -> SS:
    """A python-control LTI (TF or SS), a list of sections (objects with ``ss()``)
    or an (A, B, C, D) tuple, as balanced SISO arrays (A, B (n,), C (n,), D).

    Balancing: a diagonal similarity (:func:`balance_scaling`, LAPACK gebal's
    scaling) equalizes the row and column norms of A, then the input/output gain
    is split evenly between B and C.  The transfer function is unchanged.
    """
    if isinstance(sys, tuple) and len(sys) == 4:
        A, B, C, D = (np.asarray(m, float) for m in sys)
    elif isinstance(sys, Sequence) and sys and all(hasattr(s, "ss") for s in sys):
        # u -> s1 -> s2 -> ...: python-control builds the block-triangular series realization
        import control  # noqa: PLC0415

        casc = functools.reduce(control.series, [s.ss() for s in sys])
        A, B, C, D = (np.asarray(m, float) for m in (casc.A, casc.B, casc.C, casc.D))
    elif is_lti(sys):
        import control  # noqa: PLC0415 - already imported: sys is one of its objects

        if getattr(sys, "ninputs", 1) != 1 or getattr(sys, "noutputs", 1) != 1:
            raise ValueError("need a SISO system (one input u, one output y)")
        if sys.isdtime(strict=True):
            raise ValueError("need a continuous-time system (dt = 0)")
        s = sys if isinstance(sys, control.StateSpace) else control.ss(sys)
        A, B, C, D = (np.asarray(m, float) for m in (s.A, s.B, s.C, s.D))
    else:
        raise TypeError(
            f"expected a python-control LTI object, sections or (A, B, C, D); got {type(sys).__name__}"
        )
    n = A.shape[0]
    B = B.reshape(n)
    C = C.reshape(n)
    D = float(np.asarray(D).reshape(-1)[0]) if np.size(D) else 0.0
    if n == 0:
        return A.reshape(0, 0), B, C, D
    scale = balance_scaling(A)
    A = A * scale[None, :] / scale[:, None]
    B = B / scale
    C = C * scale
    nb, nc = np.linalg.norm(B), np.linalg.norm(C)
    if nb > 0 and nc > 0:
        r = np.sqrt(nc / nb)
        B, C = B * r, C / r
    return A, B, C, D


def balance_scaling(A: np.ndarray) -> np.ndarray:
    """The diagonal D (powers of 2) that balances ``D^-1 A D``: LAPACK gebal's scaling, job 'S'.

    What ``scipy.linalg.matrix_balance(A, permute=False, separate=True)`` returns as its scale
    (``tests/test_expm.py`` checks they are equal), without importing ``scipy.linalg``.
    Parlett and Reinsch's iteration as LAPACK 3.5+ does it: for each index, the power of 2 that
    brings the 2-norms of its column and row closest, applied when it reduces their sum by 5 %,
    until a sweep changes nothing.  Powers of 2 keep the balanced matrix exact.

    Parameters
    ----------
    A : (n, n) array_like
        Real, finite.

    Returns
    -------
    (n,) ndarray
        The diagonal of D.
    """
    A = np.array(A, dtype=float)
    n = A.shape[0]
    scale = np.ones(n)
    sfmin1 = np.finfo(float).tiny / (np.finfo(float).eps / 2)  # LAPACK dlamch('S') / dlamch('P')
    sfmax1 = 1.0 / sfmin1
    sfmin2, sfmax2 = sfmin1 * 2.0, 1.0 / (sfmin1 * 2.0)
    converged = False
    while not converged:
        converged = True
        for i in range(n):
            c = float(np.linalg.norm(A[:, i]))
            r = float(np.linalg.norm(A[i, :]))
            ca = float(np.abs(A[:, i]).max())
            ra = float(np.abs(A[i, :]).max())
            if c == 0.0 or r == 0.0:
                continue
            if not np.isfinite(c + ca + ra + r):
                raise ValueError("balance_scaling: the matrix holds NaN or inf")
            g, f, s = r / 2.0, 1.0, c + r
            while c < g and max(f, c, ca) < sfmax2 and min(r, g, ra) > sfmin2:
                f, c, ca, r, g, ra = f * 2.0, c * 2.0, ca * 2.0, r / 2.0, g / 2.0, ra / 2.0
            g = c / 2.0
            while g >= r and max(r, ra) < sfmax2 and min(f, c, g, ca) > sfmin2:
                f, c, g, ca, r, ra = f / 2.0, c / 2.0, g / 2.0, ca / 2.0, r * 2.0, ra * 2.0
            if c + r >= 0.95 * s:
                continue
            if f < 1.0 and scale[i] < 1.0 and f * scale[i] <= sfmin1:
                continue
            if f > 1.0 and scale[i] > 1.0 and scale[i] >= sfmax1 / f:
                continue
            scale[i] *= f
            A[i, :] /= f
            A[:, i] *= f
            converged = False
    return scale


def poles(ss: SS) -> np.ndarray:
    """Eigenvalues of A of a state-space tuple.

    Parameters
    ----------
    ss : tuple
        (A, B, C, D).
    """
    return np.linalg.eigvals(ss[0]) if ss[0].size else np.zeros(0, complex)


def freqresp(ss: SS, w: np.ndarray) -> np.ndarray:
    """C (j w I - A)^-1 B + D at each w.

    A is reduced once to upper Hessenberg form H = Z^T A Z (orthogonal Z); then
    (j w I - H) x = Z^T B is solved for all frequencies at once by Gaussian
    elimination with partial pivoting between adjacent rows (backward stable, growth
    at most n) and back substitution, vectorized over w: O(n^2) per frequency in a
    few array operations, where one LAPACK solve per frequency cost ~35 us each (a
    robustness table's 20,000-point grid took 0.7 s for the 19th-order plant).
    """
    A, B, C, D = ss
    w = np.atleast_1d(np.asarray(w, float))
    n = A.shape[0]
    if n == 0:
        return np.full(w.shape, D, complex)
    import scipy.linalg  # noqa: PLC0415 - not on a run's path (its import costs ~0.25 s)

    H, Z = scipy.linalg.hessenberg(A, calc_q=True)
    Bh, Ch = Z.T @ B, C @ Z
    flat = w.reshape(-1)
    out = np.empty(flat.shape, complex)
    chunk = max(1, 2**20 // (n * n))  # frequencies per pass: ~16 MB of work arrays
    for k in range(0, flat.size, chunk):
        x = _hessenberg_solve(H, Bh, 1j * flat[k:k + chunk])
        out[k:k + chunk] = x @ Ch + D
    return out.reshape(w.shape)


def _hessenberg_solve(H: np.ndarray, b: np.ndarray, s: np.ndarray) -> np.ndarray:
    """x with (s_k I - H) x_k = b for each s_k, H upper Hessenberg; rows of the result are the x_k."""
    n = H.shape[0]
    # frequencies last: every row operation below is one contiguous array operation over all s_k
    M = np.repeat(-H.astype(complex)[:, :, None], s.size, axis=2)
    M[np.arange(n), np.arange(n)] += s
    r = np.repeat(b.astype(complex)[:, None], s.size, axis=1)
    for k in range(n - 1):
        # pivot: the larger of the two candidates in column k (rows k and k + 1)
        swap = np.abs(M[k + 1, k]) > np.abs(M[k, k])
        if swap.any():
            upper = M[k, k:, swap].copy()
            M[k, k:, swap] = M[k + 1, k:, swap]
            M[k + 1, k:, swap] = upper
            r[k, swap], r[k + 1, swap] = r[k + 1, swap], r[k, swap].copy()
        piv = np.where(M[k, k] == 0, np.finfo(float).tiny, M[k, k])  # s on an eigenvalue: a huge x
        m = M[k + 1, k] / piv
        M[k + 1, k:] -= m * M[k, k:]
        r[k + 1] -= m * r[k]
    x = np.empty_like(r)
    for k in range(n - 1, -1, -1):
        x[k] = (r[k] - np.einsum("ij,ij->j", M[k, k + 1:], x[k + 1:])) / M[k, k]
    return x.T


def zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization: (exp(A h), int_0^h exp(A t) dt B)."""
    n = A.shape[0]
    B2 = B.reshape(n, -1)
    aug = np.zeros((n + B2.shape[1], n + B2.shape[1]))
    aug[:n, :n] = A * h
    aug[:n, n:] = B2 * h
    E = expm(aug)
    return E[:n, :n], E[:n, n:].reshape(B.shape)


def high_frequency_gain(ss: SS) -> float:
    """D if nonzero, else the first nonzero Markov parameter C A^k B."""
    A, B, C, D = ss
    if D != 0.0:
        return D
    v = B.copy()
    for _ in range(A.shape[0]):
        g = float(C @ v)
        if abs(g) > 1e-14 * (np.linalg.norm(C) * np.linalg.norm(v) + 1e-300):
            return g
        v = A @ v
    raise ValueError("G0 is identically zero: no high-frequency gain (tau0 of eq. (10))")


def impulse_l1(ss: Any, t_fast: float | None = None, rtol: float = 1e-6, t_max: float = 200.0) -> float:
    """L1 norm |D| + int_0^inf |C exp(A t) B| dt of a stable SISO system.

    The integral is done on exact samples of the impulse response (transition
    matrix exp(A dt) by expm) with the trapezoid rule, in two stretches: a fine
    step resolving the fastest pole, then a step resolving the slowest
    oscillation, until the state has decayed by ``rtol``.
    """
    if not (isinstance(ss, tuple) and len(ss) == 4):
        ss = as_ss(ss)
    A, B, C, D = ss
    total = abs(D)
    if A.shape[0] == 0:
        return total
    p = poles(ss)
    if np.any(p.real >= 0):
        return np.inf
    fast = np.max(np.abs(p))
    slow_decay = np.min(-p.real)
    dt1 = 0.02 / fast
    # long stretch: resolve the oscillations of the slowly decaying poles
    slowish = p[-p.real < 20 * slow_decay + 1e-12]
    dt2 = min(0.02 / max(np.max(np.abs(slowish)), 1e-12), 0.02 / slow_decay)
    t1 = t_fast if t_fast is not None else 30.0 / np.min(-p[np.abs(p) > 0.2 * fast].real)
    t_end = min(np.log(1.0 / rtol) / slow_decay * 1.5, t_max)
    x = B.astype(float).copy()
    t = 0.0
    for dt, t_stop in ((dt1, min(t1, t_end)), (dt2, t_end)):
        if t >= t_stop:
            continue
        Phi = expm(A * dt)
        steps = int(np.ceil((t_stop - t) / dt))
        # in blocks of k steps: y = (C Phi^j)_{j=1..k} x is one (k, n) product and x moves on by
        # Phi^k, O(k n) per block instead of the O(k n^2) of forming every Phi^j x
        block = 1024
        CP = np.empty((block, A.shape[0]))
        row = C.astype(float)
        for j in range(block):
            row = row @ Phi
            CP[j] = row
        Pblock = np.linalg.matrix_power(Phi, block)
        y_prev = float(C @ x)
        done = 0
        while done < steps:
            k = min(block, steps - done)
            ys = CP[:k] @ x
            total += dt * (0.5 * abs(y_prev) + np.abs(ys[:-1]).sum() + 0.5 * abs(ys[-1]))
            y_prev = float(ys[-1])
            x = Pblock @ x if k == block else np.linalg.matrix_power(Phi, k) @ x
            done += k
        t += steps * dt
    return total


def as_freq_callable(G: Any) -> Callable[[np.ndarray], np.ndarray]:
    """A frequency-response callable w -> G(j w) from a callable, sections or an LTI."""
    if callable(G) and not is_lti(G):
        return lambda w: np.asarray(G(np.asarray(w, float)), complex)
    if isinstance(G, Sequence) and G and all(hasattr(s, "freqresp") for s in G):
        def f(w: np.ndarray) -> np.ndarray:
            out = np.ones(np.shape(w), complex)
            for sec in G:
                out = out * sec.freqresp(w)
            return out
        return f
    ss = as_ss(G)
    return lambda w: freqresp(ss, w)
