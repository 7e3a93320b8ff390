"""The compiled per-step kernel of the controllers (numba, nopython, no allocation).

One implementation of eq. (18) in discrete time, used by both
``AdaptiveController`` (adapt flag on) and ``FixedController`` (off).
All state lives in one float64 workspace ``ws`` (layout in ``Layout``); the
signals are written into ``sig`` in place.  Passing two arrays keeps numba's
dispatch cost low.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# scalar slots of ws
U = 0          # u applied at the current step (set by output())
U_NEXT = 1     # saturated u for the next step
U_RAW = 2      # unsaturated -tau0 theta^T alpha[z] for the next step
ND = 3         # n_d of eq. (17)
H = 4          # communication step
TAU0 = 5
D0 = 6         # feedthrough of G0
ND_A = 7       # exp(-delta0 h)
ND_B = 8       # (1 - exp(-delta0 h)) / delta0
PMIN = 9
SIGMA = 10
THMAX = 11     # inf: no projection
UMAX = 12
ADAPT = 13     # 1.0: update theta and P
N_SCALARS = 16

# signal slots (order = controller signal_names)
SIGNAL_NAMES = (
    "u", "z", "eps", "m2", "theta_norm", "lambda_min_P", "saturated",
    "y", "yhat0", "phi_norm", "adapting",
)
S_U, S_Z, S_EPS, S_M2, S_TH, S_LMIN, S_SAT, S_Y, S_YH, S_PHI, S_AD = range(len(SIGNAL_NAMES))

# integer slots of iw: n, n0, then offsets
(I_N, I_N0, I_TH, I_X, I_CHI, I_XI0, I_XI, I_C, I_GAM, I_F, I_GC, I_PHI0, I_GAM0, I_C0, I_Q, I_G, I_T,
 I_T0) = range(18)


class Layout:
    """Offsets of the arrays packed in ws, for n = N + 1 parameters and n0 = order of G0."""

    def __init__(self, n: int, n0: int) -> None:
        sizes = [
            ("theta", n), ("x", n), ("chi", n), ("xi0", n0), ("xi", n0), ("c", n), ("gam", n),
            ("F", n * n0), ("gc", n), ("Phi0", n0 * n0), ("Gam0", n0), ("C0", n0), ("Q", n * (n + 1) // 2),
            ("g", n), ("t", n), ("t0", n0),
        ]
        self.n, self.n0 = n, n0
        self.offset: dict[str, int] = {}
        self.size: dict[str, int] = {}
        o = N_SCALARS
        for name, k in sizes:
            self.offset[name] = o
            self.size[name] = k
            o += k
        self.total = o
        self.iw = np.array([n, n0] + [self.offset[name] for name, _ in sizes], dtype=np.int64)

    def view(self, ws: np.ndarray, name: str) -> np.ndarray:
        o, k = self.offset[name], self.size[name]
        v = ws[o:o + k]
        if name == "F":
            return v.reshape(self.n, self.n0)
        if name == "Phi0":
            return v.reshape(self.n0, self.n0)
        return v


def pack_lower(S: np.ndarray) -> np.ndarray:
    """Lower triangle of a symmetric matrix, row by row (the storage of Q)."""
    return S[np.tril_indices(S.shape[0])]


def unpack_lower(q: np.ndarray, n: int) -> np.ndarray:
    S = np.zeros((n, n))
    S[np.tril_indices(n)] = q
    return S + np.tril(S, -1).T


@njit(cache=True, inline="always", boundscheck=False, fastmath={"reassoc", "contract"})
def _symv(Q: np.ndarray, n: int, v: np.ndarray, out: np.ndarray) -> None:
    """out = Q v for Q symmetric in packed lower storage; one sequential pass over Q."""
    for i in range(n):
        out[i] = 0.0
    r = 0
    for i in range(n):
        vi = v[i]
        acc = 0.0
        for j in range(i):
            q = Q[r + j]
            acc += q * v[j]
            out[j] += q * vi
        out[i] += acc + Q[r + i] * vi
        r += i + 1


@njit(cache=True, nogil=True, boundscheck=False, fastmath={"reassoc", "contract"})
def step(ws: np.ndarray, iw: np.ndarray, sig: np.ndarray, y: float) -> None:
    """One communication step at t_k with measured y(t_k); u(t_k) is in ws[U].

    z_k = y_k - G0[u](t_k);  phi_k = tau0 G0 alpha [z](t_k) (past z only);
    eps_k = (z_k - theta^T phi_k) / m2_k;  least squares (16) with the floor
    P = Q + p_min I (Q the pure-LS covariance, so lambda_min(P) >= p_min);
    optional sigma-modification; projection onto |theta| <= theta_max (18);
    then all filter states advance by their exact ZOH over [t_k, t_k + h).

    fastmath is limited to re-association and FMA contraction (vectorized sums);
    results stay deterministic for a given machine and build.
    """
    n = iw[I_N]
    n0 = iw[I_N0]
    th = ws[iw[I_TH]:iw[I_TH] + n]
    x = ws[iw[I_X]:iw[I_X] + n]
    chi = ws[iw[I_CHI]:iw[I_CHI] + n]
    xi0 = ws[iw[I_XI0]:iw[I_XI0] + n0]
    xi = ws[iw[I_XI]:iw[I_XI] + n0]
    c = ws[iw[I_C]:iw[I_C] + n]  # first column of exp(A_L h), reversed
    gam = ws[iw[I_GAM]:iw[I_GAM] + n]
    F = ws[iw[I_F]:iw[I_F] + n * n0].reshape((n, n0))
    gc = ws[iw[I_GC]:iw[I_GC] + n]
    Phi0 = ws[iw[I_PHI0]:iw[I_PHI0] + n0 * n0].reshape((n0, n0))
    Gam0 = ws[iw[I_GAM0]:iw[I_GAM0] + n0]
    C0 = ws[iw[I_C0]:iw[I_C0] + n0]
    Q = ws[iw[I_Q]:iw[I_Q] + n * (n + 1) // 2]  # packed lower triangle
    g = ws[iw[I_G]:iw[I_G] + n]
    tv = ws[iw[I_T]:iw[I_T] + n]
    t0 = ws[iw[I_T0]:iw[I_T0] + n0]

    u = ws[U]
    tau0 = ws[TAU0]
    thmax = ws[THMAX]
    sig[S_SAT] = 1.0 if (u != 0.0 and abs(ws[U_RAW]) > ws[UMAX]) else 0.0
    # z = y - G0[u], eq. (10)
    yh = ws[D0] * u
    for i in range(n0):
        yh += C0[i] * xi0[i]
    z = y - yh
    m2 = 1.0 + ws[ND]
    # prediction theta^T phi with phi = tau0 chi (tv holds phi)
    pred = 0.0
    phin2 = 0.0
    for i in range(n):
        p = tau0 * chi[i]
        tv[i] = p
        pred += th[i] * p
        phin2 += p * p
    e = z - pred

    adapt = ws[ADAPT] > 0.5
    thn2 = 0.0
    if adapt:
        w = ws[H] / m2
        pmin = ws[PMIN]
        # g = Q phi, a = phi^T Q phi
        _symv(Q, n, tv, g)
        a = 0.0
        for i in range(n):
            a += g[i] * tv[i]
        beta = w / (1.0 + w * a)
        # Sherman-Morrison form of Q^-1 <- Q^-1 + w phi phi^T, on the packed lower
        # triangle: Q is symmetric by construction
        r = 0
        for i in range(n):
            bgi = beta * g[i]
            for j in range(i + 1):
                Q[r + j] -= bgi * g[j]
            r += i + 1
        # gain w Q+ phi = beta g, plus the floor's normalized share
        kp = w * pmin / (1.0 + w * pmin * phin2)
        for i in range(n):
            g[i] = (beta * g[i] + kp * tv[i]) * e
        sigma = ws[SIGMA]
        # trial step and whether it leaves the ball of (18)
        tn2 = 0.0
        ndot = 0.0
        for i in range(n):
            v = th[i] + g[i]
            tn2 += v * v
            ndot += th[i] * g[i]
        if sigma > 0.0 or tn2 > thmax * thmax:
            # tv = P theta = Q theta + p_min theta (phi no longer needed)
            _symv(Q, n, th, tv)
            thn2 = 0.0
            for i in range(n):
                tv[i] += pmin * th[i]
                thn2 += th[i] * th[i]
            if sigma > 0.0:
                hs = ws[H] * sigma
                ndot = 0.0
                for i in range(n):
                    g[i] -= hs * tv[i]
                    ndot += th[i] * g[i]
            if thn2 >= thmax * thmax * (1.0 - 1e-9) and ndot > 0.0:
                # on the boundary with an outward step: remove the P-metric
                # normal component, grad g = 2 theta (eq. (18))
                tpt = 0.0
                for i in range(n):
                    tpt += th[i] * tv[i]
                if tpt > 0.0:
                    f = ndot / tpt
                    for i in range(n):
                        g[i] -= f * tv[i]
        thn2 = 0.0
        for i in range(n):
            v = th[i] + g[i]
            th[i] = v
            thn2 += v * v
        if thn2 > thmax * thmax:
            # a discrete step leaves the ball by O(step^2) (or jumps out): back onto it
            f = thmax / np.sqrt(thn2)
            for i in range(n):
                th[i] *= f
            thn2 = thmax * thmax
    else:
        for i in range(n):
            thn2 += th[i] * th[i]

    # --- advance the filters over [t_k, t_k + h) (exact ZOH) -----------------------
    # G0 driven by u: xi0 <- Phi0 xi0 + Gam0 u
    for i in range(n0):
        acc = Gam0[i] * u
        for j in range(n0):
            acc += Phi0[i, j] * xi0[j]
        t0[i] = acc
    for i in range(n0):
        xi0[i] = t0[i]
    # Laguerre states of z (x) and of the G0 path (chi):
    # x <- toeplitz_lower(c) x + gam z, chi <- toeplitz_lower(c) chi + F xi + gc z,
    # in place from the bottom row up (row i reads only entries j <= i)
    for i in range(n - 1, -1, -1):
        ax = gam[i] * z
        ac = gc[i] * z
        for j in range(n0):
            ac += F[i, j] * xi[j]
        o = n - 1 - i  # c is stored reversed: c[o + j] = first column entry i - j
        for j in range(i + 1):
            cij = c[o + j]
            ax += cij * x[j]
            ac += cij * chi[j]
        x[i] = ax
        chi[i] = ac
    for i in range(n0):
        acc = Gam0[i] * z
        for j in range(n0):
            acc += Phi0[i, j] * xi[j]
        t0[i] = acc
    for i in range(n0):
        xi[i] = t0[i]
    # n_d of eq. (17), exact for z held over the step
    ws[ND] = ws[ND_A] * ws[ND] + ws[ND_B] * z * z

    # next control u = -tau0 theta^T alpha[z] (depends on past z only), saturated
    acc = 0.0
    for i in range(n):
        acc += th[i] * x[i]
    ur = -tau0 * acc
    umax = ws[UMAX]
    ws[U_RAW] = ur
    ws[U_NEXT] = min(max(ur, -umax), umax)

    sig[S_U] = u
    sig[S_Z] = z
    sig[S_EPS] = e / m2
    sig[S_M2] = m2
    sig[S_TH] = np.sqrt(thn2)
    sig[S_Y] = y
    sig[S_YH] = yh
    sig[S_PHI] = np.sqrt(phin2)
    sig[S_AD] = 1.0 if adapt else 0.0


@njit(cache=True, nogil=True, boundscheck=False)
def lambda_min_sym(A: np.ndarray, work: np.ndarray) -> float:
    """Smallest eigenvalue of the symmetric matrix A (overwritten), single-threaded.

    Householder reduction to tridiagonal form, then bisection on the Sturm
    sequence count.  Used for covariance monitoring: deterministic and free of
    the threaded BLAS that a shared machine makes slow.  ``work`` has >= 4 n entries.
    """
    n = A.shape[0]
    d = work[:n]
    e = work[n:2 * n]
    v = work[2 * n:3 * n]
    p = work[3 * n:4 * n]
    for k in range(n - 2):
        m = n - k - 1
        s = 0.0
        for i in range(m):
            s += A[k + 1 + i, k] ** 2
        xnorm = np.sqrt(s)
        d[k] = A[k, k]
        if xnorm == 0.0:
            e[k] = 0.0
            continue
        alpha = -xnorm if A[k + 1, k] >= 0 else xnorm
        for i in range(m):
            v[i] = A[k + 1 + i, k]
        v[0] -= alpha
        vn = 0.0
        for i in range(m):
            vn += v[i] * v[i]
        vn = np.sqrt(vn)
        e[k] = alpha
        if vn == 0.0:
            continue
        for i in range(m):
            v[i] /= vn
        Kv = 0.0
        for i in range(m):
            acc = 0.0
            for j in range(m):
                acc += A[k + 1 + i, k + 1 + j] * v[j]
            p[i] = acc
            Kv += v[i] * acc
        for i in range(m):
            p[i] -= Kv * v[i]
        for i in range(m):
            for j in range(m):
                A[k + 1 + i, k + 1 + j] -= 2.0 * (v[i] * p[j] + p[i] * v[j])
    if n >= 2:
        d[n - 2] = A[n - 2, n - 2]
        e[n - 2] = A[n - 1, n - 2]
    d[n - 1] = A[n - 1, n - 1]
    # Gershgorin bounds of the tridiagonal matrix
    lo = np.inf
    hi = -np.inf
    for i in range(n):
        r = (abs(e[i - 1]) if i > 0 else 0.0) + (abs(e[i]) if i < n - 1 else 0.0)
        lo = min(lo, d[i] - r)
        hi = max(hi, d[i] + r)
    scale = max(abs(lo), abs(hi), 1e-300)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if hi - lo <= 1e-15 * scale or mid == lo or mid == hi:
            break
        # number of eigenvalues below mid
        count = 0
        q = 1.0
        for i in range(n):
            q = d[i] - mid - ((e[i - 1] ** 2) / q if i > 0 else 0.0)
            if q == 0.0:
                q = -1e-300 * scale
            if q < 0.0:
                count += 1
        if count >= 1:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)
