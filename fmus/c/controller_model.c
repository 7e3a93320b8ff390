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
#include "controller_setup.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define NMAX 200           /* largest filter order N */
#define NPAR (NMAX + 1)
/* ws size for n = NPAR, n0 = N0MAX (see ctrl_layout) */
#define WS_MAX (CL_N_SCALARS + 12 * NPAR + 24 + NPAR * (NPAR + 1) + NPAR * N0MAX + N0MAX * N0MAX + 6 * N0MAX)

enum {
    VR_TIME = 0, VR_Y = 1, VR_U = 2,
    VR_SIG0 = 10,                       /* signal k of adaptive_law.h at 10 + k */
    VR_N = 100, VR_LAM, VR_DELTA0, VR_P0, VR_PMIN, VR_THMAX, VR_SIGMA, VR_UMAX, VR_TON, VR_TFREEZE, VR_H,
    VR_TAU0, VR_MONITOR, VR_RESET_BELOW,
    VR_THETA0 = 1000                    /* theta0_i, i = 0..NMAX */
};

typedef struct {
    /* parameters */
    int32_t N, monitor_every;
    double lam, delta0, P0, p_min, theta_max, sigma, u_max, t_on, t_freeze, h, tau0, reset_below;
    G0Sections g0;                      /* VR_NSEC, VR_SEC0 + ...: controller_setup.h */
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
    s->g0.nsec = 0;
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
    else if (cs_sections_get_real(&s->g0, vr, v)) return ST_OK;
    else if (vr >= VR_THETA0 && vr < VR_THETA0 + NPAR) *v = s->theta0[vr - VR_THETA0];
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
    else if (cs_sections_set_real(&s->g0, vr, v)) return ST_OK;
    else if (vr >= VR_THETA0 && vr < VR_THETA0 + NPAR) s->theta0[vr - VR_THETA0] = v;
    else return fmu_fail(inst, "setReal: value reference %u is not an input or a Real parameter", vr);
    return ST_OK;
}

Status model_get_int32(Instance *inst, unsigned vr, int32_t *v)
{
    const CtrlState *s = inst->state;
    return cs_get_int(inst, s->N, s->monitor_every, &s->g0, vr, v);
}

Status model_set_int32(Instance *inst, unsigned vr, int32_t v)
{
    CtrlState *s = inst->state;
    if (parameter_locked(inst, vr)) return ST_ERROR;
    return cs_set_int(inst, &s->N, &s->monitor_every, &s->g0, vr, v);
}

static Status setup(Instance *inst)
{
    CtrlState *s = inst->state;
    if (cs_check_law(inst, s->N, NMAX, s->lam, s->delta0, s->h, s->P0, s->p_min, s->theta_max)) return ST_ERROR;
    if (!(s->sigma >= 0) || !(s->sigma * s->h * s->P0 < 1.0))
        return fmu_fail(inst, "exitInitializationMode: need sigma >= 0 and sigma h P0 < 1");
    if (!(s->u_max > 0)) return fmu_fail(inst, "exitInitializationMode: u_max must be > 0");
    if (s->reset_below != 0.0 && !(s->reset_below > s->p_min && s->reset_below < s->P0))
        return fmu_fail(inst, "exitInitializationMode: reset_below must lie in (p_min, P0) (0: off)");
    double A0[N0MAX * N0MAX], B0[N0MAX], C0[N0MAX], D0;
    int n0;
    if (cs_realize(inst, &s->g0, s->delta0, A0, B0, C0, &D0, &n0)) return ST_ERROR;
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
        const double g = cs_hf_gain(n0, Ac, B0, C0, D0);
        if (g == 0.0) return fmu_fail(inst, "exitInitializationMode: G0 is identically zero (no tau0, eq. (10))");
        tau0 = 1.0 / g;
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
    if (cs_check_step(inst, s->ready, h, s->h)) return ST_ERROR;
    ctrl_t c = handle(inst);
    ctrl_update(&c, s->y);
    ctrl_output(&c, inst->time + h);   /* u for the next communication point */
    return ST_OK;
}

void model_get_x(Instance *inst, double x[]) { (void)inst; (void)x; }
void model_set_x(Instance *inst, const double x[]) { (void)inst; (void)x; }
void model_get_dx(Instance *inst, double dx[]) { (void)inst; (void)dx; }
void model_get_nominals(double x[]) { (void)x; }
