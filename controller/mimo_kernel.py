"""The compiled per-step kernel of the coupled (MIMO) adaptive law (numba, nopython, no allocation).

One call = one communication step of ``controller.mimo.CoupledAdaptiveController``
(derivation in that module).  All state lives in one float64 workspace ``ws``
whose layout is :class:`Layout`; integer sizes and offsets are in ``iw``; the
signals are written into ``sig`` in place.  The covariance is the packed lower
triangle of a 4 (N + 1) square matrix (20 910 numbers at N = 50): the step
reads it once for both products Q phi_0, Q phi_1 and writes it once for the
rank-two update, which is what the cost per step is made of.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# scalar slots of ws
ND = 0         # n_d of eq. (17)
H = 1
ND_A = 2       # exp(-delta0 h)
ND_B = 3       # (1 - exp(-delta0 h)) / delta0
PMIN = 4
THMAX = 5      # per-axis ball radius (inf: no projection)
ADAPT = 6      # 1.0: update theta and P
U = 8          # u applied at the current step, 2 slots
U_NEXT = 10    # saturated u for the next step, 2 slots
U_RAW = 12     # unsaturated u for the next step, 2 slots
TAU0 = 14      # 2 slots
UMAX = 16      # 2 slots
N_SCALARS = 20

SIGNAL_NAMES = (
    "u_x", "u_y", "z_x", "z_y", "eps_x", "eps_y", "m2", "theta_norm", "theta_norm_x", "theta_norm_y",
    "lambda_min_P", "saturated_x", "saturated_y", "y_x", "y_y", "yhat0_x", "yhat0_y", "phi_norm", "adapting",
)
(S_U, S_U1, S_Z, S_Z1, S_EPS, S_EPS1, S_M2, S_TH, S_THX, S_THY, S_LMIN, S_SAT, S_SAT1, S_Y, S_Y1, S_YH, S_YH1,
 S_PHI, S_AD) = range(len(SIGNAL_NAMES))

# integer slots of iw
I_N, I_N0, I_NE = 0, 1, 2          # N + 1, padded order of the G0 entries, number of nonzero entries
I_EK, I_EI = 3, 7                  # entry e is G0[k, i]: output k = iw[I_EK + e], input i = iw[I_EI + e]
I_OFF = 11                         # offsets of the arrays, in Layout order
ARRAYS = ("theta", "x", "chi", "xi0", "xi", "c", "gam", "Phi0", "Gam0", "C0", "D0", "Q", "phi", "g", "dth",
          "v", "t0")


class Layout:
    """Offsets of the arrays in ws for n = N + 1 and ``ne`` nonzero G0 entries of padded order n0.

    theta[(2 i + j) n + l] is coefficient l of K_ij (u_i from z_j); x[j] = alpha[z_j];
    chi[e, j] = alpha[G0_e[z_j]]; xi0[e] = state of G0_e driven by u_i; xi[e, j] = state of
    G0_e driven by z_j; phi[k] the regressor of output k; g, v work vectors of 4 n.
    """

    def __init__(self, n: int, n0: int, ne: int) -> None:
        npar = 4 * n
        sizes = {
            "theta": npar, "x": 2 * n, "chi": ne * 2 * n, "xi0": ne * n0, "xi": ne * 2 * n0, "c": n, "gam": n,
            "Phi0": ne * n0 * n0, "Gam0": ne * n0, "C0": ne * n0, "D0": ne, "Q": npar * (npar + 1) // 2,
            "phi": 2 * npar, "g": 2 * npar, "dth": npar, "v": 2 * npar, "t0": n0,
        }
        self.n, self.n0, self.ne, self.npar = n, n0, ne, npar
        self.offset: dict[str, int] = {}
        self.size: dict[str, int] = {}
        o = N_SCALARS
        for name in ARRAYS:
            self.offset[name], self.size[name] = o, sizes[name]
            o += sizes[name]
        self.total = o
        self.iw = np.zeros(I_OFF + len(ARRAYS), dtype=np.int64)
        self.iw[I_N], self.iw[I_N0], self.iw[I_NE] = n, n0, ne
        self.iw[I_OFF:] = [self.offset[a] for a in ARRAYS]

    def view(self, ws: np.ndarray, name: str) -> np.ndarray:
        o, k = self.offset[name], self.size[name]
        shape = {"x": (2, self.n), "chi": (self.ne, 2, self.n), "xi0": (self.ne, self.n0),
                 "xi": (self.ne, 2, self.n0), "Phi0": (self.ne, self.n0, self.n0), "Gam0": (self.ne, self.n0),
                 "C0": (self.ne, self.n0), "phi": (2, self.npar), "g": (2, self.npar), "v": (2, self.npar)}
        v = ws[o:o + k]
        return v.reshape(shape[name]) if name in shape else v


@njit(cache=True, inline="always", boundscheck=False, fastmath={"reassoc", "contract"})
def _symv2(Q: np.ndarray, m: int, a: np.ndarray, b: np.ndarray, oa: np.ndarray, ob: np.ndarray) -> None:
    """oa = Q a, ob = Q b for Q symmetric in packed lower storage; one pass over Q."""
    for i in range(m):
        oa[i] = 0.0
        ob[i] = 0.0
    r = 0
    for i in range(m):
        ai = a[i]
        bi = b[i]
        acc_a = 0.0
        acc_b = 0.0
        for j in range(i):
            q = Q[r + j]
            acc_a += q * a[j]
            acc_b += q * b[j]
            oa[j] += q * ai
            ob[j] += q * bi
        q = Q[r + i]
        oa[i] += acc_a + q * ai
        ob[i] += acc_b + q * bi
        r += i + 1


@njit(cache=True, nogil=True, boundscheck=False, fastmath={"reassoc", "contract"})
def step(ws: np.ndarray, iw: np.ndarray, sig: np.ndarray, y0: float, y1: float) -> None:
    """One communication step at t_k with measured y(t_k) = (y0, y1); u(t_k) is in ws[U:U+2].

    z = y - G0[u];  phi_k = tau0_i alpha[G0_ki[z_j]] per block (i, j) (past z only);
    e = z - Theta^T phi (a-priori, vector);  vector least squares (16) with w = h / m^2
    as two sequential rank-one updates (exactly the batch update); the floor P = Q + p_min I;
    projection per axis onto |theta_i| <= theta_max; then every filter advances by its
    exact ZOH over [t_k, t_k + h) and u(t_k + h) = -tau0_i sum_j theta_ij^T alpha[z_j], saturated.
    """
    n = iw[I_N]
    n0 = iw[I_N0]
    ne = iw[I_NE]
    npar = 4 * n
    o = iw[I_OFF:]
    th = ws[o[0]:o[0] + npar]
    x = ws[o[1]:o[1] + 2 * n].reshape((2, n))
    chi = ws[o[2]:o[2] + ne * 2 * n].reshape((ne, 2, n))
    xi0 = ws[o[3]:o[3] + ne * n0].reshape((ne, n0))
    xi = ws[o[4]:o[4] + ne * 2 * n0].reshape((ne, 2, n0))
    c = ws[o[5]:o[5] + n]               # first column of exp(A_L h), reversed
    gam = ws[o[6]:o[6] + n]
    Phi0 = ws[o[7]:o[7] + ne * n0 * n0].reshape((ne, n0, n0))
    Gam0 = ws[o[8]:o[8] + ne * n0].reshape((ne, n0))
    C0 = ws[o[9]:o[9] + ne * n0].reshape((ne, n0))
    D0 = ws[o[10]:o[10] + ne]
    Q = ws[o[11]:o[11] + npar * (npar + 1) // 2]
    phi = ws[o[12]:o[12] + 2 * npar].reshape((2, npar))
    g = ws[o[13]:o[13] + 2 * npar].reshape((2, npar))
    dth = ws[o[14]:o[14] + npar]
    v = ws[o[15]:o[15] + 2 * npar].reshape((2, npar))
    t0 = ws[o[16]:o[16] + n0]

    u0 = ws[U]
    u1 = ws[U + 1]
    for i in range(2):
        sig[S_SAT + i] = 1.0 if (ws[U + i] != 0.0 and abs(ws[U_RAW + i]) > ws[UMAX + i]) else 0.0
    # z = y - G0[u], eq. (10), as a vector
    yh0 = 0.0
    yh1 = 0.0
    for e in range(ne):
        ui = u0 if iw[I_EI + e] == 0 else u1
        acc = D0[e] * ui
        for a in range(n0):
            acc += C0[e, a] * xi0[e, a]
        if iw[I_EK + e] == 0:
            yh0 += acc
        else:
            yh1 += acc
    z0 = y0 - yh0
    z1 = y1 - yh1
    m2 = 1.0 + ws[ND]
    # regressors phi_k, block (i, j) = tau0_i chi[e(k, i), j]; zero where G0[k, i] = 0
    for k in range(2):
        for p in range(npar):
            phi[k, p] = 0.0
    for e in range(ne):
        k = iw[I_EK + e]
        i = iw[I_EI + e]
        t = ws[TAU0 + i]
        for j in range(2):
            base = (2 * i + j) * n
            for l in range(n):
                phi[k, base + l] = t * chi[e, j, l]
    p0 = phi[0]
    p1 = phi[1]
    pred0 = 0.0
    pred1 = 0.0
    n00 = 0.0
    n11 = 0.0
    for p in range(npar):
        pred0 += th[p] * p0[p]
        pred1 += th[p] * p1[p]
        n00 += p0[p] * p0[p]
        n11 += p1[p] * p1[p]
    e0 = z0 - pred0
    e1 = z1 - pred1

    adapt = ws[ADAPT] > 0.5
    thmax = ws[THMAX]
    if adapt:
        w = ws[H] / m2
        pmin = ws[PMIN]
        g0 = g[0]
        g1 = g[1]
        _symv2(Q, npar, p0, p1, g0, g1)          # g0 = Q phi_0, g1 = Q phi_1
        a00 = 0.0
        a01 = 0.0
        for p in range(npar):
            a00 += p0[p] * g0[p]
            a01 += p1[p] * g0[p]
        # measurement 0 (Sherman-Morrison), with the floor's normalized share of the gain
        b0 = w / (1.0 + w * a00)
        k0 = w * pmin / (1.0 + w * pmin * n00)
        for p in range(npar):
            dth[p] = (b0 * g0[p] + k0 * p0[p]) * e0
        # measurement 1 sees Q1 = Q - b0 g0 g0^T and the error after the first update
        d1 = 0.0
        for p in range(npar):
            d1 += p1[p] * dth[p]
        e1p = e1 - d1
        a11 = 0.0
        for p in range(npar):
            g1[p] -= b0 * a01 * g0[p]               # g1 <- Q1 phi_1
            a11 += p1[p] * g1[p]
        b1 = w / (1.0 + w * a11)
        k1 = w * pmin / (1.0 + w * pmin * n11)
        for p in range(npar):
            dth[p] += (b1 * g1[p] + k1 * p1[p]) * e1p
        # Q <- Q - b0 g0 g0^T - b1 g1 g1^T on the packed lower triangle (symmetric by construction)
        r = 0
        for i in range(npar):
            x0 = b0 * g0[i]
            x1 = b1 * g1[i]
            for j in range(i + 1):
                Q[r + j] -= x0 * g0[j] + x1 * g1[j]
            r += i + 1
        # projection of (18) per axis: S = {|theta_i| <= theta_max, i = x, y}, theta_i = [theta_i0; theta_i1]
        nb = 2 * n
        if thmax < np.inf:
            s0 = 0.0
            s1 = 0.0
            r0 = 0.0
            r1 = 0.0
            for p in range(nb):
                s0 += th[p] * th[p]
                r0 += th[p] * dth[p]
                s1 += th[nb + p] * th[nb + p]
                r1 += th[nb + p] * dth[nb + p]
            lim = thmax * thmax * (1.0 - 1e-9)
            out0 = s0 >= lim and r0 > 0.0
            out1 = s1 >= lim and r1 > 0.0
            if out0 or out1:
                # v_i = P grad g_i / 2 = (Q + p_min I) theta^(i), theta^(i) = theta on block i only
                for p in range(npar):
                    g0[p] = th[p] if p < nb else 0.0
                    g1[p] = th[p] if p >= nb else 0.0
                _symv2(Q, npar, g0, g1, v[0], v[1])
                for p in range(npar):
                    v[0, p] += pmin * g0[p]
                    v[1, p] += pmin * g1[p]
                # Gram matrix S_il = theta^(i)T P theta^(l) and the normal components r_i
                S00 = 0.0
                S01 = 0.0
                S11 = 0.0
                for p in range(npar):
                    S00 += g0[p] * v[0, p]
                    S01 += g0[p] * v[1, p]
                    S11 += g1[p] * v[1, p]
                f0 = 0.0
                f1 = 0.0
                if out0 and out1:
                    det = S00 * S11 - S01 * S01
                    if det > 0.0:
                        f0 = (S11 * r0 - S01 * r1) / det
                        f1 = (S00 * r1 - S01 * r0) / det
                elif out0 and S00 > 0.0:
                    f0 = r0 / S00
                elif out1 and S11 > 0.0:
                    f1 = r1 / S11
                for p in range(npar):
                    dth[p] -= f0 * v[0, p] + f1 * v[1, p]
        for p in range(npar):
            th[p] += dth[p]
        if thmax < np.inf:
            # a discrete step leaves a ball by O(step^2) (or jumps out): back onto it, per axis
            for i in range(2):
                s = 0.0
                for p in range(i * nb, (i + 1) * nb):
                    s += th[p] * th[p]
                if s > thmax * thmax:
                    f = thmax / np.sqrt(s)
                    for p in range(i * nb, (i + 1) * nb):
                        th[p] *= f

    # --- advance the filters over [t_k, t_k + h) (exact ZOH) -----------------------
    for e in range(ne):
        ui = u0 if iw[I_EI + e] == 0 else u1
        # G0_e driven by u_i (for z), then by z_j (for the regressor): xi <- Phi0 xi + Gam0 input
        for a in range(n0):
            acc = Gam0[e, a] * ui
            for b in range(n0):
                acc += Phi0[e, a, b] * xi0[e, b]
            t0[a] = acc
        for a in range(n0):
            xi0[e, a] = t0[a]
        for j in range(2):
            zj = z0 if j == 0 else z1
            # q = G0_e[z_j] at t_k (held over the step) drives the Laguerre chain chi[e, j]
            q = D0[e] * zj
            for a in range(n0):
                q += C0[e, a] * xi[e, j, a]
            ch = chi[e, j]
            for i in range(n - 1, -1, -1):   # in place from the bottom row up
                acc = gam[i] * q
                off = n - 1 - i
                for l in range(i + 1):
                    acc += c[off + l] * ch[l]
                ch[i] = acc
            for a in range(n0):
                acc = Gam0[e, a] * zj
                for b in range(n0):
                    acc += Phi0[e, a, b] * xi[e, j, b]
                t0[a] = acc
            for a in range(n0):
                xi[e, j, a] = t0[a]
    # Laguerre states of z_j: x_j <- toeplitz_lower(c) x_j + gam z_j
    for j in range(2):
        zj = z0 if j == 0 else z1
        xj = x[j]
        for i in range(n - 1, -1, -1):
            acc = gam[i] * zj
            off = n - 1 - i
            for l in range(i + 1):
                acc += c[off + l] * xj[l]
            xj[i] = acc
    # n_d of eq. (17) with |z|^2 of the vector error, exact for z held over the step
    ws[ND] = ws[ND_A] * ws[ND] + ws[ND_B] * (z0 * z0 + z1 * z1)

    # next control u_i = -tau0_i sum_j theta_ij^T alpha[z_j] (past z only), saturated per axis
    thx = 0.0
    thy = 0.0
    for i in range(2):
        acc = 0.0
        for j in range(2):
            base = (2 * i + j) * n
            for l in range(n):
                acc += th[base + l] * x[j, l]
                if i == 0:
                    thx += th[base + l] * th[base + l]
                else:
                    thy += th[base + l] * th[base + l]
        ur = -ws[TAU0 + i] * acc
        umax = ws[UMAX + i]
        ws[U_RAW + i] = ur
        ws[U_NEXT + i] = min(max(ur, -umax), umax)

    sig[S_U] = u0
    sig[S_U1] = u1
    sig[S_Z] = z0
    sig[S_Z1] = z1
    sig[S_EPS] = e0 / m2
    sig[S_EPS1] = e1 / m2
    sig[S_M2] = m2
    sig[S_TH] = np.sqrt(thx + thy)
    sig[S_THX] = np.sqrt(thx)
    sig[S_THY] = np.sqrt(thy)
    sig[S_Y] = y0
    sig[S_Y1] = y1
    sig[S_YH] = yh0
    sig[S_YH1] = yh1
    sig[S_PHI] = np.sqrt(n00 + n11)
    sig[S_AD] = 1.0 if adapt else 0.0
