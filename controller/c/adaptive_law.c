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

#define EXPORT __attribute__((visibility("default")))
#define INLINE static inline __attribute__((always_inline))

/* The hot entry point is compiled twice on x86-64 (AVX2 and baseline), chosen at load time: same
 * results (no FMA either way, the vector code fixes every summation order), twice the speed. */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(ADAPTIVE_LAW_NO_CLONES)
#define HOT __attribute__((target_clones("avx2", "default")))
#else
#define HOT
#endif

typedef double v4 __attribute__((vector_size(32), aligned(8), may_alias));

/* macros, not functions: a vector-valued function would change the ABI on pre-AVX builds */
#define ld(p) (*(const v4 *)(p))
#define st(p, v) (*(v4 *)(p) = (v))
#define hsum(a) (((a)[0] + (a)[1]) + ((a)[2] + (a)[3]))

/* sum_j a[j] b[j], fixed order: two 4-lane accumulators, then the tail */
INLINE double dot(const double *a, const double *b, int n)
{
    v4 s0 = {0.0, 0.0, 0.0, 0.0}, s1 = s0;
    int j = 0;
    for (; j + 8 <= n; j += 8) {
        s0 += ld(a + j) * ld(b + j);
        s1 += ld(a + j + 4) * ld(b + j + 4);
    }
    if (j + 4 <= n) {
        s0 += ld(a + j) * ld(b + j);
        j += 4;
    }
    double s = hsum(s0 + s1);
    for (; j < n; j++) s += a[j] * b[j];
    return s;
}

/* sum_j (a[j] + b[j])^2, in the order of dot() */
INLINE double sumsq_of_sum(const double *a, const double *b, int n)
{
    v4 s0 = {0.0, 0.0, 0.0, 0.0}, s1 = s0;
    int j = 0;
    for (; j + 8 <= n; j += 8) {
        const v4 v0 = ld(a + j) + ld(b + j), v1 = ld(a + j + 4) + ld(b + j + 4);
        s0 += v0 * v0;
        s1 += v1 * v1;
    }
    if (j + 4 <= n) {
        const v4 v0 = ld(a + j) + ld(b + j);
        s0 += v0 * v0;
        j += 4;
    }
    double s = hsum(s0 + s1);
    for (; j < n; j++) {
        const double v = a[j] + b[j];
        s += v * v;
    }
    return s;
}

/* out = Q v for Q symmetric in packed lower storage (row i holds Q[i][0..i]), one sequential pass
 * over Q; with pend, the pending rank-1 update Q <- Q - beta gp gp^T is applied to each entry on the
 * way (exactly as the eager update would compute it) and the entry then used.
 *
 * Four rows at a time: their dot products with v run in four independent vector chains, and
 * out[j] (j below the block) receives the four rows' contributions in ascending row order, the
 * order of a row-by-row loop, with one load and store of out per four rows. */
static inline __attribute__((always_inline)) void symv_impl(double *Q, int n, const double *v, double *out,
                                                            const double *gp, double beta, const int pend)
{
#define UPD(q, bg, j) (pend ? (q) - gp[j] * (bg) : (q))
    memset(out, 0, (size_t)n * sizeof *out);
    int i = 0;
    for (; i + 4 <= n; i += 4) {
        double *r0 = Q + (size_t)i * (i + 1) / 2, *r1 = r0 + i + 1, *r2 = r1 + i + 2, *r3 = r2 + i + 3;
        const double v0 = v[i], v1 = v[i + 1], v2 = v[i + 2], v3 = v[i + 3];
        const double b0 = pend ? beta * gp[i] : 0.0, b1 = pend ? beta * gp[i + 1] : 0.0;
        const double b2 = pend ? beta * gp[i + 2] : 0.0, b3 = pend ? beta * gp[i + 3] : 0.0;
        v4 s0 = {0.0, 0.0, 0.0, 0.0}, s1 = s0, s2 = s0, s3 = s0;
        int j = 0;
        for (; j + 4 <= i; j += 4) {
            v4 q0 = ld(r0 + j), q1 = ld(r1 + j), q2 = ld(r2 + j), q3 = ld(r3 + j);
            if (pend) {
                const v4 g = ld(gp + j);
                q0 -= g * b0;
                q1 -= g * b1;
                q2 -= g * b2;
                q3 -= g * b3;
                st(r0 + j, q0);
                st(r1 + j, q1);
                st(r2 + j, q2);
                st(r3 + j, q3);
            }
            const v4 vj = ld(v + j);
            s0 += q0 * vj;
            s1 += q1 * vj;
            s2 += q2 * vj;
            s3 += q3 * vj;
            st(out + j, (((ld(out + j) + q0 * v0) + q1 * v1) + q2 * v2) + q3 * v3);
        }
        /* the 4 x 4 diagonal block and what is left of the rows, entry by entry */
        double a0 = hsum(s0), a1 = hsum(s1), a2 = hsum(s2), a3 = hsum(s3);
        double *rows[4] = {r0, r1, r2, r3};
        double acc[4] = {a0, a1, a2, a3};
        const double vr[4] = {v0, v1, v2, v3}, br[4] = {b0, b1, b2, b3};
        for (int k = j; k < i + 4; k++) {
            /* column k: rows i..i+3 that reach it */
            for (int r = 0; r < 4; r++) {
                const int row = i + r;
                if (k > row) continue;
                double q = UPD(rows[r][k], br[r], k);
                if (pend) rows[r][k] = q;
                if (k < row) {
                    acc[r] += q * v[k];
                    out[k] += q * vr[r];
                } else {
                    out[row] += acc[r] + q * vr[r];
                }
            }
        }
    }
    for (; i < n; i++) {   /* the last n mod 4 rows, one by one */
        double *row = Q + (size_t)i * (i + 1) / 2;
        const double vi = v[i];
        const double bgi = pend ? beta * gp[i] : 0.0;
        double acc = 0.0;
        for (int j = 0; j < i; j++) {
            const double q = UPD(row[j], bgi, j);
            if (pend) row[j] = q;
            acc += q * v[j];
            out[j] += q * vi;
        }
        const double q = UPD(row[i], bgi, i);
        if (pend) row[i] = q;
        out[i] += acc + q * vi;
    }
#undef UPD
}

INLINE void symv(double *Q, int n, const double *v, double *out) { symv_impl(Q, n, v, out, NULL, 0.0, 0); }

INLINE void symv_pending(double *Q, int n, const double *v, double *out, const double *gp, double beta)
{
    symv_impl(Q, n, v, out, gp, beta, 1);
}

/* Apply a pending rank-1 update of Q (before anything reads Q). */
static void flush(double *ws, const int64_t *iw)
{
    if (!(ws[CL_PENDING] > 0.5)) return;
    const int n = (int)iw[CI_N];
    double *row = ws + iw[CI_Q];
    const double *gp = ws + iw[CI_GP];
    const double beta = ws[CL_PEND_BETA];
    for (int i = 0; i < n; i++) {
        const double bgi = beta * gp[i];
        int j = 0;
        for (; j + 4 <= i + 1; j += 4) st(row + j, ld(row + j) - ld(gp + j) * bgi);
        for (; j <= i; j++) row[j] -= bgi * gp[j];
        row += i + 1;
    }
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
    const double tol = 1e-9 * ws[CL_H];
    int changed = 0;
    if (ws[CL_FREEZE_PENDING] > 0.5 && t >= ws[CL_T_FREEZE] - tol) {
        ws[CL_FREEZE_PENDING] = 0.0;
        ws[CL_FROZEN] = 1.0;
        changed = 1;
    }
    if (ws[CL_AUTO_ON] > 0.5 && t >= ws[CL_T_ON] - tol) {
        ws[CL_ACTIVE] = 1.0;
        ws[CL_AUTO_ON] = 0.0;
        changed = 1;
    }
    if (changed) ctrl_flags(c);
    const double u = ws[CL_ACTIVE] > 0.5 ? ws[CL_U_NEXT] : 0.0;
    ws[CL_U] = u;
    return u;
}

/* lambda_min of the symmetric n x n matrix A (row-major, overwritten): Householder reduction to
 * tridiagonal form, then bisection on the Sturm count.  work: 4 n doubles.  Deterministic and
 * free of threaded BLAS (a shared machine makes that slow). */
HOT static double lambda_min_sym(double *A, int n, double *work)
{
    double *d = work, *e = work + n, *v = work + 2 * n, *p = work + 3 * n;
#define AT(i, j) A[(size_t)(i) * n + (j)]
    for (int k = 0; k < n - 2; k++) {
        const int m = n - k - 1;
        double s = 0.0;
        for (int i = 0; i < m; i++) s += AT(k + 1 + i, k) * AT(k + 1 + i, k);
        const double xnorm = sqrt(s);
        d[k] = AT(k, k);
        if (xnorm == 0.0) {
            e[k] = 0.0;
            continue;
        }
        const double alpha = AT(k + 1, k) >= 0 ? -xnorm : xnorm;
        for (int i = 0; i < m; i++) v[i] = AT(k + 1 + i, k);
        v[0] -= alpha;
        double vn = 0.0;
        for (int i = 0; i < m; i++) vn += v[i] * v[i];
        vn = sqrt(vn);
        e[k] = alpha;
        if (vn == 0.0) continue;
        for (int i = 0; i < m; i++) v[i] /= vn;
        /* p = K v, Kv = v^T K v, then K <- K - 2 (v p^T + p v^T): rows are contiguous, so both run
         * on vectors (dot() fixes the order of the sums; the update is elementwise) */
        double Kv = 0.0;
        for (int i = 0; i < m; i++) {
            const double acc = dot(&AT(k + 1 + i, k + 1), v, m);
            p[i] = acc;
            Kv += v[i] * acc;
        }
        for (int i = 0; i < m; i++) p[i] -= Kv * v[i];
        for (int i = 0; i < m; i++) {
            double *row = &AT(k + 1 + i, k + 1);
            const double vi = v[i], pi = p[i];
            int j = 0;
            for (; j + 4 <= m; j += 4)
                st(row + j, ld(row + j) - 2.0 * (ld(p + j) * vi + ld(v + j) * pi));
            for (; j < m; j++) row[j] -= 2.0 * (vi * p[j] + pi * v[j]);
        }
    }
    if (n >= 2) {
        d[n - 2] = AT(n - 2, n - 2);
        e[n - 2] = AT(n - 1, n - 2);
    }
    d[n - 1] = AT(n - 1, n - 1);
#undef AT
    /* Gershgorin bounds of the tridiagonal matrix */
    double lo = INFINITY, hi = -INFINITY;
    for (int i = 0; i < n; i++) {
        const double r = (i > 0 ? fabs(e[i - 1]) : 0.0) + (i < n - 1 ? fabs(e[i]) : 0.0);
        lo = fmin(lo, d[i] - r);
        hi = fmax(hi, d[i] + r);
    }
    const double scale = fmax(fmax(fabs(lo), fabs(hi)), 1e-300);
    for (int it = 0; it < 200; it++) {
        const double mid = 0.5 * (lo + hi);
        if (hi - lo <= 1e-15 * scale || mid == lo || mid == hi) break;
        int count = 0;   /* eigenvalues below mid */
        double q = 1.0;
        for (int i = 0; i < n; i++) {
            q = d[i] - mid - (i > 0 ? (e[i - 1] * e[i - 1]) / q : 0.0);
            if (q == 0.0) q = -1e-300 * scale;
            if (q < 0.0) count++;
        }
        if (count >= 1)
            hi = mid;
        else
            lo = mid;
    }
    return 0.5 * (lo + hi);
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

/* x <- T x + gam z and chi <- T chi + F xi + gc z, T = exp(A_L h) lower-triangular Toeplitz with
 * first column c (cp[n + 3 + k] = c_k, zeros around).  Four rows at a time (a vector over i),
 * j ascending in four interleaved partial sums (j mod 4) per filter: eight independent vector
 * chains, no horizontal sums.  In place from the last block up: block i0 reads only x[j], j < i0 + 4. */
INLINE void laguerre(int n, int n0, const double *cp, double *x, double *chi, const double *gam,
                     const double *gc, const double *F, const double *xi, double z)
{
    const double *c0 = cp + n + 3;   /* c0[i - j] = c_{i-j}, zero for i < j */
    for (int i0 = ((n - 1) / 4) * 4; i0 >= 0; i0 -= 4) {
        v4 ax0 = {0.0, 0.0, 0.0, 0.0}, ax1 = ax0, ax2 = ax0, ax3 = ax0;
        v4 ac0 = ax0, ac1 = ax0, ac2 = ax0, ac3 = ax0;
        const int jend = i0 + 4;   /* rows i0..i0+3 need j <= i0 + 3; x, chi padded to n + 4 */
        for (int j = 0; j < jend; j += 4) {
            const v4 k0 = ld(c0 + i0 - j), k1 = ld(c0 + i0 - j - 1);
            const v4 k2 = ld(c0 + i0 - j - 2), k3 = ld(c0 + i0 - j - 3);
            ax0 += k0 * x[j];
            ac0 += k0 * chi[j];
            ax1 += k1 * x[j + 1];
            ac1 += k1 * chi[j + 1];
            ax2 += k2 * x[j + 2];
            ac2 += k2 * chi[j + 2];
            ax3 += k3 * x[j + 3];
            ac3 += k3 * chi[j + 3];
        }
        const v4 sx = (ax0 + ax1) + (ax2 + ax3), sc = (ac0 + ac1) + (ac2 + ac3);
        for (int r = 0; r < 4 && i0 + r < n; r++) {
            const int i = i0 + r;
            double ac = gc[i] * z;
            for (int k = 0; k < n0; k++) ac += F[i * n0 + k] * xi[k];
            x[i] = gam[i] * z + sx[r];
            chi[i] = ac + sc[r];
        }
    }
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
