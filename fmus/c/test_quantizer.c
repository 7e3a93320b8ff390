/* test_quantizer.c - a Model-Exchange test FMU with step events (tests of the master, issue 12).
 *
 *   x' = a cos(omega t) + u (a continuous state); q = the quantized x, updated in an event: after
 *   each completed integrator step the model asks for event mode (completedIntegratorStep's
 *   enterEventMode) once |x - q| >= quantum, and the event sets q = quantum * round(x / quantum),
 *   updates += 1.  So q only changes at the integrator's steps, as a sampled quantizer does.
 */
#include "fmu_common.h"

#include <math.h>
#include <string.h>

enum { VR_TIME = 0, VR_U = 1, VR_X = 2, VR_DER_X = 3, VR_Q = 4, VR_UPDATES = 5,
       VR_A = 10, VR_OMEGA = 11, VR_QUANTUM = 12 };

typedef struct {
    double u, x, q, a, omega, quantum;
    int32_t updates;
} Quant;

size_t model_state_size(void) { return sizeof(Quant); }
size_t model_cache_size(void) { return 0; }
size_t model_nx(void) { return 1; }

void model_reset(Instance *inst)
{
    Quant *s = inst->state;
    memset(s, 0, sizeof *s);
    s->a = 1.0; s->omega = 3.141592653589793; s->quantum = 0.1;
}

Status model_get_float64(Instance *inst, unsigned vr, double *v)
{
    Quant *s = inst->state;
    switch (vr) {
    case VR_TIME: *v = inst->time; return ST_OK;
    case VR_U: *v = s->u; return ST_OK;
    case VR_X: *v = s->x; return ST_OK;
    case VR_DER_X: *v = s->a * cos(s->omega * inst->time) + s->u; return ST_OK;
    case VR_Q: *v = s->q; return ST_OK;
    case VR_A: *v = s->a; return ST_OK;
    case VR_OMEGA: *v = s->omega; return ST_OK;
    case VR_QUANTUM: *v = s->quantum; return ST_OK;
    default: return fmu_fail(inst, "getFloat64: unknown value reference %u", vr);
    }
}

Status model_set_float64(Instance *inst, unsigned vr, double v)
{
    Quant *s = inst->state;
    int before_init = inst->phase == PH_INSTANTIATED || inst->phase == PH_INIT;
    if (vr == VR_U) { s->u = v; return ST_OK; }
    if (!before_init) return fmu_fail(inst, "setFloat64: value reference %u is a fixed parameter", vr);
    switch (vr) {
    case VR_A: s->a = v; return ST_OK;
    case VR_OMEGA: s->omega = v; return ST_OK;
    case VR_QUANTUM:
        if (!(v > 0.0)) return fmu_fail(inst, "setFloat64: quantum = %g must be > 0", v);
        s->quantum = v; return ST_OK;
    default: return fmu_fail(inst, "setFloat64: value reference %u cannot be set", vr);
    }
}

Status model_get_int32(Instance *inst, unsigned vr, int32_t *v)
{
    if (vr == VR_UPDATES) { *v = ((Quant *)inst->state)->updates; return ST_OK; }
    return fmu_fail(inst, "getInt32: unknown value reference %u", vr);
}

Status model_exit_init(Instance *inst)
{
    (void)inst;
    return ST_OK;
}

void model_get_x(Instance *inst, double x[]) { x[0] = ((Quant *)inst->state)->x; }
void model_set_x(Instance *inst, const double x[]) { ((Quant *)inst->state)->x = x[0]; }

void model_get_dx(Instance *inst, double dx[])
{
    Quant *s = inst->state;
    dx[0] = s->a * cos(s->omega * inst->time) + s->u;
}

void model_get_nominals(double x[]) { x[0] = 1.0; }

void model_completed_step(Instance *inst, int *enter_event, int *terminate)
{
    Quant *s = inst->state;
    (void)terminate;
    *enter_event = fabs(s->x - s->q) >= s->quantum;
}

Status model_update_discrete(Instance *inst, EventInfo *info)
{
    Quant *s = inst->state;
    (void)info;
    if (fabs(s->x - s->q) >= s->quantum) {
        s->q = s->quantum * round(s->x / s->quantum);
        s->updates++;
    }
    return ST_OK;
}
