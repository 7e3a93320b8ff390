/* controller_model.c - the adaptive controller of eq. (18) as an FMU (Co-Simulation).
 *
 * The law is controller/c/adaptive_law.c, the same C code controller.AdaptiveController calls:
 * this file only sets it up from the FMU's parameters and maps the FMI calls onto it.
 *
 * Set-up (exitInitializationMode): G0 from its sections (the Section.ss realization of
 * controller/sections.py, cascaded u -> s1 -> s2 ...), exact ZOH at the step h of the filters
 * (matrix exponentials by expm.c), P0 I, theta0.  Per communication step, with the master's
 * order (outputs at t_k before inputs): u(t_k) is ready before y(t_k) is given; doStep(t_k, h)
 * takes y(t_k), runs the law and prepares u(t_k + h).  The signal outputs (theta_norm, eps, ...)
 * after doStep(t_k) are those of the step at t_k, so they appear one communication point later
 * than in the Python block's record.
 *
 * The whole controller is plain data inside the model state (its workspace is sized for
 * N <= NMAX and a G0 of at most NSEC sections), so get/set/serialize FMU state snapshot an
 * adapted controller.
 */
#include "fmu_common.h"
#include "adaptive_law.h"
#include "expm.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define NMAX 200           /* largest filter order N */
#define NSEC 8             /* sections of G0 */
#define N0MAX (2 * NSEC)
#define NPAR (NMAX + 1)
/* ws size for n = NPAR, n0 = N0MAX (see ctrl_layout) */
#define WS_MAX (CL_N_SCALARS + 12 * NPAR + 24 + NPAR * (NPAR + 1) + NPAR * N0MAX + N0MAX * N0MAX + 6 * N0MAX)

enum {
    VR_TIME = 0, VR_Y = 1, VR_U = 2,
    VR_SIG0 = 10,                       /* signal k of adaptive_law.h at 10 + k */
    VR_N = 100, VR_LAM, VR_DELTA0, VR_P0, VR_PMIN, VR_THMAX, VR_SIGMA, VR_UMAX, VR_TON, VR_TFREEZE, VR_H,
    VR_TAU0, VR_MONITOR, VR_RESET_BELOW,
    VR_NSEC = 200,
    VR_SEC0 = 300,                      /* section k (1..NSEC): order 300+10k, num_j 301+10k+j, den_j 304+10k+j */
    VR_THETA0 = 1000                    /* theta0_i, i = 0..NMAX */
};

typedef struct {
    /* parameters */
    int32_t N, nsec, monitor_every;
    int32_t order[NSEC];
    double lam, delta0, P0, p_min, theta_max, sigma, u_max, t_on, t_freeze, h, tau0, reset_below;
    double num[NSEC][3], den[NSEC][3];
    double theta0[NPAR];
    /* the controller */
    int32_t ready;
    double y;
    int64_t iw[CI_COUNT];
    double sig[CS_N];
    double ws[WS_MAX];
} CtrlState;

typedef struct {
    double work[NPAR * NPAR + 4 * NPAR];   /* lambda_min scratch: not part of the state */
} CtrlCache;

size_t model_state_size(void) { return sizeof(CtrlState); }
size_t model_cache_size(void) { return sizeof(CtrlCache); }
size_t model_nx(void) { return 0; }

static ctrl_t handle(Instance *inst)
{
    CtrlState *s = inst->state;
    ctrl_t c = {s->ws, s->iw, s->sig, ((CtrlCache *)inst->cache)->work, {0.0, 0.0}};
    return c;
}

void model_reset(Instance *inst)
{
    CtrlState *s = inst->state;
    memset(s, 0, sizeof *s);
    /* the defaults of controller.AdaptiveController and of the paper's Sec. IV */
    s->N = 50;
    s->lam = 300.0;
    s->delta0 = 0.01;
    s->P0 = 1e6;
    s->p_min = 1e-6;
    s->theta_max = 1e3;
    s->sigma = 0.0;
    s->u_max = INFINITY;
    s->t_on = 0.0;
    s->t_freeze = 1e30;
    s->h = 1e-4;
    s->tau0 = 0.0;
    s->reset_below = 0.0;
    s->monitor_every = 0;
    /* G0 = eq. (20) as the sections of fmus.plants.nominal_sections() is the scenario's job: no default */
    s->nsec = 0;
}

static Status parameter_locked(Instance *inst, unsigned vr)
{
    if (((CtrlState *)inst->state)->ready)
        return fmu_fail(inst, "set: value reference %u is a fixed parameter; set it before "
                              "exitInitializationMode (or reset the FMU)", vr);
    return ST_OK;
}

Status model_get_float64(Instance *inst, unsigned vr, double *v)
{
    const CtrlState *s = inst->state;
    if (vr == VR_TIME) *v = inst->time;
    else if (vr == VR_Y) *v = s->y;
    else if (vr == VR_U) *v = s->ready ? s->ws[CL_U] : 0.0;
    else if (vr >= VR_SIG0 && vr < VR_SIG0 + CS_N) *v = s->sig[vr - VR_SIG0];
    else if (vr == VR_LAM) *v = s->lam;
    else if (vr == VR_DELTA0) *v = s->delta0;
    else if (vr == VR_P0) *v = s->P0;
    else if (vr == VR_PMIN) *v = s->p_min;
    else if (vr == VR_THMAX) *v = s->theta_max;
    else if (vr == VR_SIGMA) *v = s->sigma;
    else if (vr == VR_UMAX) *v = s->u_max;
    else if (vr == VR_TON) *v = s->t_on;
    else if (vr == VR_TFREEZE) *v = s->t_freeze;
    else if (vr == VR_H) *v = s->h;
    else if (vr == VR_TAU0) *v = s->tau0;
    else if (vr == VR_RESET_BELOW) *v = s->reset_below;
    else if (vr > VR_SEC0 + 10 && vr < VR_SEC0 + 10 * (NSEC + 1) && (vr - VR_SEC0) % 10 >= 1 && (vr - VR_SEC0) % 10 <= 6) {
        const unsigned k = (vr - VR_SEC0) / 10 - 1, j = (vr - VR_SEC0) % 10;
        *v = j <= 3 ? s->num[k][j - 1] : s->den[k][j - 4];
    } else if (vr >= VR_THETA0 && vr < VR_THETA0 + NPAR) *v = s->theta0[vr - VR_THETA0];
    else return fmu_fail(inst, "getReal: unknown value reference %u", vr);
    return ST_OK;
}

Status model_set_float64(Instance *inst, unsigned vr, double v)
{
    CtrlState *s = inst->state;
    if (vr == VR_Y) {
        s->y = v;
        return ST_OK;
    }
    if (parameter_locked(inst, vr)) return ST_ERROR;
    if (vr == VR_LAM) s->lam = v;
    else if (vr == VR_DELTA0) s->delta0 = v;
    else if (vr == VR_P0) s->P0 = v;
    else if (vr == VR_PMIN) s->p_min = v;
    else if (vr == VR_THMAX) s->theta_max = v;
    else if (vr == VR_SIGMA) s->sigma = v;
    else if (vr == VR_UMAX) s->u_max = v;
    else if (vr == VR_TON) s->t_on = v;
    else if (vr == VR_TFREEZE) s->t_freeze = v;
    else if (vr == VR_H) s->h = v;
    else if (vr == VR_TAU0) s->tau0 = v;
    else if (vr == VR_RESET_BELOW) s->reset_below = v;
    else if (vr > VR_SEC0 + 10 && vr < VR_SEC0 + 10 * (NSEC + 1) && (vr - VR_SEC0) % 10 >= 1 && (vr - VR_SEC0) % 10 <= 6) {
        const unsigned k = (vr - VR_SEC0) / 10 - 1, j = (vr - VR_SEC0) % 10;
        if (j <= 3) s->num[k][j - 1] = v;
        else s->den[k][j - 4] = v;
    } else if (vr >= VR_THETA0 && vr < VR_THETA0 + NPAR) s->theta0[vr - VR_THETA0] = v;
    else return fmu_fail(inst, "setReal: value reference %u is not an input or a Real parameter", vr);
    return ST_OK;
}

Status model_get_int32(Instance *inst, unsigned vr, int32_t *v)
{
    const CtrlState *s = inst->state;
    if (vr == VR_N) *v = s->N;
    else if (vr == VR_NSEC) *v = s->nsec;
    else if (vr == VR_MONITOR) *v = s->monitor_every;
    else if (vr > VR_SEC0 && vr < VR_SEC0 + 10 * (NSEC + 1) && (vr - VR_SEC0) % 10 == 0) *v = s->order[(vr - VR_SEC0) / 10 - 1];
    else return fmu_fail(inst, "getInteger: unknown value reference %u", vr);
    return ST_OK;
}

Status model_set_int32(Instance *inst, unsigned vr, int32_t v)
{
    CtrlState *s = inst->state;
    if (parameter_locked(inst, vr)) return ST_ERROR;
    if (vr == VR_N) s->N = v;
    else if (vr == VR_NSEC) s->nsec = v;
    else if (vr == VR_MONITOR) s->monitor_every = v;
    else if (vr > VR_SEC0 && vr < VR_SEC0 + 10 * (NSEC + 1) && (vr - VR_SEC0) % 10 == 0) s->order[(vr - VR_SEC0) / 10 - 1] = v;
    else return fmu_fail(inst, "setInteger: unknown value reference %u", vr);
    return ST_OK;
}

/* The exact ZOH of x' = A x + b u at step h from expm([[A h, b h], [0, 0]]): Phi (if not NULL),
 * Gamma, and the first column of Phi (if col0 is not NULL). */
static int zoh(int n, const double *A, const double *b, double h, double *Phi, double *Gam, double *col0)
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

/* G0 = series connection of the sections, each in the scaled realization of Section.ss(). */
static Status realize(Instance *inst, double *A, double *B, double *C, double *D, int *n0)
{
    CtrlState *s = inst->state;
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
            if (!(den[1] > s->delta0 / 2))
                return fmu_fail(inst, "exitInitializationMode: section %d has its pole at %g: G0 must be analytic in "
                                      "Re s >= -delta0/2 (eq. (17))", k + 1, -den[1]);
            a[0] = -den[1];
            b[0] = 1.0;
            c[0] = num[1] - d * den[1];
        } else {
            const double a1 = den[1], a0 = den[2];
            const double disc = a1 * a1 - 4.0 * a0;
            const double re = disc >= 0 ? (-a1 + sqrt(disc)) / 2 : -a1 / 2;
            if (!(a0 > 0) || !(re < -s->delta0 / 2))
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

static Status setup(Instance *inst)
{
    CtrlState *s = inst->state;
    if (s->N < 1 || s->N > NMAX) return fmu_fail(inst, "exitInitializationMode: N = %d must be 1..%d", s->N, NMAX);
    if (!(s->lam > 0) || !isfinite(s->lam)) return fmu_fail(inst, "exitInitializationMode: lam must be > 0");
    if (!(s->delta0 > 0) || !isfinite(s->delta0)) return fmu_fail(inst, "exitInitializationMode: delta0 must be > 0");
    if (!(s->h > 0) || !isfinite(s->h)) return fmu_fail(inst, "exitInitializationMode: h must be > 0");
    if (!(s->p_min >= 0 && s->p_min < s->P0) || !isfinite(s->P0))
        return fmu_fail(inst, "exitInitializationMode: need 0 <= p_min < P0 (P(0) = P0 I, eq. (16))");
    if (!(s->theta_max > 0)) return fmu_fail(inst, "exitInitializationMode: theta_max must be > 0 (eq. (18))");
    if (!(s->sigma >= 0) || !(s->sigma * s->h * s->P0 < 1.0))
        return fmu_fail(inst, "exitInitializationMode: need sigma >= 0 and sigma h P0 < 1");
    if (!(s->u_max > 0)) return fmu_fail(inst, "exitInitializationMode: u_max must be > 0");
    if (s->reset_below != 0.0 && !(s->reset_below > s->p_min && s->reset_below < s->P0))
        return fmu_fail(inst, "exitInitializationMode: reset_below must lie in (p_min, P0) (0: off)");
    double A0[N0MAX * N0MAX], B0[N0MAX], C0[N0MAX], D0;
    int n0;
    if (realize(inst, A0, B0, C0, &D0, &n0)) return ST_ERROR;
    double Ac[N0MAX * N0MAX];
    for (int i = 0; i < n0; i++)
        for (int j = 0; j < n0; j++) Ac[i * n0 + j] = A0[i * N0MAX + j];
    const int n = s->N + 1;
    int64_t total = ctrl_layout(n, n0, s->iw);
    if (total > WS_MAX) return fmu_fail(inst, "exitInitializationMode: workspace too small (internal error)");
    double *ws = s->ws;
    memset(ws, 0, sizeof s->ws);
    /* tau0 = 1 / high-frequency gain (eq. (10)) unless given */
    double tau0 = s->tau0;
    if (tau0 == 0.0) {
        double g = D0, v[N0MAX];
        memcpy(v, B0, sizeof(double) * n0);
        for (int k = 0; g == 0.0 && k < n0; k++) {
            double cv = 0.0, nc = 0.0, nv = 0.0, nxt[N0MAX];
            for (int i = 0; i < n0; i++) { cv += C0[i] * v[i]; nc += C0[i] * C0[i]; nv += v[i] * v[i]; }
            if (fabs(cv) > 1e-14 * (sqrt(nc) * sqrt(nv) + 1e-300)) g = cv;
            for (int i = 0; i < n0; i++) {
                nxt[i] = 0.0;
                for (int j = 0; j < n0; j++) nxt[i] += Ac[i * n0 + j] * v[j];
            }
            memcpy(v, nxt, sizeof(double) * n0);
        }
        if (g == 0.0) return fmu_fail(inst, "exitInitializationMode: G0 is identically zero (no tau0, eq. (10))");
        tau0 = 1.0 / g;
    }
    /* G0 at h */
    double Phi0[N0MAX * N0MAX], Gam0[N0MAX];
    if (zoh(n0, Ac, B0, s->h, Phi0, Gam0, NULL)) return fmu_fail(inst, "exitInitializationMode: expm of G0 failed");
    /* Laguerre basis of eq. (5): A_L = -lam I - 2 lam (strictly lower ones), b_L = sqrt(2 lam) */
    double *AL = calloc((size_t)n * n, sizeof *AL), *bL = calloc((size_t)n, sizeof *bL);
    double *gc = calloc((size_t)2 * n, sizeof *gc);
    if (!AL || !bL || !gc) {
        free(AL); free(bL); free(gc);
        return fmu_fail(inst, "exitInitializationMode: out of memory");
    }
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < i; j++) AL[i * n + j] = -2.0 * s->lam;
        AL[i * n + i] = -s->lam;
        bL[i] = sqrt(2.0 * s->lam);
    }
    int rc = zoh(n, AL, bL, s->h, NULL, gc, gc + n);   /* gc[0..n) = gamma, gc[n..2n) = first column c */
    free(AL); free(bL);
    if (rc) {
        free(gc);
        return fmu_fail(inst, "exitInitializationMode: expm of the Laguerre filter failed");
    }
    ctrl_t c = handle(inst);
    ctrl_set_c(&c, gc + n);
    const int64_t *iw = s->iw;
    for (int i = 0; i < n; i++) {
        ws[iw[CI_GAM] + i] = gc[i];
        ws[iw[CI_GC] + i] = gc[i] * D0;   /* "loop" regressor: alpha_zoh driven by q = G0_zoh[z] */
        for (int j = 0; j < n0; j++) ws[iw[CI_F] + i * n0 + j] = gc[i] * C0[j];
    }
    free(gc);
    memcpy(ws + iw[CI_PHI0], Phi0, sizeof(double) * n0 * n0);
    memcpy(ws + iw[CI_GAM0], Gam0, sizeof(double) * n0);
    memcpy(ws + iw[CI_C0], C0, sizeof(double) * n0);
    double th2 = 0.0;
    for (int i = 0; i < n; i++) {
        ws[iw[CI_TH0] + i] = s->theta0[i];
        th2 += s->theta0[i] * s->theta0[i];
    }
    if (sqrt(th2) > s->theta_max)
        return fmu_fail(inst, "exitInitializationMode: theta0 must lie in |theta| <= theta_max (eq. (18))");
    for (int i = 0, r = 0; i < n; r += ++i) ws[iw[CI_Q0] + r + i] = s->P0 - s->p_min;
    ws[CL_H] = s->h;
    ws[CL_TAU0] = tau0;
    ws[CL_D0] = D0;
    ws[CL_ND_A] = exp(-s->delta0 * s->h);
    ws[CL_ND_B] = -expm1(-s->delta0 * s->h) / s->delta0;
    ws[CL_UMAX] = s->u_max;
    ws[CL_THMAX] = s->theta_max;
    ws[CL_SIGMA] = s->sigma;
    ws[CL_PMIN] = s->p_min;
    ws[CL_ADAPTS] = 1.0;
    ws[CL_T_ON] = s->t_on;
    ws[CL_T_FREEZE] = s->t_freeze >= 1e30 ? INFINITY : s->t_freeze;
    ws[CL_MONITOR_EVERY] = s->monitor_every > 0 ? s->monitor_every : fmax(1.0, round(1.0 / s->h));
    ws[CL_RESET_BELOW] = s->reset_below > 0 ? s->reset_below : -INFINITY;
    ctrl_reset(&c);
    s->ready = 1;
    ctrl_output(&c, inst->time);   /* u at the start point */
    return ST_OK;
}

Status model_exit_init(Instance *inst) { return setup(inst); }

Status model_do_step(Instance *inst, double h)
{
    CtrlState *s = inst->state;
    if (!s->ready) return fmu_fail(inst, "doStep: the controller is not initialized");
    if (fabs(h - s->h) > 1e-9 * s->h)
        return fmu_fail(inst, "doStep: communicationStepSize = %g, but the filters are discretized at h = %g; "
                              "set the parameter h to the master's step", h, s->h);
    ctrl_t c = handle(inst);
    ctrl_update(&c, s->y);
    ctrl_output(&c, inst->time + h);   /* u for the next communication point */
    return ST_OK;
}

void model_get_x(Instance *inst, double x[]) { (void)inst; (void)x; }
void model_set_x(Instance *inst, const double x[]) { (void)inst; (void)x; }
void model_get_dx(Instance *inst, double dx[]) { (void)inst; (void)dx; }
void model_get_nominals(double x[]) { (void)x; }
