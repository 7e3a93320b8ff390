"""The filter K(s, theta) = theta^T alpha(s) of eq. (5) in a well-conditioned basis.

The paper's regressor is alpha(s) = [1, s, ..., s^N]^T / Lambda(s) with
Lambda(s) = (s + lam)^(N+1).  Its coefficients span hundreds of orders of
magnitude at N = 50, so we never realize it.  The Laguerre functions

    L_k(s) = sqrt(2 lam) / (s + lam) * ((s - lam) / (s + lam))^k,   k = 0..N,

span exactly the same space {Theta(s) / (s + lam)^(N+1) : deg Theta <= N}
(each L_k has numerator sqrt(2 lam) (s - lam)^k (s + lam)^(N-k), of degree N),
are orthonormal in H2 and all have |L_k(j w)| = sqrt(2 lam) / |j w + lam|, so
every regressor has the size of the signal it filters.

State space (x_k = L_k[z]):  x' = A x + b z with A = -lam I - 2 lam (strict
lower triangle of ones), b = sqrt(2 lam) 1.  A is lower triangular *Toeplitz*,
so its zero-order-hold transition matrix exp(A h) is lower triangular Toeplitz
too: it is stored as its first column and applied in N^2/2 operations.

The exact map to the paper's coordinates (theta_0..theta_N, ascending powers
of s) is theta_paper = M theta_lag with

    M = sqrt(2 lam) diag(lam^(N-j)) K diag((-1)^k),

K the Krawtchouk matrix (K_jk = coefficient of x^j in (1 - x)^k (1 + x)^(N-k)),
an integer matrix with K^2 = 2^N I.  Hence M^-1 is known in closed form and
nothing is inverted numerically.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .expm import expm


def _check(N: int, lam: float) -> None:
    if int(N) != N or N < 0:
        raise ValueError(f"N must be a non-negative integer (eq. (5)), got {N!r}")
    if not np.isfinite(lam) or lam <= 0:
        raise ValueError(f"lam must be > 0 so that Lambda(s) = (s + lam)^(N+1) is Hurwitz (eq. (5)): {lam!r}")


def krawtchouk(N: int) -> np.ndarray:
    """K[j, k] = coefficient of x^j in (1 - x)^k (1 + x)^(N - k), as floats.

    Built with exact integer arithmetic (Python ints), rounded once.
    """
    rows = []
    for k in range(N + 1):
        p = [1]
        for factor in [(1, -1)] * k + [(1, 1)] * (N - k):  # (c0 + c1 x)
            q = [0] * (len(p) + 1)
            for i, a in enumerate(p):
                q[i] += a * factor[0]
                q[i + 1] += a * factor[1]
            p = q
        rows.append(p)
    return np.array([[float(rows[k][j]) for k in range(N + 1)] for j in range(N + 1)])


@dataclass(frozen=True)
class LaguerreBasis:
    """Laguerre realization of alpha(s) of eq. (5): N + 1 functions, pole at -lam.

    Parameters
    ----------
    N
        Filter order: Theta(s) has degree N, there are N + 1 parameters.
    lam
        Pole of Lambda(s) = (s + lam)^(N+1), rad/s, > 0.
    """

    N: int
    lam: float

    def __post_init__(self) -> None:
        _check(self.N, self.lam)

    @property
    def n(self) -> int:
        """Number of parameters, N + 1."""
        return self.N + 1

    # --- continuous time ----------------------------------------------------------
    def A(self) -> np.ndarray:
        """State matrix, lower triangular Toeplitz: -lam on the diagonal, -2 lam below."""
        n = self.n
        return -self.lam * np.eye(n) - 2.0 * self.lam * np.tril(np.ones((n, n)), -1)

    def b(self) -> np.ndarray:
        """Input vector of the Laguerre chain: sqrt(2 lambda) in every entry."""
        return np.full(self.n, np.sqrt(2.0 * self.lam))

    def freqresp(self, w: np.ndarray) -> np.ndarray:
        """L_k(j w), shape (len(w), N + 1), by a running product of all-pass factors.

        Parameters
        ----------
        w : array_like
            Frequencies (rad/s).
        """
        s = 1j * np.atleast_1d(np.asarray(w, float))
        first = np.sqrt(2.0 * self.lam) / (s + self.lam)
        allpass = (s - self.lam) / (s + self.lam)
        out = np.empty((s.size, self.n), complex)
        out[:, 0] = first
        for k in range(1, self.n):
            out[:, k] = out[:, k - 1] * allpass
        return out

    # --- zero-order hold ----------------------------------------------------------
    def zoh(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact ZOH at step h: (c, gamma) with exp(A h) = toeplitz(c) (lower) and
        gamma = int_0^h exp(A t) dt b.

        Only the first column of exp(A h) is needed; it is the first column of the
        exponential of the augmented matrix [[A, b], [0, 0]] h.

        Parameters
        ----------
        h : float
            The step (s), > 0.
        """
        if not h > 0:
            raise ValueError(f"communication step h must be > 0, got {h!r}")
        n = self.n
        aug = np.zeros((n + 1, n + 1))
        aug[:n, :n] = self.A() * h
        aug[:n, n] = self.b() * h
        E = expm(aug)
        return E[:n, 0].copy(), E[:n, n].copy()

    # --- map to the paper's coordinates ------------------------------------------
    @cached_property
    def _kraw(self) -> np.ndarray:
        return krawtchouk(self.N)

    def paper_matrix(self, normalized: bool = False) -> np.ndarray:
        """M with theta_paper = M theta_lag (theta_paper ascending in powers of s).

        With ``normalized=True`` the powers are of x = s / lam instead of s, i.e.
        row j is divided by lam^(N - j): a matrix of moderate size for any N.

        Parameters
        ----------
        normalized : bool
            Powers of x = s / lam instead of s (moderate sizes for any N).
        """
        N, lam = self.N, self.lam
        signs = (-1.0) ** np.arange(N + 1)
        M = np.sqrt(2.0 * lam) * self._kraw * signs[None, :]
        if not normalized:
            with np.errstate(over="ignore"):
                M = M * (lam ** (N - np.arange(N + 1, dtype=float)))[:, None]
        return M

    def paper_matrix_inv(self, normalized: bool = False) -> np.ndarray:
        """M^-1 in closed form, M^-1 = diag((-1)^k) K diag(lam^(j-N)) / (2^N sqrt(2 lam)).

        Parameters
        ----------
        normalized : bool
            Powers of x = s / lam instead of s (moderate sizes for any N).
        """
        N, lam = self.N, self.lam
        signs = (-1.0) ** np.arange(N + 1)
        Minv = signs[:, None] * self._kraw / (2.0**N * np.sqrt(2.0 * lam))
        if not normalized:
            with np.errstate(under="ignore"):
                Minv = Minv * (lam ** (np.arange(N + 1, dtype=float) - N))[None, :]
        return Minv

    def to_paper(self, theta: np.ndarray, normalized: bool = False) -> np.ndarray:
        """The paper's theta_0..theta_N of eq. (5) from our Laguerre coordinates.

        Parameters
        ----------
        theta : array_like
            N + 1 parameters, Laguerre coordinates.
        normalized : bool
            As :meth:`paper_matrix`.
        """
        return self.paper_matrix(normalized) @ np.asarray(theta, float)

    def from_paper(self, theta_paper: np.ndarray, normalized: bool = False) -> np.ndarray:
        """Our Laguerre coordinates from the paper's theta_0..theta_N of eq. (5).

        Parameters
        ----------
        theta_paper : array_like
            N + 1 parameters in the paper's coordinates (ascending powers).
        normalized : bool
            As :meth:`paper_matrix`.
        """
        return self.paper_matrix_inv(normalized) @ np.asarray(theta_paper, float)

    def paper_P0(self, p: float = 100.0) -> np.ndarray:
        """The paper's P(0) = p I (its coordinates) expressed in ours: p M^-1 M^-T.

        The least-squares law (16) is equivariant under theta_paper = M theta_lag
        (phi_lag = M^T phi_paper, P_lag = M^-1 P_paper M^-T), so this P0 reproduces
        the paper's estimator exactly.

        Parameters
        ----------
        p : float
            The paper's scalar (its P(0) = p I; 100 in Sec. IV).
        """
        Minv = self.paper_matrix_inv()
        return p * Minv @ Minv.T
