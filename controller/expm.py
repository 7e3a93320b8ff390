"""The matrix exponential of the exact ZOH, in numpy: Padé [13/13] with scaling and squaring.

The zero-order-hold discretizations of the run-time path (the Laguerre bank of eq. (5) and the
cascade alpha(s) G0(s), ``controller.basis`` and ``controller.lti.zoh``) need exp(M) of a few
small matrices.  ``scipy.linalg.expm`` would do, but importing ``scipy.linalg`` costs about a
quarter of a second (its array-API layer touches every numpy submodule), more than the rest of
a short run's start; this is the same algorithm as the FMUs' C (``fmus/c/expm.c``): Higham,
"The scaling and squaring method for the matrix exponential revisited", SIAM J. Matrix Anal.
Appl. 26 (2005), degree 13 only, which gives double precision for any norm once
``||M 2^-s||_1 <= theta_13``.  ``tests/test_expm.py`` checks it against ``scipy.linalg.expm``.

No BLAS: the products and the solve are sums of rank-one updates in a fixed order, every operation
one correctly rounded IEEE multiply, add or divide (numpy's elementwise loops, which never fuse a
multiply-add).  BLAS kernels differ by CPU (OpenBLAS also reads ``OPENBLAS_CORETYPE``) in how they
order and fuse a product's sums, and the controller's set-up then differed in the last bit from one
machine to the next; the adaptive loop carried that into y.  This way the same scenario gives the
same bits on any IEEE machine (``tests/test_determinism_blas.py`` runs it under three kernel sets).
The cost is a few milliseconds per set-up (n <= a few hundred, once per run).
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
    A2 = _matmul(A, A)
    A4 = _matmul(A2, A2)
    A6 = _matmul(A4, A2)
    b = _B
    U = _matmul(A, _matmul(A6, b[13] * A6 + b[11] * A4 + b[9] * A2) + b[7] * A6 + b[5] * A4 + b[3] * A2
                + b[1] * eye)
    V = _matmul(A6, b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye
    E = _solve(V - U, V + U)  # r_13(A) = (V - U)^-1 (V + U)
    for _ in range(s):
        E = _matmul(E, E)
    if not np.isfinite(E).all():
        raise ValueError("expm: the exponential overflows")
    return E


def _matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A @ B as the sum over k of A[:, k] B[k, :], in order k = 0, 1, ...: the same bits anywhere."""
    C = np.zeros((A.shape[0], B.shape[1]))
    for k in range(A.shape[1]):
        C += np.multiply.outer(A[:, k], B[k])
    return C


def _solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A^-1 B by Gaussian elimination with partial pivoting (as LAPACK's getrf/getrs), in fixed order."""
    A, X = A.copy(), B.copy()
    n = A.shape[0]
    for k in range(n):
        p = k + int(np.argmax(np.abs(A[k:, k])))
        if A[p, k] == 0.0:
            raise ValueError("expm: the Pade denominator is singular")
        if p != k:
            A[[k, p]] = A[[p, k]]
            X[[k, p]] = X[[p, k]]
        f = A[k + 1:, k] / A[k, k]
        A[k + 1:, k:] -= np.multiply.outer(f, A[k, k:])
        X[k + 1:] -= np.multiply.outer(f, X[k])
    for k in range(n - 1, -1, -1):  # back substitution, one column of U at a time
        X[k] /= A[k, k]
        X[:k] -= np.multiply.outer(A[:k, k], X[k])
    return X
