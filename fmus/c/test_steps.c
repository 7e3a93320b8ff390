/* test_steps.c - a Co-Simulation test FMU about step sizes (tests of the master, issue 12).
 *
 *   x' = u, integrated with explicit Euler in internal steps of `internal_step` (0: one internal
 *   step per doStep); y = x, steps = internal steps taken.
 *
 * With internal_step > 0 a doStep must be a whole multiple of it (else error), as an FMU with
 * fixedInternalStepSize is; with max_step > 0 a doStep longer than max_step is refused (Discard),
 * as a stiff vendor model that needs small steps is.  With stop_at > 0 the step reaching stop_at asks
 * the master to end the simulation (fmi3DoStep's terminateSimulation; FMI 2: fmi2Discard with
 * fmi2Terminated), as a vendor model at the end of its valid range does.
 */
#include "fmu_common.h"
#include "test_steps_config.h"  /* generated: INTERNAL_STEP_START, the internal_step parameter's start */

#include <math.h>
#include <string.h>

enum { VR_TIME = 0, VR_U = 1, VR_Y = 2, VR_STEPS = 3, VR_INTERNAL = 4, VR_MAX = 5, VR_STOP_AT = 6 };

typedef struct {
    double u, x, internal_step, max_step, stop_at;
    int32_t steps;
} StepsState;

size_t model_state_size(void) { return sizeof(StepsState); }
size_t model_cache_size(void) { return 0; }
size_t model_nx(void) { return 0; }

void model_reset(Instance *inst)
{
    StepsState *s = inst->state;
    memset(s, 0, sizeof *s);
    s->internal_step = INTERNAL_STEP_START;
}

Status model_get_float64(Instance *inst, unsigned vr, double *v)
{
    StepsState *s = inst->state;
    switch (vr) {
    case VR_TIME: *v = inst->time; return ST_OK;
    case VR_U: *v = s->u; return ST_OK;
    case VR_Y: *v = s->x; return ST_OK;
    case VR_INTERNAL: *v = s->internal_step; return ST_OK;
    case VR_MAX: *v = s->max_step; return ST_OK;
    case VR_STOP_AT: *v = s->stop_at; return ST_OK;
    default: return fmu_fail(inst, "getFloat64: unknown value reference %u", vr);
    }
}

Status model_set_float64(Instance *inst, unsigned vr, double v)
{
    StepsState *s = inst->state;
    switch (vr) {
    case VR_U: s->u = v; return ST_OK;
    case VR_INTERNAL: s->internal_step = v; return ST_OK;
    case VR_MAX: s->max_step = v; return ST_OK;
    case VR_STOP_AT: s->stop_at = v; return ST_OK;
    default: return fmu_fail(inst, "setFloat64: unknown value reference %u", vr);
    }
}

Status model_get_int32(Instance *inst, unsigned vr, int32_t *v)
{
    if (vr == VR_STEPS) { *v = ((StepsState *)inst->state)->steps; return ST_OK; }
    return fmu_fail(inst, "getInt32: unknown value reference %u", vr);
}

Status model_set_int32(Instance *inst, unsigned vr, int32_t v)
{
    (void)v;
    return fmu_fail(inst, "setInt32: unknown value reference %u", vr);
}

Status model_do_step(Instance *inst, double h)
{
    StepsState *s = inst->state;
    if (s->max_step > 0 && h > s->max_step * (1 + 1e-9)) {
        fmu_log(inst, ST_DISCARD, "logStatusError", "doStep: step %g s is above the largest step %g s this "
                "model takes", h, s->max_step);
        return ST_DISCARD;
    }
    int n = 1;
    double hi = h;
    if (s->internal_step > 0) {
        n = (int)lround(h / s->internal_step);
        if (n < 1 || fabs(n * s->internal_step - h) > 1e-9 * h)
            return fmu_fail(inst, "doStep: step %g s is not a whole multiple of the fixed internal step %g s",
                            h, s->internal_step);
        hi = s->internal_step;
    }
    for (int k = 0; k < n; k++) {
        s->x += hi * s->u;
        s->steps++;
    }
    if (s->stop_at > 0 && inst->time + h >= s->stop_at * (1 - 1e-12)) inst->terminate = 1;
    return ST_OK;
}

Status model_exit_init(Instance *inst)
{
    (void)inst;  /* nothing derives from the parameters */
    return ST_OK;
}

void model_get_x(Instance *inst, double x[]) { (void)inst; (void)x; }
void model_set_x(Instance *inst, const double x[]) { (void)inst; (void)x; }
void model_get_dx(Instance *inst, double dx[]) { (void)inst; (void)dx; }
void model_get_nominals(double x[]) { (void)x; }
