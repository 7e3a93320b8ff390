/* test_bounce.c - a Model-Exchange test FMU with a state event (tests of the master, issue 12).
 *
 *   h' = v, v' = -g (free flight); event indicator z = h.
 *
 * When z crosses zero downwards the mass hits the floor: v := -e v (restitution e), h := 0,
 * bounces += 1.  A rebound slower than v_min leaves the mass at rest on the floor (h = v = 0,
 * no more events).  With max_bounces > 0 the model asks the master to end the simulation
 * (terminateSimulation) at that bounce, as a vendor model does at the end of its valid range.
 */
#include "fmu_common.h"

#include <string.h>

enum { VR_TIME = 0, VR_H = 1, VR_V = 2, VR_DER_V = 3, VR_Z = 4, VR_BOUNCES = 5,
       VR_H0 = 10, VR_V0 = 11, VR_G = 12, VR_E = 13, VR_VMIN = 14, VR_MAX_BOUNCES = 15 };

typedef struct {
    double h, v, h0, v0, g, e, v_min;
    int32_t bounces, max_bounces, resting;
} Bounce;

size_t model_state_size(void) { return sizeof(Bounce); }
size_t model_cache_size(void) { return 0; }
size_t model_nx(void) { return 2; }
size_t model_nz(void) { return 1; }

void model_reset(Instance *inst)
{
    Bounce *b = inst->state;
    memset(b, 0, sizeof *b);
    b->h0 = 1.0; b->g = 9.81; b->e = 0.7; b->v_min = 0.1;
    b->h = b->h0;
}

static double acceleration(const Bounce *b) { return b->resting ? 0.0 : -b->g; }

Status model_get_float64(Instance *inst, unsigned vr, double *v)
{
    Bounce *b = inst->state;
    switch (vr) {
    case VR_TIME: *v = inst->time; return ST_OK;
    case VR_H: *v = b->h; return ST_OK;
    case VR_V: *v = b->v; return ST_OK;
    case VR_DER_V: *v = acceleration(b); return ST_OK;
    case VR_Z: *v = b->resting ? 1.0 : b->h; return ST_OK;
    case VR_H0: *v = b->h0; return ST_OK;
    case VR_V0: *v = b->v0; return ST_OK;
    case VR_G: *v = b->g; return ST_OK;
    case VR_E: *v = b->e; return ST_OK;
    case VR_VMIN: *v = b->v_min; return ST_OK;
    default: return fmu_fail(inst, "getFloat64: unknown value reference %u", vr);
    }
}

Status model_set_float64(Instance *inst, unsigned vr, double v)
{
    Bounce *b = inst->state;
    int before_init = inst->phase == PH_INSTANTIATED || inst->phase == PH_INIT;
    if (!before_init)
        return fmu_fail(inst, "setFloat64: value reference %u is a fixed parameter (set it before "
                              "initialization)", vr);
    switch (vr) {
    case VR_H0: b->h0 = v; return ST_OK;
    case VR_V0: b->v0 = v; return ST_OK;
    case VR_G: b->g = v; return ST_OK;
    case VR_E:
        if (v < 0.0 || v > 1.0) return fmu_fail(inst, "setFloat64: restitution e = %g is not in [0, 1]", v);
        b->e = v; return ST_OK;
    case VR_VMIN:
        if (v < 0.0) return fmu_fail(inst, "setFloat64: v_min = %g must be >= 0", v);
        b->v_min = v; return ST_OK;
    default: return fmu_fail(inst, "setFloat64: value reference %u cannot be set", vr);
    }
}

Status model_get_int32(Instance *inst, unsigned vr, int32_t *v)
{
    Bounce *b = inst->state;
    if (vr == VR_BOUNCES) { *v = b->bounces; return ST_OK; }
    if (vr == VR_MAX_BOUNCES) { *v = b->max_bounces; return ST_OK; }
    return fmu_fail(inst, "getInt32: unknown value reference %u", vr);
}

Status model_set_int32(Instance *inst, unsigned vr, int32_t v)
{
    if (vr == VR_MAX_BOUNCES && (inst->phase == PH_INSTANTIATED || inst->phase == PH_INIT)) {
        ((Bounce *)inst->state)->max_bounces = v;
        return ST_OK;
    }
    return fmu_fail(inst, "setInt32: value reference %u cannot be set now", vr);
}

Status model_exit_init(Instance *inst)
{
    Bounce *b = inst->state;
    b->h = b->h0;
    b->v = b->v0;
    return ST_OK;
}

void model_get_x(Instance *inst, double x[]) { Bounce *b = inst->state; x[0] = b->h; x[1] = b->v; }
void model_set_x(Instance *inst, const double x[]) { Bounce *b = inst->state; b->h = x[0]; b->v = x[1]; }

void model_get_dx(Instance *inst, double dx[])
{
    Bounce *b = inst->state;
    dx[0] = b->resting ? 0.0 : b->v;
    dx[1] = acceleration(b);
}

void model_get_nominals(double x[]) { x[0] = 1.0; x[1] = 1.0; }

void model_get_z(Instance *inst, double z[])
{
    Bounce *b = inst->state;
    z[0] = b->resting ? 1.0 : b->h;
}

Status model_update_discrete(Instance *inst, EventInfo *info)
{
    Bounce *b = inst->state;
    if (b->resting || b->h > 0.0 || b->v > 0.0) return ST_OK;  /* not at an impact (e.g. at start) */
    b->bounces++;
    b->h = 0.0;
    b->v = -b->e * b->v;
    if (b->v < b->v_min) {
        b->v = 0.0;
        b->resting = 1;
    }
    info->values_changed = 1;
    if (b->max_bounces > 0 && b->bounces >= b->max_bounces) info->terminate = 1;
    return ST_OK;
}
