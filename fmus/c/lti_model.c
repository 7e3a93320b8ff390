/* lti_model.c - an LTI plant x' = A x + B u_eff, y = C x + D u_eff (eq. (1): y = G(s)[u]),
 * with LTI_NU inputs and LTI_NY outputs (SISO: u, y).
 *
 * Co-Simulation: each doStep advances x exactly for the input held over the
 * step (zero-order hold): with M = [[A, B], [0, 0]] h,
 *     expm(M) = [[Phi, Gamma], [0, I]],   x(t + h) = Phi x(t) + Gamma u_eff(t),
 * so the result does not depend on how the master splits time.  expm(M) is
 * computed once per step size and cached.  Model Exchange exposes x and x'.
 * Optional mixing parameters p_k (LTI_NP > 0) act on the inputs first:
 * u_eff = (I + sum_k p_k E_k) u, e.g. the cross-coupling of a two-axis mirror;
 * the cached transition does not depend on them.
 * The matrices come from the generated lti_data.h (fmus/lti.py), with the
 * states' nominal magnitudes (peak gain from u to x_i) for ME solver tolerances.
 */
#include "fmu_common.h"
#include "expm.h"
#include "lti_data.h"   /* generated: LTI_NX/NU/NY/NP, lti_A, lti_B, lti_C, lti_D, lti_nominal, lti_vr_* */

#include <math.h>
#include <stdlib.h>
#include <string.h>

enum { VR_TIME = 0, VR_P0 = 500, VR_X0 = 1000, VR_DX0 = 1000 + LTI_NX };

#define NA (LTI_NX + LTI_NU)  /* size of the augmented matrix */
#define NCACHE 4              /* step sizes remembered (regular step + event-split steps) */

typedef struct {
    double x[LTI_NX];
    double u[LTI_NU];         /* inputs held over the next step */
#if LTI_NP > 0
    double p[LTI_NP];         /* mixing parameters */
#endif
} LtiState;

typedef struct {
    int used;
    int next;
    double h[NCACHE];
    double E[NCACHE][LTI_NX * NA];   /* top rows of expm(M h): [Phi | Gamma] */
} LtiCache;

size_t model_state_size(void) { return sizeof(LtiState); }
size_t model_cache_size(void) { return sizeof(LtiCache); }
size_t model_nx(void) { return LTI_NX; }

void model_reset(Instance *inst)
{
    memset(inst->state, 0, sizeof(LtiState));   /* at rest, u = 0 */
#if LTI_NP > 0
    memcpy(((LtiState *)inst->state)->p, lti_p_start, sizeof(double) * LTI_NP);
#endif
}

/* u_eff = (I + sum_k p_k E_k) u; without mixing parameters u itself. */
static const double *effective_input(const LtiState *s, double *buf)
{
#if LTI_NP > 0
    for (int i = 0; i < LTI_NU; i++) {
        double acc = s->u[i];
        for (int k = 0; k < LTI_NP; k++) {
            const double *E = lti_E + k * LTI_NU * LTI_NU + i * LTI_NU;
            for (int j = 0; j < LTI_NU; j++) acc += s->p[k] * E[j] * s->u[j];
        }
        buf[i] = acc;
    }
    return buf;
#else
    (void)buf;
    return s->u;
#endif
}

static double output(const LtiState *s, int i)
{
    double buf[LTI_NU];
    const double *u = effective_input(s, buf);
    double y = lti_D[i * LTI_NU] * u[0];
    for (int k = 1; k < LTI_NU; k++) y += lti_D[i * LTI_NU + k] * u[k];
    const double *c = lti_C + i * LTI_NX;
    for (int j = 0; j < LTI_NX; j++) y += c[j] * s->x[j];
    return y;
}

static double derivative(const LtiState *s, const double *u, int i)
{
    double dx = lti_B[i * LTI_NU] * u[0];
    for (int k = 1; k < LTI_NU; k++) dx += lti_B[i * LTI_NU + k] * u[k];
    for (int j = 0; j < LTI_NX; j++) dx += lti_A[i * LTI_NX + j] * s->x[j];
    return dx;
}

static int index_of(const unsigned *vrs, int n, unsigned vr)
{
    for (int i = 0; i < n; i++)
        if (vrs[i] == vr) return i;
    return -1;
}

Status model_get_float64(Instance *inst, unsigned vr, double *v)
{
    const LtiState *s = inst->state;
    int i;
    if (vr == VR_TIME) *v = inst->time;
    else if ((i = index_of(lti_vr_u, LTI_NU, vr)) >= 0) *v = s->u[i];
    else if ((i = index_of(lti_vr_y, LTI_NY, vr)) >= 0) *v = output(s, i);
#if LTI_NP > 0
    else if (vr >= VR_P0 && vr < VR_P0 + LTI_NP) *v = s->p[vr - VR_P0];
#endif
    else if (inst->is_me && vr >= VR_X0 && vr < VR_X0 + LTI_NX) *v = s->x[vr - VR_X0];
    else if (inst->is_me && vr >= VR_DX0 && vr < VR_DX0 + LTI_NX) {
        double buf[LTI_NU];
        *v = derivative(s, effective_input(s, buf), (int)(vr - VR_DX0));
    }
    else return fmu_fail(inst, "getReal: unknown value reference %u", vr);
    return ST_OK;
}

Status model_set_float64(Instance *inst, unsigned vr, double v)
{
    LtiState *s = inst->state;
    int i;
    if ((i = index_of(lti_vr_u, LTI_NU, vr)) >= 0) s->u[i] = v;
#if LTI_NP > 0
    else if (vr >= VR_P0 && vr < VR_P0 + LTI_NP) {
        int k = (int)(vr - VR_P0);
        if (!lti_p_tunable[k] && inst->phase > PH_INIT)
            return fmu_fail(inst, "setReal: parameter vr=%u is fixed: set it before exitInitializationMode", vr);
        if (!isfinite(v)) return fmu_fail(inst, "setReal: parameter vr=%u must be finite, got %g", vr, v);
        s->p[k] = v;
    }
#endif
    else if (inst->is_me && vr >= VR_X0 && vr < VR_X0 + LTI_NX && inst->phase <= PH_INIT) s->x[vr - VR_X0] = v;
    else if (LTI_NU == 1)
        return fmu_fail(inst, "setReal: value reference %u is not an input (only u, vr=%u, can be set)", vr,
                        lti_vr_u[0]);
    else return fmu_fail(inst, "setReal: value reference %u is not an input or parameter", vr);
    return ST_OK;
}

Status model_get_int32(Instance *inst, unsigned vr, int32_t *v)
{
    (void)v;
    return fmu_fail(inst, "getInteger: unknown value reference %u", vr);
}

Status model_set_int32(Instance *inst, unsigned vr, int32_t v)
{
    (void)v;
    return fmu_fail(inst, "setInteger: unknown value reference %u", vr);
}

/* [Phi | Gamma] for step h, from the cache or freshly computed. */
static const double *transition(Instance *inst, double h)
{
    LtiCache *c = inst->cache;
    for (int k = 0; k < c->used; k++)
        if (c->h[k] == h) return c->E[k];
    double *M = malloc(sizeof(double) * NA * NA * 8);
    int *ipiv = malloc(sizeof(int) * NA);
    if (!M || !ipiv) { free(M); free(ipiv); return NULL; }
    double *Eh = M + NA * NA, *work = M + 2 * NA * NA;
    memset(M, 0, sizeof(double) * NA * NA);
    for (int i = 0; i < LTI_NX; i++) {
        for (int j = 0; j < LTI_NX; j++) M[i * NA + j] = lti_A[i * LTI_NX + j] * h;
        for (int k = 0; k < LTI_NU; k++) M[i * NA + LTI_NX + k] = lti_B[i * LTI_NU + k] * h;
    }
    int rc = expm_pade13(NA, M, Eh, work, ipiv);
    const double *out = NULL;
    if (rc == 0) {
        int k = c->used < NCACHE ? c->used++ : c->next;
        c->next = (k + 1) % NCACHE;
        c->h[k] = h;
        memcpy(c->E[k], Eh, sizeof(double) * LTI_NX * NA);
        out = c->E[k];
    }
    free(M);
    free(ipiv);
    return out;
}

Status model_exit_init(Instance *inst)
{
    (void)inst;   /* nothing depends on the parameters beyond what set() stores */
    return ST_OK;
}

Status model_do_step(Instance *inst, double h)
{
    LtiState *s = inst->state;
    const double *E = transition(inst, h);
    if (!E) return fmu_fail(inst, "doStep: the matrix exponential for h=%g failed (out of memory or overflow)", h);
    double buf[LTI_NU];
    const double *u = effective_input(s, buf);
    double xn[LTI_NX];
    for (int i = 0; i < LTI_NX; i++) {
        const double *row = E + i * NA;
        double acc = row[LTI_NX] * u[0];
        for (int k = 1; k < LTI_NU; k++) acc += row[LTI_NX + k] * u[k];
        for (int j = 0; j < LTI_NX; j++) acc += row[j] * s->x[j];
        if (!isfinite(acc)) return fmu_fail(inst, "doStep: state x[%d] became non-finite at t=%g", i, inst->time);
        xn[i] = acc;
    }
    memcpy(s->x, xn, sizeof xn);
    return ST_OK;
}

void model_get_x(Instance *inst, double x[]) { memcpy(x, ((LtiState *)inst->state)->x, sizeof(double) * LTI_NX); }
void model_set_x(Instance *inst, const double x[]) { memcpy(((LtiState *)inst->state)->x, x, sizeof(double) * LTI_NX); }

void model_get_nominals(double x[]) { memcpy(x, lti_nominal, sizeof(double) * LTI_NX); }

void model_get_dx(Instance *inst, double dx[])
{
    double buf[LTI_NU];
    const double *u = effective_input(inst->state, buf);
    for (int i = 0; i < LTI_NX; i++) dx[i] = derivative(inst->state, u, i);
}
