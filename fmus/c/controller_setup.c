/* controller_setup.c - the set-up both controller FMUs share; see controller_setup.h. */
#include "controller_setup.h"
#include "expm.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* The exact ZOH of x' = A x + b u at step h from expm([[A h, b h], [0, 0]]): Phi (if not NULL),
 * Gamma, and the first column of Phi (if col0 is not NULL). */
int cs_zoh(int n, const double *A, const double *b, double h, double *Phi, double *Gam, double *col0)
{
    const int m = n + 1;
    double *M = calloc((size_t)m * m, sizeof *M), *E = calloc((size_t)m * m, sizeof *E);
    double *work = calloc((size_t)6 * m * m, sizeof *work);
    int *ipiv = calloc((size_t)m, sizeof *ipiv);
    int rc = -1;
    if (M && E && work && ipiv) {
        for (int i = 0; i < n; i++) {
            for (int j = 0; j < n; j++) M[i * m + j] = A[i * n + j] * h;
            M[i * m + n] = b[i] * h;
        }
        rc = expm_pade13(m, M, E, work, ipiv);
        for (int i = 0; rc == 0 && i < n; i++) {
            if (Phi)
                for (int j = 0; j < n; j++) Phi[i * n + j] = E[i * m + j];
            Gam[i] = E[i * m + n];
        }
        for (int i = 0; rc == 0 && col0 && i < n; i++) col0[i] = E[i * m];
    }
    free(M); free(E); free(work); free(ipiv);
    return rc;
}

/* G0 = series connection of the sections (A: N0MAX x N0MAX, row stride N0MAX), each in the scaled realization of Section.ss(). */
Status cs_realize(Instance *inst, const G0Sections *s, double delta0, double *A, double *B, double *C, double *D,
                  int *n0)
{
    int n = 0;
    double d_tot = 1.0;
    memset(A, 0, sizeof(double) * N0MAX * N0MAX);
    if (s->nsec < 1 || s->nsec > NSEC)
        return fmu_fail(inst, "exitInitializationMode: G0_sections = %d must be 1..%d", s->nsec, NSEC);
    for (int k = 0; k < s->nsec; k++) {
        const int o = s->order[k];
        const double *num = s->num[k], *den = s->den[k];
        double a[4] = {0}, b[2] = {0}, c[2] = {0}, d;
        if (o != 1 && o != 2)
            return fmu_fail(inst, "exitInitializationMode: G0_order_%d = %d must be 1 or 2", k + 1, o);
        if (den[0] != 1.0) return fmu_fail(inst, "exitInitializationMode: G0_den_%d_0 must be 1 (monic)", k + 1);
        d = num[0];
        if (o == 1) {
            if (!(den[1] > delta0 / 2))
                return fmu_fail(inst, "exitInitializationMode: section %d has its pole at %g: G0 must be analytic in "
                                      "Re s >= -delta0/2 (eq. (17))", k + 1, -den[1]);
            a[0] = -den[1];
            b[0] = 1.0;
            c[0] = num[1] - d * den[1];
        } else {
            const double a1 = den[1], a0 = den[2];
            const double disc = a1 * a1 - 4.0 * a0;
            const double re = disc >= 0 ? (-a1 + sqrt(disc)) / 2 : -a1 / 2;
            if (!(a0 > 0) || !(re < -delta0 / 2))
                return fmu_fail(inst, "exitInitializationMode: section %d is not analytic in Re s >= -delta0/2 "
                                      "(eq. (17)): pole real part %g", k + 1, re);
            const double w = sqrt(a0);
            a[0] = 0.0; a[1] = w; a[2] = -w; a[3] = -a1;
            b[1] = 1.0;
            c[0] = (num[2] - d * den[2]) / w;
            c[1] = num[1] - d * den[1];
        }
        double cmax = 0.0;
        for (int i = 0; i < o; i++) cmax = fmax(cmax, fabs(c[i]));
        const double beta = cmax > 0 ? sqrt(cmax) : 1.0;
        /* series: A = [[A, 0], [b C, a]], B = [B; b D], C = [d C, c], D = d D */
        for (int i = 0; i < o; i++) {
            for (int j = 0; j < n; j++) A[(n + i) * N0MAX + j] = b[i] * beta * C[j];
            for (int j = 0; j < o; j++) A[(n + i) * N0MAX + n + j] = a[i * o + j];
            B[n + i] = b[i] * beta * d_tot;
        }
        for (int j = 0; j < n; j++) C[j] = d * C[j];
        for (int i = 0; i < o; i++) C[n + i] = c[i] / beta;
        d_tot = d * d_tot;
        n += o;
    }
    *D = d_tot;
    *n0 = n;
    return ST_OK;
}

double cs_hf_gain(int n0, const double *A, const double *B, const double *C, double D)
{
    double g = D, v[N0MAX];
    memcpy(v, B, sizeof(double) * n0);
    for (int k = 0; g == 0.0 && k < n0; k++) {
        double cv = 0.0, nc = 0.0, nv = 0.0, nxt[N0MAX];
        for (int i = 0; i < n0; i++) { cv += C[i] * v[i]; nc += C[i] * C[i]; nv += v[i] * v[i]; }
        if (fabs(cv) > 1e-14 * (sqrt(nc) * sqrt(nv) + 1e-300)) g = cv;
        for (int i = 0; i < n0; i++) {
            nxt[i] = 0.0;
            for (int j = 0; j < n0; j++) nxt[i] += A[i * n0 + j] * v[j];
        }
        memcpy(v, nxt, sizeof(double) * n0);
    }
    return g;
}

int cs_laguerre(int n, double lam, double h, double *gam, double *col)
{
    /* A_L = -lam I - 2 lam (strictly lower ones), b_L = sqrt(2 lam) */
    double *AL = calloc((size_t)n * n, sizeof *AL), *bL = calloc((size_t)n, sizeof *bL);
    int rc = -1;
    if (AL && bL) {
        for (int i = 0; i < n; i++) {
            for (int j = 0; j < i; j++) AL[i * n + j] = -2.0 * lam;
            AL[i * n + i] = -lam;
            bL[i] = sqrt(2.0 * lam);
        }
        rc = cs_zoh(n, AL, bL, h, NULL, gam, col);
    }
    free(AL);
    free(bL);
    return rc;
}

Status cs_check_law(Instance *inst, int32_t N, int32_t nmax, double lam, double delta0, double h, double P0,
                    double p_min, double theta_max)
{
    if (N < 1 || N > nmax) return fmu_fail(inst, "exitInitializationMode: N = %d must be 1..%d", N, nmax);
    if (!(lam > 0) || !isfinite(lam)) return fmu_fail(inst, "exitInitializationMode: lam must be > 0");
    if (!(delta0 > 0) || !isfinite(delta0)) return fmu_fail(inst, "exitInitializationMode: delta0 must be > 0");
    if (!(h > 0) || !isfinite(h)) return fmu_fail(inst, "exitInitializationMode: h must be > 0");
    if (!(p_min >= 0 && p_min < P0) || !isfinite(P0))
        return fmu_fail(inst, "exitInitializationMode: need 0 <= p_min < P0 (P(0) = P0 I, eq. (16))");
    if (!(theta_max > 0)) return fmu_fail(inst, "exitInitializationMode: theta_max must be > 0 (eq. (18))");
    return ST_OK;
}

Status cs_check_step(Instance *inst, int ready, double step, double h)
{
    if (!ready) return fmu_fail(inst, "doStep: the controller is not initialized");
    if (fabs(step - h) > 1e-9 * h)
        return fmu_fail(inst, "doStep: communicationStepSize = %g, but the filters are discretized at h = %g; "
                              "set the parameter h to the master's step", step, h);
    return ST_OK;
}

#define VR_N 100
#define VR_MONITOR 112

Status cs_get_int(Instance *inst, int32_t N, int32_t monitor_every, const G0Sections *g0, unsigned vr, int32_t *v)
{
    if (vr == VR_N) *v = N;
    else if (vr == VR_MONITOR) *v = monitor_every;
    else if (!cs_sections_get_int(g0, vr, v)) return fmu_fail(inst, "getInteger: unknown value reference %u", vr);
    return ST_OK;
}

Status cs_set_int(Instance *inst, int32_t *N, int32_t *monitor_every, G0Sections *g0, unsigned vr, int32_t v)
{
    if (vr == VR_N) *N = v;
    else if (vr == VR_MONITOR) *monitor_every = v;
    else if (!cs_sections_set_int(g0, vr, v)) return fmu_fail(inst, "setInteger: unknown value reference %u", vr);
    return ST_OK;
}

static int section_index(unsigned vr, unsigned *k, unsigned *j)
{
    if (vr < VR_SEC0 + 10 || vr >= VR_SEC0 + 10 * (NSEC + 1)) return 0;
    *k = (vr - VR_SEC0) / 10 - 1;
    *j = (vr - VR_SEC0) % 10;
    return 1;
}

int cs_sections_get_real(const G0Sections *s, unsigned vr, double *v)
{
    unsigned k, j;
    if (!section_index(vr, &k, &j) || j < 1 || j > 6) return 0;
    *v = j <= 3 ? s->num[k][j - 1] : s->den[k][j - 4];
    return 1;
}

int cs_sections_set_real(G0Sections *s, unsigned vr, double v)
{
    unsigned k, j;
    if (!section_index(vr, &k, &j) || j < 1 || j > 6) return 0;
    if (j <= 3) s->num[k][j - 1] = v;
    else s->den[k][j - 4] = v;
    return 1;
}

int cs_sections_get_int(const G0Sections *s, unsigned vr, int32_t *v)
{
    unsigned k, j;
    if (vr == VR_NSEC) { *v = s->nsec; return 1; }
    if (!section_index(vr, &k, &j) || j != 0) return 0;
    *v = s->order[k];
    return 1;
}

int cs_sections_set_int(G0Sections *s, unsigned vr, int32_t v)
{
    unsigned k, j;
    if (vr == VR_NSEC) { s->nsec = v; return 1; }
    if (!section_index(vr, &k, &j) || j != 0) return 0;
    s->order[k] = v;
    return 1;
}
