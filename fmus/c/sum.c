/* sum.c - the Sum2 FMU: out = k1 in1 + k2 in2, with direct feedthrough.
 *
 * The FMU form of cosim's Sum block with two inputs (and of Gain, with k2 = 0), so a
 * system that adds the plant output and the disturbance, y = G[u] + d of eq. (1), can
 * be exported as an SSP of FMUs only.  The arithmetic is the block's, in its order:
 * acc = 0; acc += k1 in1; acc += k2 in2 (no fused multiply-add, -ffp-contract=off), so
 * the FMU and the block give bit-identical outputs.  No state: the output is a pure
 * function of the current inputs and parameters.
 */
#include "fmu_common.h"

#include <string.h>

enum { VR_TIME = 0, VR_IN1 = 1, VR_IN2 = 2, VR_OUT = 3, VR_K1 = 4, VR_K2 = 5 };

typedef struct {
    double in1, in2, k1, k2;
} SumState;

size_t model_state_size(void) { return sizeof(SumState); }
size_t model_cache_size(void) { return 0; }
size_t model_nx(void) { return 0; }

void model_reset(Instance *inst)
{
    SumState *s = inst->state;
    memset(s, 0, sizeof *s);
    s->k1 = 1.0;
    s->k2 = 1.0;
}

static double output(const SumState *s)
{
    double acc = 0.0;
    acc += s->k1 * s->in1;
    acc += s->k2 * s->in2;
    return acc;
}

Status model_get_float64(Instance *inst, unsigned vr, double *v)
{
    const SumState *s = inst->state;
    switch (vr) {
    case VR_TIME: *v = inst->time; return ST_OK;
    case VR_IN1: *v = s->in1; return ST_OK;
    case VR_IN2: *v = s->in2; return ST_OK;
    case VR_OUT: *v = output(s); return ST_OK;
    case VR_K1: *v = s->k1; return ST_OK;
    case VR_K2: *v = s->k2; return ST_OK;
    default: return fmu_fail(inst, "getReal: unknown value reference %u", vr);
    }
}

Status model_set_float64(Instance *inst, unsigned vr, double v)
{
    SumState *s = inst->state;
    switch (vr) {
    case VR_IN1: s->in1 = v; return ST_OK;
    case VR_IN2: s->in2 = v; return ST_OK;
    case VR_K1: s->k1 = v; return ST_OK;
    case VR_K2: s->k2 = v; return ST_OK;
    case VR_OUT: case VR_TIME:
        return fmu_fail(inst, "setReal: value reference %u is an output and cannot be set", vr);
    default: return fmu_fail(inst, "setReal: unknown value reference %u", vr);
    }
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

Status model_exit_init(Instance *inst)
{
    (void)inst;   /* nothing depends on the parameters beyond what set() stores */
    return ST_OK;
}

Status model_do_step(Instance *inst, double h)
{
    (void)inst; (void)h;   /* no state */
    return ST_OK;
}

void model_get_x(Instance *inst, double x[]) { (void)inst; (void)x; }
void model_set_x(Instance *inst, const double x[]) { (void)inst; (void)x; }
void model_get_dx(Instance *inst, double dx[]) { (void)inst; (void)dx; }
void model_get_nominals(double x[]) { (void)x; }
