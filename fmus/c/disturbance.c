/* disturbance.c - the output disturbance d(t) = ds(t) + v(t) of eq. (2).
 *
 *   ds(t) = sum_i a_i sin(phi_i + omega_i t + drift_i t^2 / 2)  for t_on_i <= t < t_off_i
 *
 * (the phase is the integral of the instantaneous frequency omega_i + drift_i t,
 * so it is continuous under drift), and the bounded noise
 *
 *   v(t) = v0 (2 U(seed, k) - 1),  k = floor(t / noise_period + 1e-6),
 *
 * held over each noise period.  U is a counter-based hash (splitmix64 of the
 * seed and k), so the sequence is reproducible and does not depend on the
 * communication step.  The 1e-6 tick guard keeps a time that should be exactly
 * k * noise_period but lands just below it (float rounding of the master's
 * time) in sample k.  All outputs are pure functions of the FMU's time and
 * the parameters, evaluated when read: they are always the values at the
 * current time, also right after a parameter change at an event.
 */
#include "fmu_common.h"

#include <math.h>
#include <string.h>

#define NSLOT 16
#define NOISE_TICK_GUARD 1e-6
#define NOISE_PERIOD_MIN 1e-9

enum { VR_TIME = 0, VR_D = 1, VR_DS = 2, VR_V = 3, VR_V0 = 4, VR_NOISE_PERIOD = 5, VR_SEED = 6 };
/* slot i (1..16), parameter p: value reference 100 + 10 i + p */
enum { P_A = 0, P_OMEGA = 1, P_PHI = 2, P_TON = 3, P_TOFF = 4, P_DRIFT = 5, NPAR = 6 };
#define VR_SLOT(i, p) (100u + 10u * (unsigned)(i) + (unsigned)(p))

typedef struct {
    double par[NSLOT][NPAR];
    double v0;
    double noise_period;
    int32_t seed;
} DistState;

size_t model_state_size(void) { return sizeof(DistState); }
size_t model_cache_size(void) { return 0; }
size_t model_nx(void) { return 0; }

void model_reset(Instance *inst)
{
    DistState *s = inst->state;
    memset(s, 0, sizeof *s);
    for (int i = 0; i < NSLOT; i++) s->par[i][P_TOFF] = 1e30;
    s->v0 = 0.0;
    s->noise_period = 1e-4;
    s->seed = 0;
}

static uint64_t splitmix64(uint64_t z)
{
    z += 0x9E3779B97F4A7C15ULL;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

/* U(seed, k) in [0, 1): the top 53 bits of splitmix64(splitmix64(seed) ^ k). */
static double uniform(int32_t seed, int64_t k)
{
    uint64_t h = splitmix64(splitmix64((uint64_t)(int64_t)seed) ^ (uint64_t)k);
    return (double)(h >> 11) * 0x1.0p-53;
}

static double noise(const DistState *s, double t)
{
    if (s->v0 == 0.0) return 0.0;
    double q = floor(t / s->noise_period + NOISE_TICK_GUARD);
    if (q > 9.0e18) q = 9.0e18;     /* beyond any sensible horizon: stay inside int64 */
    if (q < -9.0e18) q = -9.0e18;
    return s->v0 * (2.0 * uniform(s->seed, (int64_t)q) - 1.0);
}

static double sinusoids(const DistState *s, double t)
{
    double ds = 0.0;
    for (int i = 0; i < NSLOT; i++) {
        const double *p = s->par[i];
        if (p[P_A] == 0.0 || t < p[P_TON] || t >= p[P_TOFF]) continue;
        ds += p[P_A] * sin(p[P_PHI] + p[P_OMEGA] * t + 0.5 * p[P_DRIFT] * t * t);
    }
    return ds;
}

static int slot_of(unsigned vr, int *i, int *p)
{
    if (vr < VR_SLOT(1, 0) || vr >= VR_SLOT(NSLOT + 1, 0)) return 0;
    *i = (int)((vr - 100u) / 10u) - 1;
    *p = (int)((vr - 100u) % 10u);
    return *p < NPAR;
}

Status model_get_float64(Instance *inst, unsigned vr, double *v)
{
    const DistState *s = inst->state;
    const double t = inst->time;
    int i, p;
    switch (vr) {
    case VR_TIME: *v = t; return ST_OK;
    case VR_D: *v = sinusoids(s, t) + noise(s, t); return ST_OK;
    case VR_DS: *v = sinusoids(s, t); return ST_OK;
    case VR_V: *v = noise(s, t); return ST_OK;
    case VR_V0: *v = s->v0; return ST_OK;
    case VR_NOISE_PERIOD: *v = s->noise_period; return ST_OK;
    default: break;
    }
    if (slot_of(vr, &i, &p)) { *v = s->par[i][p]; return ST_OK; }
    return fmu_fail(inst, "getReal: unknown value reference %u", vr);
}

Status model_set_float64(Instance *inst, unsigned vr, double v)
{
    DistState *s = inst->state;
    int i, p;
    if (vr == VR_V0) {
        if (v < 0.0) return fmu_fail(inst, "setReal: v0 = %g must be >= 0 (it bounds |v|)", v);
        s->v0 = v;
        return ST_OK;
    }
    if (vr == VR_NOISE_PERIOD) {
        if (v < NOISE_PERIOD_MIN)
            return fmu_fail(inst, "setReal: noise_period = %g s must be >= %g s", v, NOISE_PERIOD_MIN);
        s->noise_period = v;
        return ST_OK;
    }
    if (slot_of(vr, &i, &p)) {
        if (p == P_OMEGA && v < 0.0)
            return fmu_fail(inst, "setReal: omega_%d = %g rad/s must be >= 0 (use phi_%d for the sign)", i + 1, v, i + 1);
        s->par[i][p] = v;
        return ST_OK;
    }
    if (vr == VR_D || vr == VR_DS || vr == VR_V || vr == VR_TIME)
        return fmu_fail(inst, "setReal: value reference %u is an output and cannot be set", vr);
    return fmu_fail(inst, "setReal: unknown value reference %u", vr);
}

Status model_get_int32(Instance *inst, unsigned vr, int32_t *v)
{
    if (vr == VR_SEED) { *v = ((DistState *)inst->state)->seed; return ST_OK; }
    return fmu_fail(inst, "getInteger: unknown value reference %u", vr);
}

Status model_set_int32(Instance *inst, unsigned vr, int32_t v)
{
    if (vr == VR_SEED) { ((DistState *)inst->state)->seed = v; return ST_OK; }
    return fmu_fail(inst, "setInteger: unknown value reference %u", vr);
}

Status model_exit_init(Instance *inst)
{
    (void)inst;   /* nothing depends on the parameters beyond what set() stores */
    return ST_OK;
}

Status model_do_step(Instance *inst, double h)
{
    (void)inst; (void)h;   /* no state: the outputs are functions of time */
    return ST_OK;
}

void model_get_x(Instance *inst, double x[]) { (void)inst; (void)x; }
void model_set_x(Instance *inst, const double x[]) { (void)inst; (void)x; }
void model_get_dx(Instance *inst, double dx[]) { (void)inst; (void)dx; }
void model_get_nominals(double x[]) { (void)x; }
