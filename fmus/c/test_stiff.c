/* test_stiff.c - a stiff test FMU whose result depends on the master's tolerance (issue 23).
 *
 *   x' = -lambda (x - cos t) + u,  x(0) = 0,  y = x,  tol = the relative tolerance the master gave
 *   (fmi2SetupExperiment / fmi3EnterInitializationMode; 0 when it defined none).
 *
 * Model Exchange: the master integrates x' (its solver's tolerance decides the result).
 * Co-Simulation: backward Euler in n = ceil(h / sqrt(tol)) internal steps per doStep (one step when no
 * tolerance is defined), as a vendor FMU with its own error-controlled solver ties its accuracy to the
 * tolerance.  With discard_at > 0, every doStep ending after discard_at returns Discard without asking
 * to terminate (a step the model refuses to complete).
 */
#include "fmu_common.h"

#include <math.h>
#include <string.h>

enum { VR_TIME = 0, VR_U = 1, VR_Y = 2, VR_TOL = 3, VR_DER_X = 4, VR_LAMBDA = 10, VR_DISCARD_AT = 11 };

typedef struct {
    double u, x, lambda, discard_at;
} Stiff;

size_t model_state_size(void) { return sizeof(Stiff); }
size_t model_cache_size(void) { return 0; }
size_t model_nx(void) { return 1; }

void model_reset(Instance *inst)
{
    Stiff *s = inst->state;
    memset(s, 0, sizeof *s);
    s->lambda = 1000.0;
}

static double rate(const Stiff *s, double t) { return -s->lambda * (s->x - cos(t)) + s->u; }

Status model_get_float64(Instance *inst, unsigned vr, double *v)
{
    Stiff *s = inst->state;
    switch (vr) {
    case VR_TIME: *v = inst->time; return ST_OK;
    case VR_U: *v = s->u; return ST_OK;
    case VR_Y: *v = s->x; return ST_OK;
    case VR_TOL: *v = inst->tolerance; return ST_OK;
    case VR_DER_X: *v = rate(s, inst->time); return ST_OK;
    case VR_LAMBDA: *v = s->lambda; return ST_OK;
    case VR_DISCARD_AT: *v = s->discard_at; return ST_OK;
    default: return fmu_fail(inst, "getFloat64: unknown value reference %u", vr);
    }
}

Status model_set_float64(Instance *inst, unsigned vr, double v)
{
    Stiff *s = inst->state;
    switch (vr) {
    case VR_U: s->u = v; return ST_OK;
    case VR_LAMBDA: s->lambda = v; return ST_OK;
    case VR_DISCARD_AT: s->discard_at = v; return ST_OK;
    default: return fmu_fail(inst, "setFloat64: unknown value reference %u", vr);
    }
}

Status model_get_int32(Instance *inst, unsigned vr, int32_t *v)
{
    (void)v;
    return fmu_fail(inst, "getInt32: unknown value reference %u", vr);
}

Status model_exit_init(Instance *inst)
{
    Stiff *s = inst->state;
    if (!(s->lambda > 0)) return fmu_fail(inst, "lambda must be > 0, got %g", s->lambda);
    return ST_OK;
}

Status model_do_step(Instance *inst, double h)
{
    Stiff *s = inst->state;
    if (s->discard_at > 0 && inst->time + h > s->discard_at * (1 + 1e-12)) {
        fmu_log(inst, ST_DISCARD, "logStatusError", "doStep: the step to %g s is past discard_at = %g s",
                inst->time + h, s->discard_at);
        return ST_DISCARD;
    }
    long n = inst->tolerance > 0 ? (long)ceil(h / sqrt(inst->tolerance) - 1e-9) : 1;
    if (n < 1) n = 1;
    double dt = h / (double)n;
    for (long k = 1; k <= n; k++) {  /* (x_k - x_{k-1}) / dt = -lambda (x_k - cos t_k) + u */
        double t = inst->time + k * dt;
        s->x = (s->x + dt * (s->lambda * cos(t) + s->u)) / (1.0 + dt * s->lambda);
    }
    return ST_OK;
}

void model_get_x(Instance *inst, double x[]) { x[0] = ((Stiff *)inst->state)->x; }
void model_set_x(Instance *inst, const double x[]) { ((Stiff *)inst->state)->x = x[0]; }
void model_get_dx(Instance *inst, double dx[]) { dx[0] = rate(inst->state, inst->time); }
void model_get_nominals(double x[]) { x[0] = 1.0; }
