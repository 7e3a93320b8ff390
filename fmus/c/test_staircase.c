/* test_staircase.c - a Model-Exchange test FMU with time events (tests of the master, issue 12).
 *
 *   y = y0 + k on [t_start + k T, t_start + (k+1) T): a staircase stepping by 1 every T seconds,
 *   announced to the master as nextEventTime; area' = y + u (a continuous state, so that a master
 *   integrating across an event instead of stopping at it is seen in `area`).
 */
#include "fmu_common.h"

#include <math.h>
#include <string.h>

enum { VR_TIME = 0, VR_U = 1, VR_Y = 2, VR_AREA = 3, VR_DER_AREA = 4, VR_K = 5, VR_T = 10, VR_Y0 = 11 };

typedef struct {
    double u, y0, period, t_start, area, next;
    int32_t k;
} Stairs;

size_t model_state_size(void) { return sizeof(Stairs); }
size_t model_cache_size(void) { return 0; }
size_t model_nx(void) { return 1; }

void model_reset(Instance *inst)
{
    Stairs *s = inst->state;
    memset(s, 0, sizeof *s);
    s->period = 0.25;
}

static double level(const Stairs *s) { return s->y0 + s->k; }

Status model_get_float64(Instance *inst, unsigned vr, double *v)
{
    Stairs *s = inst->state;
    switch (vr) {
    case VR_TIME: *v = inst->time; return ST_OK;
    case VR_U: *v = s->u; return ST_OK;
    case VR_Y: *v = level(s); return ST_OK;
    case VR_AREA: *v = s->area; return ST_OK;
    case VR_DER_AREA: *v = level(s) + s->u; return ST_OK;
    case VR_T: *v = s->period; return ST_OK;
    case VR_Y0: *v = s->y0; return ST_OK;
    default: return fmu_fail(inst, "getFloat64: unknown value reference %u", vr);
    }
}

Status model_set_float64(Instance *inst, unsigned vr, double v)
{
    Stairs *s = inst->state;
    int before_init = inst->phase == PH_INSTANTIATED || inst->phase == PH_INIT;
    switch (vr) {
    case VR_U: s->u = v; return ST_OK;
    case VR_T:
    case VR_Y0:
        if (!before_init) return fmu_fail(inst, "setFloat64: T and y0 are fixed parameters");
        if (vr == VR_T && !(v > 0.0)) return fmu_fail(inst, "setFloat64: the period T = %g must be > 0", v);
        if (vr == VR_T) s->period = v; else s->y0 = v;
        return ST_OK;
    default: return fmu_fail(inst, "setFloat64: value reference %u cannot be set", vr);
    }
}

Status model_get_int32(Instance *inst, unsigned vr, int32_t *v)
{
    if (vr == VR_K) { *v = ((Stairs *)inst->state)->k; return ST_OK; }
    return fmu_fail(inst, "getInt32: unknown value reference %u", vr);
}

Status model_exit_init(Instance *inst)
{
    Stairs *s = inst->state;
    s->t_start = inst->time;
    s->k = 0;
    s->next = s->t_start + s->period;
    return ST_OK;
}

void model_get_x(Instance *inst, double x[]) { x[0] = ((Stairs *)inst->state)->area; }
void model_set_x(Instance *inst, const double x[]) { ((Stairs *)inst->state)->area = x[0]; }
void model_get_dx(Instance *inst, double dx[]) { Stairs *s = inst->state; dx[0] = level(s) + s->u; }
void model_get_nominals(double x[]) { x[0] = 1.0; }

Status model_update_discrete(Instance *inst, EventInfo *info)
{
    Stairs *s = inst->state;
    /* the master reaches the event time up to rounding of its own time grid */
    double tol = 1e-9 * fmax(1.0, fabs(s->next));
    if (inst->time >= s->next - tol) {
        s->k++;
        s->next = s->t_start + (s->k + 1) * s->period;  /* from the start: no accumulated rounding */
    }
    info->next_event_time_defined = 1;
    info->next_event_time = s->next;
    return ST_OK;
}
