/* mimo_law.c - the coupled 2 x 2 law; see mimo_law.h and controller/mimo.py for the mathematics.
 *
 * Per step t_k with measured y_k = (y_x, y_y) and the u_k of ctrl2_output(t_k):
 *   z = y - G0[u]                                            (eq. (10), a vector)
 *   phi_k block (i, j) = tau0_i alpha[G0_ki[z_j]] (past z), m2 = 1 + n_d          (eq. (17))
 *   e = z - Theta^T phi (a-priori), eps = e / m2                                   (eq. (16b))
 *   least squares (16) with w = h / m2 as two sequential rank-one updates of Theta (exactly the
 *   batch update) with the floor's normalized share of the gain per measurement; Q's update is
 *   the batch one (mode 0: two rank-one terms; mode 1: one per block), left pending and applied
 *   by the next step's one pass over Q; projection (18) per axis; saturation per axis; every
 *   filter advances by its exact ZOH over [t_k, t_k + h).
 *
 * Where the time goes (N = 50, 204 parameters): the passes over Q (20 910 numbers in mode 0,
 * 10 506 in mode 1) and the Laguerre chains (2 of z, and 2 per regressor chain: one chain in
 * mode 1, one per nonzero entry of G0 in mode 0); everything else is O(N).
 */
#include "mimo_law.h"

#include <math.h>
#include <string.h>

#include "law_blocks.h"

#define OFF(a) (iw[I2_OFF + (a)])

EXPORT int64_t ctrl2_layout(int64_t n, int64_t n0, int64_t ne, int64_t nc, int64_t mode, int64_t *iw)
{
    const int64_t npar = 4 * n, m = 2 * n;
    const int64_t qsize = mode == 1 ? 2 * (m * (m + 1) / 2) : npar * (npar + 1) / 2;
    const int64_t sizes[A2_COUNT] = {
        npar, npar, 2 * (n + 4), nc * 2 * (n + 4), nc * 2 * (n + 4), 2 * n + 8, n,   /* th th0 x xs chi c gam */
        nc * n * n0, nc * n, nc * 2 * n0, nc * n0 * n0, nc * n0,                     /* F gc xic Phic Gamc */
        ne * n0, ne * n0 * n0, ne * n0, ne * n0, ne,                                 /* xi0 Phi0 Gam0 C0 D0 */
        qsize, qsize, 2 * npar, 2 * npar, npar, 2 * npar, n0, 2 * n, 2 * npar        /* Q Q0 phi g dth v t0 s gp */
    };
    memset(iw, 0, sizeof(int64_t) * I2_OFF);
    iw[I2_N] = n;
    iw[I2_N0] = n0;
    iw[I2_NE] = ne;
    iw[I2_NC] = nc;
    iw[I2_MODE] = mode;
    int64_t o = C2_N_SCALARS;
    for (int k = 0; k < A2_COUNT; k++) {
        iw[I2_OFF + k] = o;
        o += sizes[k];
    }
    return o;
}

EXPORT void ctrl2_set_c(ctrl2_t *c, const double *col)
{
    const int64_t *iw = c->iw;
    const int64_t n = iw[I2_N];
    double *cp = c->ws + OFF(A2_C);
    memset(cp, 0, (size_t)(2 * n + 8) * sizeof *cp);
    memcpy(cp + n + 3, col, (size_t)n * sizeof *cp);
}

/* Apply the pending update of Q (before anything else reads Q). */
static void flush2(double *ws, const int64_t *iw)
{
    if (!(ws[C2_PENDING] > 0.5)) return;
    const int n = (int)iw[I2_N], npar = 4 * n, m = 2 * n;
    double *Q = ws + OFF(A2_Q);
    const double *gp = ws + OFF(A2_GP);
    if (iw[I2_MODE] == 1) {
        packed_rank1(Q, m, gp, ws[C2_PEND_BETA]);
        packed_rank1(Q + (size_t)m * (m + 1) / 2, m, gp + m, ws[C2_PEND_BETA + 1]);
    } else {
        packed_rank1(Q, npar, gp, ws[C2_PEND_BETA]);
        packed_rank1(Q, npar, gp + npar, ws[C2_PEND_BETA + 1]);
    }
    ws[C2_PENDING] = 0.0;
}

EXPORT void ctrl2_flush(ctrl2_t *c) { flush2(c->ws, c->iw); }

EXPORT void ctrl2_flags(ctrl2_t *c)
{
    double *ws = c->ws;
    ws[C2_ADAPT] = (ws[C2_ACTIVE] > 0.5 && !(ws[C2_FROZEN] > 0.5)) ? 1.0 : 0.0;
}

EXPORT void ctrl2_output(ctrl2_t *c, double t)
{
    double *ws = c->ws;
    if (switch_times(t, ws[C2_H], ws + C2_AUTO_ON, ws[C2_T_ON], ws + C2_ACTIVE, ws + C2_FREEZE_PENDING,
                     ws[C2_T_FREEZE], ws + C2_FROZEN))
        ctrl2_flags(c);
    const int on = ws[C2_ACTIVE] > 0.5;
    ws[C2_U] = on ? ws[C2_U_NEXT] : 0.0;
    ws[C2_U + 1] = on ? ws[C2_U_NEXT + 1] : 0.0;
}

/* mode 1: Q = (V (x) I) blockdiag(Q_0, Q_1) (V (x) I)^T; out = P v = Q v + p_min v (Q flushed). */
static void pmul(double *ws, const int64_t *iw, const double *v, double *out, double *tmp)
{
    const int n = (int)iw[I2_N], npar = 4 * n, m = 2 * n;
    const double *Q = ws + OFF(A2_Q);
    const double pmin = ws[C2_PMIN];
    if (iw[I2_MODE] == 1) {
        const double *V = ws + C2_V;
        double *vt = tmp, *wt = tmp + npar;   /* transformed v, then Q_m vt_m */
        for (int mm = 0; mm < 2; mm++)
            for (int p = 0; p < m; p++) vt[mm * m + p] = V[mm] * v[p] + V[2 + mm] * v[m + p];
        symv((double *)Q, m, vt, wt);
        symv((double *)Q + (size_t)m * (m + 1) / 2, m, vt + m, wt + m);
        for (int i = 0; i < 2; i++)
            for (int p = 0; p < m; p++)
                out[i * m + p] = (V[2 * i] * wt[p] + V[2 * i + 1] * wt[m + p]) + pmin * v[i * m + p];
    } else {
        symv((double *)Q, npar, v, out);
        for (int p = 0; p < npar; p++) out[p] += pmin * v[p];
    }
}

/* lambda_min of the symmetric order-k packed matrix Qp + pmin I (A: k^2, work: 4k doubles). */
static double lambda_min_packed(const double *Qp, int k, double pmin, double *A, double *work)
{
    for (int i = 0, r = 0; i < k; r += ++i) {
        for (int j = 0; j < i; j++) A[(size_t)i * k + j] = A[(size_t)j * k + i] = Qp[r + j];
        A[(size_t)i * k + i] = Qp[r + i] + pmin;
    }
    return lambda_min_sym(A, k, work);
}

EXPORT double ctrl2_lambda_min(ctrl2_t *c)
{
    double *ws = c->ws;
    const int64_t *iw = c->iw;
    flush2(ws, iw);
    const int n = (int)iw[I2_N], npar = 4 * n, m = 2 * n;
    const double *Q = ws + OFF(A2_Q);
    if (iw[I2_MODE] == 1) {
        /* P = (V (x) I) blockdiag(Q_m + p_min I) (V (x) I)^T: the smaller of the blocks' */
        const double l0 = lambda_min_packed(Q, m, ws[C2_PMIN], c->work, c->work + (size_t)m * m);
        const double l1 = lambda_min_packed(Q + (size_t)m * (m + 1) / 2, m, ws[C2_PMIN], c->work,
                                            c->work + (size_t)m * m);
        return fmin(l0, l1);
    }
    return lambda_min_packed(Q, npar, ws[C2_PMIN], c->work, c->work + (size_t)npar * npar);
}

EXPORT void ctrl2_reset(ctrl2_t *c)
{
    double *ws = c->ws;
    const int64_t *iw = c->iw;
    const int64_t n = iw[I2_N], npar = 4 * n, n0 = iw[I2_N0], ne = iw[I2_NE], nc = iw[I2_NC];
    memset(ws + OFF(A2_X), 0, (size_t)(2 * (n + 4)) * sizeof(double));
    memset(ws + OFF(A2_XS), 0, (size_t)(nc * 2 * (n + 4)) * sizeof(double));
    memset(ws + OFF(A2_CHI), 0, (size_t)(nc * 2 * (n + 4)) * sizeof(double));
    memset(ws + OFF(A2_XIC), 0, (size_t)(nc * 2 * n0) * sizeof(double));
    memset(ws + OFF(A2_XI0), 0, (size_t)(ne * n0) * sizeof(double));
    memset(ws + OFF(A2_PHI), 0, (size_t)(2 * npar) * sizeof(double));
    memcpy(ws + OFF(A2_TH), ws + OFF(A2_TH0), (size_t)npar * sizeof(double));
    memcpy(ws + OFF(A2_Q), ws + OFF(A2_Q0), (size_t)(OFF(A2_Q0) - OFF(A2_Q)) * sizeof(double));
    ws[C2_PENDING] = 0.0;
    ws[C2_ND] = 0.0;
    for (int i = 0; i < 2; i++) ws[C2_U + i] = ws[C2_U_NEXT + i] = ws[C2_U_RAW + i] = 0.0;
    ws[C2_K] = 0.0;
    ws[C2_ACTIVE] = 0.0;
    ws[C2_FROZEN] = 0.0;
    ws[C2_AUTO_ON] = 1.0;
    ws[C2_FREEZE_PENDING] = isfinite(ws[C2_T_FREEZE]) ? 1.0 : 0.0;
    ctrl2_flags(c);
    double *sig = c->sig;
    for (int k = 0; k < S2_N; k++) sig[k] = 0.0;
    sig[S2_M2] = 1.0;
    const double *th = ws + OFF(A2_TH);
    const double thx = dot(th, th, 2 * (int)n), thy = dot(th + 2 * n, th + 2 * n, 2 * (int)n);
    sig[S2_TH] = sqrt(thx + thy);
    sig[S2_THX] = sqrt(thx);
    sig[S2_THY] = sqrt(thy);
    sig[S2_LMIN] = ctrl2_lambda_min(c);
}

/* xi <- Phi xi + Gam v for one order-n0 filter (t0: n0 scratch) */
INLINE void zoh_step(int n0, const double *Phi, const double *Gam, double *xi, double v, double *t0)
{
    for (int a = 0; a < n0; a++) {
        double acc = Gam[a] * v;
        for (int b = 0; b < n0; b++) acc += Phi[a * n0 + b] * xi[b];
        t0[a] = acc;
    }
    memcpy(xi, t0, (size_t)n0 * sizeof *xi);
}

/* oa = Q a, ob = Q b for Q symmetric in packed lower storage: one sequential pass over Q for both, with
 * (pend) the pending Q <- (Q - bA gA gA^T) - bB gB gB^T applied to each entry on the way, in the order
 * and rounding of flush2, and the entry then used. */
INLINE void symv2_pending(double *Q, int n, const double *a, const double *b, double *oa, double *ob,
                          const double *gA, double bA, const double *gB, double bB, const int pend)
{
    memset(oa, 0, (size_t)n * sizeof *oa);
    memset(ob, 0, (size_t)n * sizeof *ob);
    double *row = Q;
    for (int i = 0; i < n; i++) {
        const double ai = a[i], bi = b[i];
        const double cA = pend ? bA * gA[i] : 0.0, cB = pend ? bB * gB[i] : 0.0;
        v4 sa0 = {0.0, 0.0, 0.0, 0.0}, sb0 = sa0;
        int j = 0;
        for (; j + 4 <= i; j += 4) {
            v4 q = ld(row + j);
            if (pend) {
                q = (q - ld(gA + j) * cA) - ld(gB + j) * cB;
                st(row + j, q);
            }
            sa0 += q * ld(a + j);
            sb0 += q * ld(b + j);
            st(oa + j, ld(oa + j) + q * ai);
            st(ob + j, ld(ob + j) + q * bi);
        }
        double sa = hsum(sa0), sb = hsum(sb0);
        for (; j <= i; j++) {
            double q = row[j];
            if (pend) {
                q = (q - gA[j] * cA) - gB[j] * cB;
                row[j] = q;
            }
            if (j < i) {
                sa += q * a[j];
                sb += q * b[j];
                oa[j] += q * ai;
                ob[j] += q * bi;
            } else {
                oa[i] += sa + q * ai;
                ob[i] += sb + q * bi;
            }
        }
        row += i + 1;
    }
}

/* The covariance step: g_k = Q phi_k with the last step's update applied on the way (one pass over
 * each stored block), then Theta's two sequential rank-one gains into dth and the batch update of Q
 * left pending.  Returns nothing; dth holds the step of Theta before projection. */
INLINE void covariance_step(double *ws, const int64_t *iw, double e0, double e1, double w, double n00,
                            double n11)
{
    const int n = (int)iw[I2_N], npar = 4 * n, m = 2 * n;
    double *Q = ws + OFF(A2_Q), *gp = ws + OFF(A2_GP);
    const double *phi = ws + OFF(A2_PHI), *p0 = phi, *p1 = phi + npar;
    double *g0 = ws + OFF(A2_G), *g1 = g0 + npar, *dth = ws + OFF(A2_DTH);
    const double pmin = ws[C2_PMIN];
    const int pend = ws[C2_PENDING] > 0.5;
    const int mode1 = iw[I2_MODE] == 1;
    double *h = ws + OFF(A2_V);   /* mode 1: h_m = Q_m s (2 m values); v is free until projection */
    if (mode1) {
        const double *s = ws + OFF(A2_S);
        const size_t qb = (size_t)m * (m + 1) / 2;
        for (int b = 0; b < 2; b++) {
            if (pend)
                symv_pending(Q + b * qb, m, s, h + b * m, gp + b * m, ws[C2_PEND_BETA + b]);
            else
                symv(Q + b * qb, m, s, h + b * m);
        }
        /* g_k = (V (x) I)(c_k (x) h): block i = sum_m V_im c_km h_m */
        const double *V = ws + C2_V, *cv = ws + C2_CV;
        for (int k = 0; k < 2; k++) {
            double *gk = k == 0 ? g0 : g1;
            for (int i = 0; i < 2; i++) {
                const double f0 = V[2 * i] * cv[2 * k], f1 = V[2 * i + 1] * cv[2 * k + 1];
                for (int p = 0; p < m; p++) gk[i * m + p] = f0 * h[p] + f1 * h[m + p];
            }
        }
    } else {
        /* one pass over Q for both products, the last step's two rank-one terms applied on the way */
        symv2_pending(Q, npar, p0, p1, g0, g1, gp, ws[C2_PEND_BETA], gp + npar, ws[C2_PEND_BETA + 1], pend);
    }
    ws[C2_PENDING] = 0.0;
    const double a00 = dot(p0, g0, npar), a01 = dot(p1, g0, npar);
    /* measurement 0 (Sherman-Morrison), with the floor's normalized share of the gain */
    const double b0 = w / (1.0 + w * a00);
    const double k0 = w * pmin / (1.0 + w * pmin * n00);
    for (int p = 0; p < npar; p++) dth[p] = (b0 * g0[p] + k0 * p0[p]) * e0;
    /* measurement 1 sees Q1 = Q - b0 g0 g0^T and the error after the first update */
    const double e1p = e1 - dot(p1, dth, npar);
    for (int p = 0; p < npar; p++) g1[p] -= b0 * a01 * g0[p];
    const double a11 = dot(p1, g1, npar);
    const double b1 = w / (1.0 + w * a11);
    const double k1 = w * pmin / (1.0 + w * pmin * n11);
    for (int p = 0; p < npar; p++) dth[p] += (b1 * g1[p] + k1 * p1[p]) * e1p;
    /* Q's batch update, pending */
    if (mode1) {
        /* block m: (Q_m^-1 + w mu_m s s^T)^-1 = Q_m - beta_m h_m h_m^T */
        const double *s = ws + OFF(A2_S);
        for (int b = 0; b < 2; b++) {
            const double wm = w * ws[C2_MU + b];
            ws[C2_PEND_BETA + b] = wm / (1.0 + wm * dot(s, h + b * m, m));
        }
        memcpy(gp, h, (size_t)(2 * m) * sizeof *gp);
    } else {
        ws[C2_PEND_BETA] = b0;
        ws[C2_PEND_BETA + 1] = b1;
        memcpy(gp, g0, (size_t)npar * sizeof *gp);
        memcpy(gp + npar, g1, (size_t)npar * sizeof *gp);
    }
    ws[C2_PENDING] = 1.0;
}

/* Projection of (18) per axis, S = {|theta_i| <= theta_max}: on the boundary with an outward step
 * the P-metric normal components are removed (jointly when both axes are active). */
INLINE void project(double *ws, const int64_t *iw)
{
    const int n = (int)iw[I2_N], npar = 4 * n, nb = 2 * n;
    const double thmax = ws[C2_THMAX];
    double *th = ws + OFF(A2_TH), *dth = ws + OFF(A2_DTH);
    const double s0 = dot(th, th, nb), s1 = dot(th + nb, th + nb, nb);
    const double r0 = dot(th, dth, nb), r1 = dot(th + nb, dth + nb, nb);
    const double lim = thmax * thmax * (1.0 - 1e-9);
    const int out0 = s0 >= lim && r0 > 0.0, out1 = s1 >= lim && r1 > 0.0;
    if (!(out0 || out1)) return;
    flush2(ws, iw);
    /* v_i = P theta^(i), theta^(i) = theta on block i only */
    double *g = ws + OFF(A2_G), *v = ws + OFF(A2_V), *tmp = ws + OFF(A2_PHI);   /* phi is no longer needed */
    double *t0 = g, *t1 = g + npar;
    for (int p = 0; p < npar; p++) {
        t0[p] = p < nb ? th[p] : 0.0;
        t1[p] = p >= nb ? th[p] : 0.0;
    }
    pmul(ws, iw, t0, v, tmp);
    pmul(ws, iw, t1, v + npar, tmp);
    const double S00 = dot(t0, v, npar), S01 = dot(t0, v + npar, npar), S11 = dot(t1, v + npar, npar);
    double f0 = 0.0, f1 = 0.0;
    if (out0 && out1) {
        const double det = S00 * S11 - S01 * S01;
        if (det > 0.0) {
            f0 = (S11 * r0 - S01 * r1) / det;
            f1 = (S00 * r1 - S01 * r0) / det;
        }
    } else if (out0 && S00 > 0.0) {
        f0 = r0 / S00;
    } else if (out1 && S11 > 0.0) {
        f1 = r1 / S11;
    }
    for (int p = 0; p < npar; p++) dth[p] -= f0 * v[p] + f1 * v[npar + p];
}

EXPORT HOT void ctrl2_update(ctrl2_t *c, double y0, double y1)
{
    double *ws = c->ws;
    const int64_t *iw = c->iw;
    double *sig = c->sig;
    const int n = (int)iw[I2_N], n0 = (int)iw[I2_N0], ne = (int)iw[I2_NE], nc = (int)iw[I2_NC];
    const int npar = 4 * n, nb = 2 * n, np4 = n + 4;
    double *th = ws + OFF(A2_TH), *x = ws + OFF(A2_X), *xs = ws + OFF(A2_XS), *chi = ws + OFF(A2_CHI);
    const double *cp = ws + OFF(A2_C), *gam = ws + OFF(A2_GAM), *F = ws + OFF(A2_F), *gc = ws + OFF(A2_GC);
    double *xic = ws + OFF(A2_XIC), *xi0 = ws + OFF(A2_XI0), *t0 = ws + OFF(A2_T0);
    const double *Phic = ws + OFF(A2_PHIC), *Gamc = ws + OFF(A2_GAMC);
    const double *Phi0 = ws + OFF(A2_PHI0), *Gam0 = ws + OFF(A2_GAM0), *C0 = ws + OFF(A2_C0);
    const double *D0 = ws + OFF(A2_D0);
    double *phi = ws + OFF(A2_PHI), *dth = ws + OFF(A2_DTH);

    const double u[2] = {ws[C2_U], ws[C2_U + 1]};
    for (int i = 0; i < 2; i++)
        sig[S2_SAT + i] = (u[i] != 0.0 && fabs(ws[C2_U_RAW + i]) > ws[C2_UMAX + i]) ? 1.0 : 0.0;
    /* z = y - G0[u], eq. (10), as a vector */
    double yh[2] = {0.0, 0.0};
    for (int e = 0; e < ne; e++) {
        double acc = D0[e] * u[iw[I2_EI + e]];
        for (int a = 0; a < n0; a++) acc += C0[e * n0 + a] * xi0[e * n0 + a];
        yh[iw[I2_EK + e]] += acc;
    }
    const double z[2] = {y0 - yh[0], y1 - yh[1]};
    const double m2 = 1.0 + ws[C2_ND];
    /* regressors phi_k, block (i, j) = coef_ki chi[chain(k, i), j]; zero where G0[k, i] = 0 */
    for (int k = 0; k < 2; k++)
        for (int i = 0; i < 2; i++) {
            const int ch = (int)iw[I2_CH + 2 * k + i];
            const double f = ws[C2_COEF + 2 * k + i];
            for (int j = 0; j < 2; j++) {
                double *dst = phi + k * npar + (2 * i + j) * n;
                if (ch < 0) {
                    memset(dst, 0, (size_t)n * sizeof *dst);
                } else {
                    const double *src = chi + (size_t)(ch * 2 + j) * np4;
                    for (int l = 0; l < n; l++) dst[l] = f * src[l];
                }
            }
        }
    const double *p0 = phi, *p1 = phi + npar;
    const double pred0 = dot(th, p0, npar), pred1 = dot(th, p1, npar);
    const double n00 = dot(p0, p0, npar), n11 = dot(p1, p1, npar);
    const double e0 = z[0] - pred0, e1 = z[1] - pred1;

    const int adapt = ws[C2_ADAPT] > 0.5;
    const double thmax = ws[C2_THMAX];
    if (adapt) {
        if (iw[I2_MODE] == 1) {   /* s = [alpha[g[z_0]]; alpha[g[z_1]]], contiguous */
            double *s = ws + OFF(A2_S);
            memcpy(s, chi, (size_t)n * sizeof *s);
            memcpy(s + n, chi + np4, (size_t)n * sizeof *s);
        }
        covariance_step(ws, iw, e0, e1, ws[C2_H] / m2, n00, n11);
        if (thmax < INFINITY) project(ws, iw);
        for (int p = 0; p < npar; p++) th[p] += dth[p];
        if (thmax < INFINITY) {
            /* a discrete step leaves a ball by O(step^2) (or jumps out): back onto it, per axis */
            for (int i = 0; i < 2; i++) {
                double *ti = th + i * nb;
                const double s = dot(ti, ti, nb);
                if (s > thmax * thmax) {
                    const double f = thmax / sqrt(s);
                    for (int p = 0; p < nb; p++) ti[p] *= f;
                }
            }
        }
    }

    /* --- advance the filters over [t_k, t_k + h) (exact ZOH) --- */
    for (int e = 0; e < ne; e++)   /* G0_e driven by u_i, for z */
        zoh_step(n0, Phi0 + (size_t)e * n0 * n0, Gam0 + e * n0, xi0 + e * n0, u[iw[I2_EI + e]], t0);
    for (int ch = 0; ch < nc; ch++)
        for (int j = 0; j < 2; j++) {
            /* x_j <- T x_j + gam z_j (chain 0 carries the real x; the others a scratch copy), and
             * chi <- T chi + gam G0_ch,zoh[z_j], the samples of G0_ch[z_j] held over the step */
            double *xj = ch == 0 ? x + j * np4 : xs + (size_t)(ch * 2 + j) * np4;
            double *xij = xic + (size_t)(ch * 2 + j) * n0;
            laguerre(n, n0, cp, xj, chi + (size_t)(ch * 2 + j) * np4, gam, gc + (size_t)ch * n,
                     F + (size_t)ch * n * n0, xij, z[j]);
            zoh_step(n0, Phic + (size_t)ch * n0 * n0, Gamc + ch * n0, xij, z[j], t0);
        }
    /* n_d of eq. (17) with |z|^2 of the vector error, exact for z held over the step */
    ws[C2_ND] = ws[C2_ND_A] * ws[C2_ND] + ws[C2_ND_B] * (z[0] * z[0] + z[1] * z[1]);

    /* next control u_i = -tau0_i sum_j theta_ij^T alpha[z_j] (past z only), saturated per axis */
    for (int i = 0; i < 2; i++) {
        const double acc = dot(th + (2 * i) * n, x, n) + dot(th + (2 * i + 1) * n, x + np4, n);
        const double ur = -ws[C2_TAU0 + i] * acc;
        const double umax = ws[C2_UMAX + i];
        ws[C2_U_RAW + i] = ur;
        ws[C2_U_NEXT + i] = ur > umax ? umax : (ur < -umax ? -umax : ur);   /* NaN stays NaN */
    }
    const double thx = dot(th, th, nb), thy = dot(th + nb, th + nb, nb);

    sig[S2_U] = u[0];
    sig[S2_U1] = u[1];
    sig[S2_Z] = z[0];
    sig[S2_Z1] = z[1];
    sig[S2_EPS] = e0 / m2;
    sig[S2_EPS1] = e1 / m2;
    sig[S2_M2] = m2;
    sig[S2_TH] = sqrt(thx + thy);
    sig[S2_THX] = sqrt(thx);
    sig[S2_THY] = sqrt(thy);
    sig[S2_Y] = y0;
    sig[S2_Y1] = y1;
    sig[S2_YH] = yh[0];
    sig[S2_YH1] = yh[1];
    sig[S2_PHI] = sqrt(n00 + n11);
    sig[S2_AD] = adapt ? 1.0 : 0.0;

    /* covariance monitoring: exact lambda_min(P) every monitor_every steps */
    ws[C2_K] += 1.0;
    if (ws[C2_MONITOR_EVERY] > 0.5 && fmod(ws[C2_K], ws[C2_MONITOR_EVERY]) == 0.0)
        sig[S2_LMIN] = ctrl2_lambda_min(c);
}

EXPORT void ctrl2_output_p(ctrl2_t *c) { ctrl2_output(c, c->io[0]); }
EXPORT void ctrl2_update_p(ctrl2_t *c) { ctrl2_update(c, c->io[1], c->io[2]); }

EXPORT void ctrl2_block_out(void *handle, double t, double *y)
{
    ctrl2_t *c = handle;
    ctrl2_output(c, t);
    y[0] = c->ws[C2_U];
    y[1] = c->ws[C2_U + 1];
}

EXPORT void ctrl2_block_upd(void *handle, const double *u)
{
    ctrl2_update(handle, u[0], u[1]);
}
