/* test_saturation.c - a Model-Exchange test FMU whose event indicators depend on its input
 * (tests of the master, issue 12): a saturation with its mode as a discrete state, as vendor
 * models export it.
 *
 *   mode = +1 (u > u_max), -1 (u < u_min), 0 otherwise, changed in events only;
 *   y = u_max, u_min or u by mode; x' = y (so the mode's effect is also seen in a state);
 *   event indicators z1 = u - u_max, z2 = u - u_min.
 *
 * A master that sets a new u without looking at the indicators keeps the old mode: y = u beyond
 * the limits.  The mode is chosen at each event from u, so chattering cannot happen.
 */
#include "fmu_common.h"

#include <string.h>

enum { VR_TIME = 0, VR_U = 1, VR_Y = 2, VR_X = 3, VR_DER_X = 4, VR_MODE = 5, VR_Z1 = 6, VR_Z2 = 7,
       VR_UMAX = 10, VR_UMIN = 11 };

typedef struct {
    double u, x, u_max, u_min;
    int32_t mode;
} Sat;

size_t model_state_size(void) { return sizeof(Sat); }
size_t model_cache_size(void) { return 0; }
size_t model_nx(void) { return 1; }
size_t model_nz(void) { return 2; }

void model_reset(Instance *inst)
{
    Sat *s = inst->state;
    memset(s, 0, sizeof *s);
    s->u_max = 1.0; s->u_min = -1.0;
}

static double output(const Sat *s) { return s->mode > 0 ? s->u_max : s->mode < 0 ? s->u_min : s->u; }

Status model_get_float64(Instance *inst, unsigned vr, double *v)
{
    Sat *s = inst->state;
    switch (vr) {
    case VR_TIME: *v = inst->time; return ST_OK;
    case VR_U: *v = s->u; return ST_OK;
    case VR_Y: case VR_DER_X: *v = output(s); return ST_OK;
    case VR_X: *v = s->x; return ST_OK;
    case VR_Z1: *v = s->u - s->u_max; return ST_OK;
    case VR_Z2: *v = s->u - s->u_min; return ST_OK;
    case VR_UMAX: *v = s->u_max; return ST_OK;
    case VR_UMIN: *v = s->u_min; return ST_OK;
    default: return fmu_fail(inst, "getFloat64: unknown value reference %u", vr);
    }
}

Status model_set_float64(Instance *inst, unsigned vr, double v)
{
    Sat *s = inst->state;
    if (vr == VR_U) { s->u = v; return ST_OK; }
    if (inst->phase != PH_INSTANTIATED && inst->phase != PH_INIT)
        return fmu_fail(inst, "setFloat64: value reference %u is a fixed parameter", vr);
    switch (vr) {
    case VR_UMAX: s->u_max = v; return ST_OK;
    case VR_UMIN: s->u_min = v; return ST_OK;
    default: return fmu_fail(inst, "setFloat64: value reference %u cannot be set", vr);
    }
}

Status model_get_int32(Instance *inst, unsigned vr, int32_t *v)
{
    if (vr == VR_MODE) { *v = ((Sat *)inst->state)->mode; return ST_OK; }
    return fmu_fail(inst, "getInt32: unknown value reference %u", vr);
}

Status model_exit_init(Instance *inst)
{
    Sat *s = inst->state;
    if (!(s->u_min < s->u_max))
        return fmu_fail(inst, "exitInitializationMode: u_min = %g must be below u_max = %g", s->u_min, s->u_max);
    return ST_OK;
}

void model_get_x(Instance *inst, double x[]) { x[0] = ((Sat *)inst->state)->x; }
void model_set_x(Instance *inst, const double x[]) { ((Sat *)inst->state)->x = x[0]; }
void model_get_dx(Instance *inst, double dx[]) { dx[0] = output(inst->state); }
void model_get_nominals(double x[]) { x[0] = 1.0; }

void model_get_z(Instance *inst, double z[])
{
    Sat *s = inst->state;
    z[0] = s->u - s->u_max;
    z[1] = s->u - s->u_min;
}

Status model_update_discrete(Instance *inst, EventInfo *info)
{
    Sat *s = inst->state;
    (void)info;
    s->mode = s->u > s->u_max ? 1 : s->u < s->u_min ? -1 : 0;
    return ST_OK;
}
