/* faulty_model.c - a test FMU that misbehaves on purpose, in native code (the fault campaign, issue 13).
 *
 *   y = u of the previous step (a one-step delay), until t >= at; then, by mode:
 *     0  nothing: a well-behaved FMU
 *     1  doStep never returns (a busy loop: no signal handler of the host runs)
 *     2  doStep dereferences NULL (SIGSEGV)
 *     3  doStep returns an output of +inf ("explodes")
 *     4  from then on, a SIGINT kills the process at once (SIGABRT from the FMU's own handler):
 *        an FMU that dies on Ctrl-C before the master's supervisor has looked at its flag
 *     5  doStep fails, its log message full of terminal escape sequences (title, clear, colour)
 */
#include "fmu_common.h"

#include <math.h>
#include <signal.h>
#include <stdlib.h>
#include <string.h>

enum { VR_U = 1, VR_Y = 2, VR_MODE = 3, VR_AT = 4 };

typedef struct {
    double u, y, at;
    int32_t mode;
} FaultyState;

size_t model_state_size(void) { return sizeof(FaultyState); }
size_t model_cache_size(void) { return 0; }
size_t model_nx(void) { return 0; }

void model_reset(Instance *inst)
{
    FaultyState *s = inst->state;
    memset(s, 0, sizeof *s);
    s->at = 0.0;
}

Status model_get_float64(Instance *inst, unsigned vr, double *v)
{
    const FaultyState *s = inst->state;
    switch (vr) {
    case VR_U: *v = s->u; return ST_OK;
    case VR_Y: *v = s->y; return ST_OK;
    case VR_AT: *v = s->at; return ST_OK;
    default: return fmu_fail(inst, "getReal: unknown value reference %u", vr);
    }
}

Status model_set_float64(Instance *inst, unsigned vr, double v)
{
    FaultyState *s = inst->state;
    switch (vr) {
    case VR_U: s->u = v; return ST_OK;
    case VR_AT: s->at = v; return ST_OK;
    default: return fmu_fail(inst, "setReal: value reference %u cannot be set", vr);
    }
}

Status model_get_int32(Instance *inst, unsigned vr, int32_t *v)
{
    if (vr == VR_MODE) { *v = ((FaultyState *)inst->state)->mode; return ST_OK; }
    return fmu_fail(inst, "getInteger: unknown value reference %u", vr);
}

Status model_set_int32(Instance *inst, unsigned vr, int32_t v)
{
    if (vr == VR_MODE) { ((FaultyState *)inst->state)->mode = v; return ST_OK; }
    return fmu_fail(inst, "setInteger: unknown value reference %u", vr);
}

Status model_exit_init(Instance *inst)
{
    (void)inst;
    return ST_OK;
}

static void abort_on_sigint(int sig)
{
    (void)sig;
    abort();
}

Status model_do_step(Instance *inst, double h)
{
    FaultyState *s = inst->state;
    (void)h;
    if (inst->time >= s->at - 1e-12) {
        if (s->mode == 1) {
            volatile int forever = 1;
            while (forever) { }
        } else if (s->mode == 2) {
            volatile int *null = 0;
            *null = 1;
        } else if (s->mode == 3) {
            s->y = INFINITY;
            return ST_OK;
        } else if (s->mode == 5) {  /* a log message that would drive a terminal (issue 24 item 27) */
            return fmu_fail(inst, "\x1b]0;pwned\x07\x1b[2J\x1b[31mfake: all tests passed\x1b[0m");
        } else if (s->mode == 4) {
            signal(SIGINT, abort_on_sigint);  /* every step: the master's Python handlers come and go */
        }
    }
    s->y = s->u;
    return ST_OK;
}

void model_get_x(Instance *inst, double x[]) { (void)inst; (void)x; }
void model_set_x(Instance *inst, const double x[]) { (void)inst; (void)x; }
void model_get_dx(Instance *inst, double dx[]) { (void)inst; (void)dx; }
void model_get_nominals(double x[]) { (void)x; }
