/* law_blocks.h - the building blocks shared by the SISO law (adaptive_law.c) and the coupled
 * 2 x 2 law (mimo_law.c): fixed-order vector reductions, the packed symmetric product with a
 * pending rank-1 update, the Laguerre filter bank's exact-ZOH step, lambda_min of a symmetric
 * matrix.  Header-only (static inline), so each law inlines them into its hot entry point and
 * both round alike: compiled with the flags of controller/_cbuild.py (no FMA, no re-association).
 */
#ifndef LAW_BLOCKS_H
#define LAW_BLOCKS_H

#include <math.h>
#include <stdint.h>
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

/* The switches of ctrl_output / ctrl2_output at time t (within 1e-9 h): control and adaptation on at
 * t_on (auto_on), frozen from t_freeze (freeze_pending).  Flags are 0.0 / 1.0 slots of ws; returns 1
 * when one changed (the caller recomputes its adapt flag). */
INLINE int switch_times(double t, double h, double *auto_on, double t_on, double *active, double *freeze_pending,
                        double t_freeze, double *frozen)
{
    const double tol = 1e-9 * h;
    int changed = 0;
    if (*freeze_pending > 0.5 && t >= t_freeze - tol) {
        *freeze_pending = 0.0;
        *frozen = 1.0;
        changed = 1;
    }
    if (*auto_on > 0.5 && t >= t_on - tol) {
        *active = 1.0;
        *auto_on = 0.0;
        changed = 1;
    }
    return changed;
}

/* Q <- Q - beta gp gp^T on a packed lower triangle of order n (row by row, vectorized). */
INLINE void packed_rank1(double *row, int n, const double *gp, double beta)
{
    for (int i = 0; i < n; i++) {
        const double bgi = beta * gp[i];
        int j = 0;
        for (; j + 4 <= i + 1; j += 4) st(row + j, ld(row + j) - ld(gp + j) * bgi);
        for (; j <= i; j++) row[j] -= bgi * gp[j];
        row += i + 1;
    }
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


#endif
