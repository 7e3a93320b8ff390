"""The matrix exponential of the exact ZOH, in numpy: Padé [13/13] with scaling and squaring.

The zero-order-hold discretizations of the run-time path (the Laguerre bank of eq. (5) and the
cascade alpha(s) G0(s), ``controller.basis`` and ``controller.lti.zoh``) need exp(M) of a few
small matrices.  ``scipy.linalg.expm`` would do, but importing ``scipy.linalg`` costs about a
quarter of a second (its array-API layer touches every numpy submodule), more than the rest of
a short run's start; this is the same algorithm as the FMUs' C (``fmus/c/expm.c``): Higham,
"The scaling and squaring method for the matrix exponential revisited", SIAM J. Matrix Anal.
Appl. 26 (2005), degree 13 only, which gives double precision for any norm once
``||M 2^-s||_1 <= theta_13``.  ``tests/test_expm.py`` checks it against ``scipy.linalg.expm``.
"""

from __future__ import annotations

import math

import numpy as np

#: coefficients b_0..b_13 of the [13/13] Padé approximant (Higham 2005, Table 2.3)
_B = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
      129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
      40840800.0, 960960.0, 16380.0, 182.0, 1.0)
#: the largest 1-norm for which degree 13 needs no scaling (Higham 2005, Table 2.3)
THETA_13 = 5.371920351148152


def expm(M: np.ndarray) -> np.ndarray:
    """exp(M) of a square float64 matrix.

    Parameters
    ----------
    M : (n, n) array_like
        Real, finite.

    Returns
    -------
    (n, n) ndarray

    Raises
    ------
    ValueError
        ``M`` is not square, holds NaN/inf, or its exponential overflows.
    """
    A = np.array(M, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"expm: need a square matrix, got shape {A.shape}")
    n = A.shape[0]
    if n == 0:
        return A.copy()
    norm1 = float(np.abs(A).sum(axis=0).max())
    if not math.isfinite(norm1):
        raise ValueError("expm: the matrix holds NaN or inf")
    s = max(0, math.ceil(math.log2(norm1 / THETA_13))) if norm1 > THETA_13 else 0
    A = A * 2.0 ** -s  # a power of two: exact
    eye = np.eye(n)
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A4 @ A2
    b = _B
    U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2) + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye)
    V = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye
    E = np.linalg.solve(V - U, V + U)  # r_13(A) = (V - U)^-1 (V + U)
    for _ in range(s):
        E = E @ E
    if not np.isfinite(E).all():
        raise ValueError("expm: the exponential overflows")
    return E
