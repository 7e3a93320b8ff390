/* lti_model.c - a SISO LTI plant x' = A x + B u, y = C x + D u (eq. (1): y = G(s)[u]).
 *
 * Co-Simulation: each doStep advances x exactly for the input held over the
 * step (zero-order hold): with M = [[A, B], [0, 0]] h,
 *     expm(M) = [[Phi, Gamma], [0, 1]],   x(t + h) = Phi x(t) + Gamma u(t),
 * so the result does not depend on how the master splits time.  expm(M) is
 * computed once per step size and cached.  Model Exchange exposes x and x'.
 * The matrices come from the generated lti_data.h (fmus/lti.py), with the
 * states' nominal magnitudes (peak gain from u to x_i) for ME solver tolerances.
 */
#include "fmu_common.h"
#include "expm.h"
#include "lti_data.h"   /* generated: LTI_NX, lti_A, lti_B, lti_C, lti_D, lti_nominal */

#include <math.h>
#include <stdlib.h>
#include <string.h>

enum { VR_TIME = 0, VR_U = 1, VR_Y = 2, VR_X0 = 1000, VR_DX0 = 1000 + LTI_NX };

#define NA (LTI_NX + 1)       /* size of the augmented matrix */
#define NCACHE 4              /* step sizes remembered (regular step + event-split steps) */

typedef struct {
    double x[LTI_NX];
    double u;                 /* input held over the next step */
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
}

static double output(const LtiState *s)
{
    double y = lti_D * s->u;
    for (int i = 0; i < LTI_NX; i++) y += lti_C[i] * s->x[i];
    return y;
}

static double derivative(const LtiState *s, int i)
{
    double dx = lti_B[i] * s->u;
    for (int j = 0; j < LTI_NX; j++) dx += lti_A[i * LTI_NX + j] * s->x[j];
    return dx;
}

Status model_get_float64(Instance *inst, unsigned vr, double *v)
{
    const LtiState *s = inst->state;
    if (vr == VR_TIME) *v = inst->time;
    else if (vr == VR_U) *v = s->u;
    else if (vr == VR_Y) *v = output(s);
    else if (inst->is_me && vr >= VR_X0 && vr < VR_X0 + LTI_NX) *v = s->x[vr - VR_X0];
    else if (inst->is_me && vr >= VR_DX0 && vr < VR_DX0 + LTI_NX) *v = derivative(s, (int)(vr - VR_DX0));
    else return fmu_fail(inst, "getReal: unknown value reference %u", vr);
    return ST_OK;
}

Status model_set_float64(Instance *inst, unsigned vr, double v)
{
    LtiState *s = inst->state;
    if (vr == VR_U) s->u = v;
    else if (inst->is_me && vr >= VR_X0 && vr < VR_X0 + LTI_NX && inst->phase <= PH_INIT) s->x[vr - VR_X0] = v;
    else return fmu_fail(inst, "setReal: value reference %u is not an input (only u, vr=%d, can be set)", vr, VR_U);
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
        M[i * NA + LTI_NX] = lti_B[i] * h;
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

Status model_do_step(Instance *inst, double h)
{
    LtiState *s = inst->state;
    const double *E = transition(inst, h);
    if (!E) return fmu_fail(inst, "doStep: the matrix exponential for h=%g failed (out of memory or overflow)", h);
    double xn[LTI_NX];
    for (int i = 0; i < LTI_NX; i++) {
        const double *row = E + i * NA;
        double acc = row[LTI_NX] * s->u;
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
    for (int i = 0; i < LTI_NX; i++) dx[i] = derivative(inst->state, i);
}
