/* adaptive_law.c - the discrete-time law of eqs. (15)-(18); see adaptive_law.h and
 * controller/adaptive.py for the mathematics.
 *
 * Per step t_k with measured y_k and the u_k of ctrl_output(t_k):
 *   z_k = y_k - G0[u](t_k)                               (eq. (10))
 *   phi_k = tau0 G0 alpha [z](t_k)  (past z only),  m2_k = 1 + n_d   (eq. (17))
 *   eps_k = (z_k - theta^T phi_k) / m2_k                 (eq. (15))
 *   least squares (16) in the exact recursive (Sherman-Morrison) form on Q, P = Q + p_min I
 *   optional sigma-modification, projection onto |theta| <= theta_max (18)
 *   every filter advances by its exact ZOH over [t_k, t_k + h).
 *
 * Speed: the three O(n^2) passes (Q phi, the rank-1 update of Q, the two Toeplitz filter
 * products) and every O(n) reduction run on 4-wide double vectors (GCC vector extensions,
 * two accumulators per reduction), with the summation order written out, so they vectorize
 * without -ffast-math and round identically on every x86-64/ARM level.  Q is the packed lower
 * triangle, row by row: each pass reads it once, sequentially.
 */
#include "adaptive_law.h"

#include <math.h>
#include <string.h>

#include "law_blocks.h"

/* Apply a pending rank-1 update of Q (before anything reads Q). */
static void flush(double *ws, const int64_t *iw)
{
    if (!(ws[CL_PENDING] > 0.5)) return;
    packed_rank1(ws + iw[CI_Q], (int)iw[CI_N], ws + iw[CI_GP], ws[CL_PEND_BETA]);
    ws[CL_PENDING] = 0.0;
}

EXPORT void ctrl_flush(ctrl_t *c) { flush(c->ws, c->iw); }

EXPORT void ctrl_set_c(ctrl_t *c, const double *col)
{
    const int64_t n = c->iw[CI_N];
    double *cp = c->ws + c->iw[CI_C];
    memset(cp, 0, (size_t)(2 * n + 8) * sizeof *cp);
    memcpy(cp + n + 3, col, (size_t)n * sizeof *cp);
}

EXPORT int64_t ctrl_layout(int64_t n, int64_t n0, int64_t *iw)
{
    const int64_t sizes[CI_COUNT - 2] = {
        n, n + 4, n + 4, n0, n0, 2 * n + 8, n,   /* theta x chi xi0 xi c gam (x, chi, c zero-padded) */
        n * n0, n, n0 * n0, n0, n0,              /* F gc Phi0 Gam0 C0 */
        n * (n + 1) / 2, n, n, n0,               /* Q g t t0 */
        n, n * (n + 1) / 2, n                    /* theta0 Q0 gp */
    };
    int64_t o = CL_N_SCALARS;
    iw[CI_N] = n;
    iw[CI_N0] = n0;
    for (int k = 0; k < CI_COUNT - 2; k++) {
        iw[k + 2] = o;
        o += sizes[k];
    }
    return o;
}

EXPORT void ctrl_flags(ctrl_t *c)
{
    double *ws = c->ws;
    ws[CL_ADAPT] = (ws[CL_ADAPTS] > 0.5 && ws[CL_ACTIVE] > 0.5 && !(ws[CL_FROZEN] > 0.5)) ? 1.0 : 0.0;
}

EXPORT double ctrl_output(ctrl_t *c, double t)
{
    double *ws = c->ws;
    if (switch_times(t, ws[CL_H], ws + CL_AUTO_ON, ws[CL_T_ON], ws + CL_ACTIVE, ws + CL_FREEZE_PENDING,
                     ws[CL_T_FREEZE], ws + CL_FROZEN))
        ctrl_flags(c);
    const double u = ws[CL_ACTIVE] > 0.5 ? ws[CL_U_NEXT] : 0.0;
    ws[CL_U] = u;
    return u;
}

EXPORT double ctrl_lambda_min(ctrl_t *c)
{
    const int64_t *iw = c->iw;
    flush(c->ws, iw);
    const int n = (int)iw[CI_N];
    const double *Q = c->ws + iw[CI_Q];
    const double pmin = c->ws[CL_PMIN];
    double *A = c->work;
    for (int i = 0, r = 0; i < n; r += ++i) {
        for (int j = 0; j < i; j++) A[(size_t)i * n + j] = A[(size_t)j * n + i] = Q[r + j];
        A[(size_t)i * n + i] = Q[r + i] + pmin;
    }
    return lambda_min_sym(A, n, c->work + (size_t)n * n);
}

EXPORT void ctrl_reset(ctrl_t *c)
{
    double *ws = c->ws;
    const int64_t *iw = c->iw;
    const int64_t n = iw[CI_N], n0 = iw[CI_N0];
    memset(ws + iw[CI_X], 0, (size_t)(n + 4) * sizeof(double));
    memset(ws + iw[CI_CHI], 0, (size_t)(n + 4) * sizeof(double));
    ws[CL_PENDING] = 0.0;
    memset(ws + iw[CI_XI0], 0, (size_t)n0 * sizeof(double));
    memset(ws + iw[CI_XI], 0, (size_t)n0 * sizeof(double));
    memset(ws + iw[CI_G], 0, (size_t)n * sizeof(double));
    memset(ws + iw[CI_T], 0, (size_t)n * sizeof(double));
    memset(ws + iw[CI_T0], 0, (size_t)n0 * sizeof(double));
    memcpy(ws + iw[CI_TH], ws + iw[CI_TH0], (size_t)n * sizeof(double));
    const int adapts = ws[CL_ADAPTS] > 0.5;
    if (adapts) memcpy(ws + iw[CI_Q], ws + iw[CI_Q0], (size_t)(n * (n + 1) / 2) * sizeof(double));
    ws[CL_U] = ws[CL_U_NEXT] = ws[CL_U_RAW] = ws[CL_ND] = 0.0;
    ws[CL_K] = 0.0;
    ws[CL_RESETS] = 0.0;
    ws[CL_ACTIVE] = 0.0;
    ws[CL_FROZEN] = 0.0;
    ws[CL_AUTO_ON] = 1.0;
    ws[CL_FREEZE_PENDING] = (adapts && isfinite(ws[CL_T_FREEZE])) ? 1.0 : 0.0;
    ctrl_flags(c);
    double *sig = c->sig;
    for (int k = 0; k < CS_N; k++) sig[k] = 0.0;
    sig[CS_M2] = 1.0;
    const double *th0 = ws + iw[CI_TH0];
    sig[CS_TH] = sqrt(dot(th0, th0, (int)n));
    sig[CS_LMIN] = adapts ? ctrl_lambda_min(c) : NAN;
}

/* One step of eq. (16)-(18) on theta and Q (only while adapting); returns |theta|^2. */
INLINE double adapt_step(double *ws, const int64_t *iw, int n, double *g, double *tv, double e, double m2,
                         double phin2)
{
    double *th = ws + iw[CI_TH];
    double *Q = ws + iw[CI_Q];
    const double thmax = ws[CL_THMAX];
    const double w = ws[CL_H] / m2;
    const double pmin = ws[CL_PMIN];
    double *gp = ws + iw[CI_GP];
    /* g = Q phi, a = phi^T Q phi (applying the previous step's update of Q on the way) */
    if (ws[CL_PENDING] > 0.5)
        symv_pending(Q, n, tv, g, gp, ws[CL_PEND_BETA]);
    else
        symv(Q, n, tv, g);
    const double a = dot(g, tv, n);
    const double beta = w / (1.0 + w * a);
    /* Sherman-Morrison form of Q^-1 <- Q^-1 + w phi phi^T on the packed lower triangle,
     * Q <- Q - beta g g^T (symmetric by construction): left pending, applied by the next pass
     * over Q (or by flush() before anything else reads Q) */
    memcpy(gp, g, (size_t)n * sizeof *gp);
    ws[CL_PEND_BETA] = beta;
    ws[CL_PENDING] = 1.0;
    /* gain w Q+ phi = beta g, plus the floor's normalized share */
    const double kp = w * pmin / (1.0 + w * pmin * phin2);
    for (int i = 0; i < n; i++) g[i] = (beta * g[i] + kp * tv[i]) * e;
    const double sigma = ws[CL_SIGMA];
    /* trial step and whether it leaves the ball of (18) */
    double tn2 = sumsq_of_sum(th, g, n);
    double ndot = dot(th, g, n);
    if (sigma > 0.0 || tn2 > thmax * thmax) {
        /* tv = P theta = Q theta + p_min theta (phi no longer needed) */
        flush(ws, iw);
        symv(Q, n, th, tv);
        for (int i = 0; i < n; i++) tv[i] += pmin * th[i];
        const double thn2 = dot(th, th, n);
        if (sigma > 0.0) {
            const double hs = ws[CL_H] * sigma;
            for (int i = 0; i < n; i++) g[i] -= hs * tv[i];
            ndot = dot(th, g, n);
        }
        if (thn2 >= thmax * thmax * (1.0 - 1e-9) && ndot > 0.0) {
            /* on the boundary with an outward step: remove the P-metric normal component,
             * grad g = 2 theta (eq. (18)) */
            const double tpt = dot(th, tv, n);
            if (tpt > 0.0) {
                const double f = ndot / tpt;
                for (int i = 0; i < n; i++) g[i] -= f * tv[i];
            }
        }
    }
    for (int i = 0; i < n; i++) th[i] += g[i];
    double thn2 = dot(th, th, n);
    if (thn2 > thmax * thmax) {
        /* a discrete step leaves the ball by O(step^2) (or jumps out): back onto it */
        const double f = thmax / sqrt(thn2);
        for (int i = 0; i < n; i++) th[i] *= f;
        thn2 = thmax * thmax;
    }
    return thn2;
}

EXPORT HOT void ctrl_update(ctrl_t *c, double y)
{
    double *ws = c->ws;
    const int64_t *iw = c->iw;
    double *sig = c->sig;
    const int n = (int)iw[CI_N], n0 = (int)iw[CI_N0];
    double *th = ws + iw[CI_TH], *x = ws + iw[CI_X], *chi = ws + iw[CI_CHI];
    double *xi0 = ws + iw[CI_XI0], *xi = ws + iw[CI_XI];
    const double *cr = ws + iw[CI_C];   /* first column of exp(A_L h), zero-padded (ctrl_set_c) */
    const double *gam = ws + iw[CI_GAM], *F = ws + iw[CI_F], *gc = ws + iw[CI_GC];
    const double *Phi0 = ws + iw[CI_PHI0], *Gam0 = ws + iw[CI_GAM0], *C0 = ws + iw[CI_C0];
    double *g = ws + iw[CI_G], *tv = ws + iw[CI_T], *t0 = ws + iw[CI_T0];

    const double u = ws[CL_U];
    const double tau0 = ws[CL_TAU0];
    sig[CS_SAT] = (u != 0.0 && fabs(ws[CL_U_RAW]) > ws[CL_UMAX]) ? 1.0 : 0.0;
    /* z = y - G0[u], eq. (10) */
    double yh = ws[CL_D0] * u;
    for (int i = 0; i < n0; i++) yh += C0[i] * xi0[i];
    const double z = y - yh;
    const double m2 = 1.0 + ws[CL_ND];
    /* prediction theta^T phi with phi = tau0 chi (tv holds phi) */
    for (int i = 0; i < n; i++) tv[i] = tau0 * chi[i];
    const double pred = dot(th, tv, n);
    const double phin2 = dot(tv, tv, n);
    const double e = z - pred;

    const int adapt = ws[CL_ADAPT] > 0.5;
    const double thn2 = adapt ? adapt_step(ws, iw, n, g, tv, e, m2, phin2) : dot(th, th, n);

    /* --- advance the filters over [t_k, t_k + h) (exact ZOH) --- */
    /* G0 driven by u: xi0 <- Phi0 xi0 + Gam0 u */
    for (int i = 0; i < n0; i++) {
        double acc = Gam0[i] * u;
        for (int j = 0; j < n0; j++) acc += Phi0[i * n0 + j] * xi0[j];
        t0[i] = acc;
    }
    memcpy(xi0, t0, (size_t)n0 * sizeof(double));
    /* Laguerre states of z (x) and of the G0 path (chi):
     * x <- toeplitz_lower(c) x + gam z, chi <- toeplitz_lower(c) chi + F xi + gc z,
     * in place from the bottom row up (row i reads only entries j <= i) */
    laguerre(n, n0, cr, x, chi, gam, gc, F, xi, z);
    for (int i = 0; i < n0; i++) {
        double acc = Gam0[i] * z;
        for (int j = 0; j < n0; j++) acc += Phi0[i * n0 + j] * xi[j];
        t0[i] = acc;
    }
    memcpy(xi, t0, (size_t)n0 * sizeof(double));
    /* n_d of eq. (17), exact for z held over the step */
    ws[CL_ND] = ws[CL_ND_A] * ws[CL_ND] + ws[CL_ND_B] * z * z;

    /* next control u = -tau0 theta^T alpha[z] (depends on past z only), saturated */
    const double ur = -tau0 * dot(th, x, n);
    const double umax = ws[CL_UMAX];
    ws[CL_U_RAW] = ur;
    ws[CL_U_NEXT] = ur > umax ? umax : (ur < -umax ? -umax : ur);   /* NaN stays NaN */

    sig[CS_U] = u;
    sig[CS_Z] = z;
    sig[CS_EPS] = e / m2;
    sig[CS_M2] = m2;
    sig[CS_TH] = sqrt(thn2);
    sig[CS_Y] = y;
    sig[CS_YH] = yh;
    sig[CS_PHI] = sqrt(phin2);
    sig[CS_AD] = adapt ? 1.0 : 0.0;

    /* covariance monitoring: exact lambda_min(P) every monitor_every steps, resetting below a floor */
    ws[CL_K] += 1.0;
    if (ws[CL_ADAPTS] > 0.5 && ws[CL_MONITOR_EVERY] > 0.5 && fmod(ws[CL_K], ws[CL_MONITOR_EVERY]) == 0.0) {
        double lmin = ctrl_lambda_min(c);
        if (lmin < ws[CL_RESET_BELOW]) {
            memcpy(ws + iw[CI_Q], ws + iw[CI_Q0], (size_t)(n * (n + 1) / 2) * sizeof(double));
            ws[CL_RESETS] += 1.0;
            lmin = ctrl_lambda_min(c);
        }
        sig[CS_LMIN] = lmin;
    }
}

EXPORT double ctrl_output_p(ctrl_t *c) { return ctrl_output(c, c->io[0]); }
EXPORT void ctrl_update_p(ctrl_t *c) { ctrl_update(c, c->io[1]); }
