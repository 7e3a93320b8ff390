/* controller2x2_model.c - the coupled 2 x 2 adaptive controller as an FMU (Co-Simulation).
 *
 * The law is controller/c/mimo_law.c, the same C code controller.mimo.CoupledAdaptiveController
 * calls; the set-up (G0 from its sections, exact ZOH, tau0, the Laguerre bank) is
 * controller_setup.c, shared with the SISO controller FMU.  The model is the common-factor form of
 * the law (mimo_law.h, mode 1): G0_ki = M_ki G0 with M = [[1, c], [c, 1]], P(0) = P0 I, so the
 * covariance is two packed blocks of order 2 (N + 1) in the coordinates (V (x) I), V the
 * eigenvectors of A = sum_k a_k a_k^T, a_k = (tau0_i M_ki)_i.
 *
 * Per communication step, with the master's order (outputs at t_k before inputs): u(t_k) is ready
 * before y(t_k) is given; doStep(t_k, h) takes y(t_k), runs the law and prepares u(t_k + h).  The
 * signal outputs after doStep(t_k) are those of the step at t_k (one communication point later
 * than in the Python block's record).  The whole controller is plain data inside the model state,
 * so get/set/serialize FMU state snapshot an adapted controller.
 */
#include "fmu_common.h"
#include "controller_setup.h"
#include "mimo_law.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define NMAX 100           /* largest filter order N of each entry */
#define NP1 (NMAX + 1)
#define NPAR (4 * NP1)
#define MB (2 * NP1)       /* order of each covariance block */
/* ws size for n = NP1, n0 = N0MAX, 4 entries, 1 chain, mode 1 (see ctrl2_layout) */
#define WS_MAX (C2_N_SCALARS + 2 * MB * (MB + 1) + 12 * NPAR + 8 * (NP1 + 4) + 4 * NP1 + 16 \
                + NP1 * N0MAX + 5 * N0MAX * N0MAX + 16 * N0MAX + 8)

enum {
    VR_TIME = 0, VR_YX = 1, VR_YY = 2, VR_UX = 3, VR_UY = 4,
    VR_SIG0 = 10,                       /* signal k of mimo_law.h at 10 + k */
    VR_N = 100, VR_LAM, VR_DELTA0, VR_P0, VR_PMIN, VR_THMAX, VR_COUPLING, VR_UMAXX, VR_TON, VR_TFREEZE, VR_H,
    VR_TAU0X, VR_MONITOR, VR_UMAXY, VR_TAU0Y,
    VR_THETA0 = 1000                    /* theta0_i, i = 0..NPAR-1 */
};

typedef struct {
    /* parameters */
    int32_t N, monitor_every;
    double lam, delta0, P0, p_min, theta_max, coupling, u_max[2], t_on, t_freeze, h, tau0[2];
    G0Sections g0;                      /* VR_NSEC, VR_SEC0 + ...: controller_setup.h */
    double theta0[NPAR];
    /* the controller */
    int32_t ready;
    double y[2];
    int64_t iw[I2_COUNT];
    double sig[S2_N];
    double ws[WS_MAX];
} Ctrl2State;

typedef struct {
    double work[MB * MB + 4 * MB];      /* lambda_min scratch: not part of the state */
} Ctrl2Cache;

size_t model_state_size(void) { return sizeof(Ctrl2State); }
size_t model_cache_size(void) { return sizeof(Ctrl2Cache); }
size_t model_nx(void) { return 0; }

static ctrl2_t handle(Instance *inst)
{
    Ctrl2State *s = inst->state;
    ctrl2_t c = {s->ws, s->iw, s->sig, ((Ctrl2Cache *)inst->cache)->work, {0.0, 0.0, 0.0, 0.0}};
    return c;
}

void model_reset(Instance *inst)
{
    Ctrl2State *s = inst->state;
    memset(s, 0, sizeof *s);
    /* the defaults of controller.mimo.CoupledAdaptiveController */
    s->N = 50;
    s->lam = 300.0;
    s->delta0 = 0.01;
    s->P0 = 1e6;
    s->p_min = 1e-6;
    s->theta_max = 1e3;
    s->coupling = 0.0;
    s->u_max[0] = s->u_max[1] = INFINITY;
    s->t_on = 0.0;
    s->t_freeze = 1e30;
    s->h = 1e-4;
    s->monitor_every = 0;
    s->g0.nsec = 0;    /* G0 (eq. (20)) is the scenario's job: no default */
}

static Status parameter_locked(Instance *inst, unsigned vr)
{
    if (((Ctrl2State *)inst->state)->ready)
        return fmu_fail(inst, "set: value reference %u is a fixed parameter; set it before "
                              "exitInitializationMode (or reset the FMU)", vr);
    return ST_OK;
}

/* the Real parameters by value reference (NULL: not one) */
static double *real_parameter(Ctrl2State *s, unsigned vr)
{
    switch (vr) {
    case VR_LAM: return &s->lam;
    case VR_DELTA0: return &s->delta0;
    case VR_P0: return &s->P0;
    case VR_PMIN: return &s->p_min;
    case VR_THMAX: return &s->theta_max;
    case VR_COUPLING: return &s->coupling;
    case VR_UMAXX: return &s->u_max[0];
    case VR_UMAXY: return &s->u_max[1];
    case VR_TON: return &s->t_on;
    case VR_TFREEZE: return &s->t_freeze;
    case VR_H: return &s->h;
    case VR_TAU0X: return &s->tau0[0];
    case VR_TAU0Y: return &s->tau0[1];
    default: return vr >= VR_THETA0 && vr < VR_THETA0 + NPAR ? &s->theta0[vr - VR_THETA0] : NULL;
    }
}

Status model_get_float64(Instance *inst, unsigned vr, double *v)
{
    Ctrl2State *s = inst->state;
    const double *p = real_parameter(s, vr);
    if (vr == VR_TIME) *v = inst->time;
    else if (vr == VR_YX || vr == VR_YY) *v = s->y[vr - VR_YX];
    else if (vr == VR_UX || vr == VR_UY) *v = s->ready ? s->ws[C2_U + (vr - VR_UX)] : 0.0;
    else if (vr >= VR_SIG0 && vr < VR_SIG0 + S2_N) *v = s->sig[vr - VR_SIG0];
    else if (p) *v = *p;
    else if (cs_sections_get_real(&s->g0, vr, v)) return ST_OK;
    else return fmu_fail(inst, "getReal: unknown value reference %u", vr);
    return ST_OK;
}

Status model_set_float64(Instance *inst, unsigned vr, double v)
{
    Ctrl2State *s = inst->state;
    if (vr == VR_YX || vr == VR_YY) {
        s->y[vr - VR_YX] = v;
        return ST_OK;
    }
    if (parameter_locked(inst, vr)) return ST_ERROR;
    double *p = real_parameter(s, vr);
    if (p) *p = v;
    else if (cs_sections_set_real(&s->g0, vr, v)) return ST_OK;
    else return fmu_fail(inst, "setReal: value reference %u is not an input or a Real parameter", vr);
    return ST_OK;
}

Status model_get_int32(Instance *inst, unsigned vr, int32_t *v)
{
    const Ctrl2State *s = inst->state;
    return cs_get_int(inst, s->N, s->monitor_every, &s->g0, vr, v);
}

Status model_set_int32(Instance *inst, unsigned vr, int32_t v)
{
    Ctrl2State *s = inst->state;
    if (parameter_locked(inst, vr)) return ST_ERROR;
    return cs_set_int(inst, &s->N, &s->monitor_every, &s->g0, vr, v);
}

/* Eigen-decomposition of the symmetric 2 x 2 [[a, b], [b, d]] (one Jacobi rotation): mu ascending,
 * V[2 i + m] = component i of eigenvector m (orthonormal). */
static void eig2(double a, double b, double d, double mu[2], double V[4])
{
    double c = 1.0, s = 0.0;
    if (b != 0.0) {
        const double tau = (d - a) / (2.0 * b);
        const double t = (tau >= 0 ? 1.0 : -1.0) / (fabs(tau) + sqrt(1.0 + tau * tau));
        c = 1.0 / sqrt(1.0 + t * t);
        s = t * c;
    }
    /* R = [[c, s], [-s, c]]: R^T [[a, b], [b, d]] R is diagonal */
    double l0 = c * c * a - 2.0 * c * s * b + s * s * d, l1 = s * s * a + 2.0 * c * s * b + c * c * d;
    double v0[2] = {c, -s}, v1[2] = {s, c};
    if (l1 < l0) {
        const double tl = l0;
        l0 = l1;
        l1 = tl;
        v0[0] = s; v0[1] = c; v1[0] = c; v1[1] = -s;
    }
    mu[0] = l0;
    mu[1] = l1;
    V[0] = v0[0]; V[2] = v0[1];
    V[1] = v1[0]; V[3] = v1[1];
}

static Status setup(Instance *inst)
{
    Ctrl2State *s = inst->state;
    if (cs_check_law(inst, s->N, NMAX, s->lam, s->delta0, s->h, s->P0, s->p_min, s->theta_max)) return ST_ERROR;
    if (!(s->u_max[0] > 0) || !(s->u_max[1] > 0))
        return fmu_fail(inst, "exitInitializationMode: u_max_x and u_max_y must be > 0");
    if (!isfinite(s->coupling) || fabs(s->coupling) >= 1.0)
        return fmu_fail(inst, "exitInitializationMode: coupling c = %g must satisfy |c| < 1 (each actuator moves "
                              "its own axis most)", s->coupling);
    double A0[N0MAX * N0MAX], B0[N0MAX], C0[N0MAX], D0;
    int n0;
    if (cs_realize(inst, &s->g0, s->delta0, A0, B0, C0, &D0, &n0)) return ST_ERROR;
    double Ac[N0MAX * N0MAX];
    for (int i = 0; i < n0; i++)
        for (int j = 0; j < n0; j++) Ac[i * n0 + j] = A0[i * N0MAX + j];
    const double M[4] = {1.0, s->coupling, s->coupling, 1.0};
    int ne = 0;
    for (int e = 0; e < 4; e++) ne += M[e] != 0.0;
    const int n = s->N + 1, npar = 4 * n, m = 2 * n;
    int64_t total = ctrl2_layout(n, n0, ne, 1, 1, s->iw);
    if (total > WS_MAX) return fmu_fail(inst, "exitInitializationMode: workspace too small (internal error)");
    double *ws = s->ws;
    const int64_t *iw = s->iw;
    memset(ws, 0, sizeof s->ws);
    /* tau0_i = 1 / high-frequency gain of G0_ii = M_ii G0 (eq. (10)) unless given */
    double tau0[2] = {s->tau0[0], s->tau0[1]};
    for (int i = 0; i < 2; i++) {
        if (tau0[i] != 0.0) continue;
        const double g = cs_hf_gain(n0, Ac, B0, C0, D0);
        if (g == 0.0) return fmu_fail(inst, "exitInitializationMode: G0 is identically zero (no tau0, eq. (10))");
        tau0[i] = 1.0 / g;
    }
    /* G0 at h */
    double Phi0[N0MAX * N0MAX], Gam0[N0MAX];
    if (cs_zoh(n0, Ac, B0, s->h, Phi0, Gam0, NULL)) return fmu_fail(inst, "exitInitializationMode: expm of G0 failed");
    /* Laguerre basis of eq. (5) at h: gc[0..n) = gamma, gc[n..2n) = first column c */
    double *gc = calloc((size_t)2 * n, sizeof *gc);
    if (!gc) return fmu_fail(inst, "exitInitializationMode: out of memory");
    if (cs_laguerre(n, s->lam, s->h, gc, gc + n)) {
        free(gc);
        return fmu_fail(inst, "exitInitializationMode: expm of the Laguerre filter failed");
    }
    ctrl2_t c = handle(inst);
    ctrl2_set_c(&c, gc + n);
    /* the entries G0_ki = M_ki G0 (for z = y - G0[u]) and the one regressor chain of G0 */
    int64_t *iwm = s->iw;
    for (int e = 0, k = 0; k < 2; k++)
        for (int i = 0; i < 2; i++) {
            const double mk = M[2 * k + i];
            iwm[I2_CH + 2 * k + i] = mk != 0.0 ? 0 : -1;
            ws[C2_COEF + 2 * k + i] = tau0[i] * mk;
            if (mk == 0.0) continue;
            iwm[I2_EK + e] = k;
            iwm[I2_EI + e] = i;
            memcpy(ws + iw[I2_OFF + A2_PHI0] + e * n0 * n0, Phi0, sizeof(double) * n0 * n0);
            memcpy(ws + iw[I2_OFF + A2_GAM0] + e * n0, Gam0, sizeof(double) * n0);
            for (int a = 0; a < n0; a++) ws[iw[I2_OFF + A2_C0] + e * n0 + a] = mk * C0[a];
            ws[iw[I2_OFF + A2_D0] + e] = mk * D0;
            e++;
        }
    memcpy(ws + iw[I2_OFF + A2_PHIC], Phi0, sizeof(double) * n0 * n0);
    memcpy(ws + iw[I2_OFF + A2_GAMC], Gam0, sizeof(double) * n0);
    for (int i = 0; i < n; i++) {
        ws[iw[I2_OFF + A2_GAM] + i] = gc[i];
        ws[iw[I2_OFF + A2_GC] + i] = gc[i] * D0;   /* "loop" regressor: alpha_zoh driven by q = G0_zoh[z] */
        for (int a = 0; a < n0; a++) ws[iw[I2_OFF + A2_F] + i * n0 + a] = gc[i] * C0[a];
    }
    free(gc);
    /* A = sum_k a_k a_k^T = V diag(mu) V^T; c_km = (V^T a_k)_m */
    const double *cf = ws + C2_COEF;
    double mu[2], V[4];
    eig2(cf[0] * cf[0] + cf[2] * cf[2], cf[0] * cf[1] + cf[2] * cf[3], cf[1] * cf[1] + cf[3] * cf[3], mu, V);
    for (int k = 0; k < 4; k++) ws[C2_V + k] = V[k];
    for (int k = 0; k < 2; k++)
        for (int mm = 0; mm < 2; mm++) ws[C2_CV + 2 * k + mm] = cf[2 * k] * V[mm] + cf[2 * k + 1] * V[2 + mm];
    ws[C2_MU] = mu[0];
    ws[C2_MU + 1] = mu[1];
    /* theta0 in each axis's ball; Q0 = (P0 - p_min) I in both blocks */
    for (int i = 0; i < 2; i++) {
        double t2 = 0.0;
        for (int p = 0; p < m; p++) t2 += s->theta0[i * m + p] * s->theta0[i * m + p];
        if (sqrt(t2) > s->theta_max)
            return fmu_fail(inst, "exitInitializationMode: theta0 must lie in |theta_i| <= theta_max (eq. (18))");
    }
    memcpy(ws + iw[I2_OFF + A2_TH0], s->theta0, sizeof(double) * npar);
    double *Q0 = ws + iw[I2_OFF + A2_Q0];
    for (int b = 0; b < 2; b++)
        for (int i = 0, r = 0; i < m; r += ++i) Q0[(size_t)b * m * (m + 1) / 2 + r + i] = s->P0 - s->p_min;
    ws[C2_H] = s->h;
    ws[C2_ND_A] = exp(-s->delta0 * s->h);
    ws[C2_ND_B] = -expm1(-s->delta0 * s->h) / s->delta0;
    ws[C2_PMIN] = s->p_min;
    ws[C2_THMAX] = s->theta_max;
    for (int i = 0; i < 2; i++) {
        ws[C2_TAU0 + i] = tau0[i];
        ws[C2_UMAX + i] = s->u_max[i];
    }
    ws[C2_T_ON] = s->t_on;
    ws[C2_T_FREEZE] = s->t_freeze >= 1e30 ? INFINITY : s->t_freeze;
    ws[C2_MONITOR_EVERY] = s->monitor_every > 0 ? s->monitor_every : fmax(1.0, round(1.0 / s->h));
    ctrl2_reset(&c);
    s->ready = 1;
    ctrl2_output(&c, inst->time);   /* u at the start point */
    return ST_OK;
}

Status model_exit_init(Instance *inst) { return setup(inst); }

Status model_do_step(Instance *inst, double h)
{
    Ctrl2State *s = inst->state;
    if (cs_check_step(inst, s->ready, h, s->h)) return ST_ERROR;
    ctrl2_t c = handle(inst);
    ctrl2_update(&c, s->y[0], s->y[1]);
    ctrl2_output(&c, inst->time + h);   /* u for the next communication point */
    return ST_OK;
}

void model_get_x(Instance *inst, double x[]) { (void)inst; (void)x; }
void model_set_x(Instance *inst, const double x[]) { (void)inst; (void)x; }
void model_get_dx(Instance *inst, double dx[]) { (void)inst; (void)dx; }
void model_get_nominals(double x[]) { (void)x; }
