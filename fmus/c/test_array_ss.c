/* test_array_ss.c - ArraySS, an FMI 3.0 Co-Simulation test FMU with array variables (issue 12).
 *
 *   x' = A x + B u,  y = C x + D u,  x(0) = x0
 *
 * with structural parameters n (states), m (inputs), r (outputs) set in Configuration Mode, array
 * parameters A[n,n], B[n,m], C[r,n], D[r,m], x0[n] (fixed: set before initialization), array input
 * u[m] and array output y[r], all row-major.  Each doStep of size h is the exact zero-order-hold
 * step x+ = Ad x + Bd u with [[Ad, Bd], [0, I]] = expm([[A, B], [0, 0]] h) (expm.c, Pade [13/13]),
 * recomputed when a matrix or h changes (by more than 1e-9 h).  n <= ARRAY_SS_NMAX, m, r <= ARRAY_SS_IOMAX: larger
 * values are refused at fmi3ExitConfigurationMode with a message.
 */
#include "expm.h"
#include "fmi3_arrays.h"
#include "fmu_common.h"

#include <math.h>
#include <string.h>

#define ARRAY_SS_NMAX 64
#define ARRAY_SS_IOMAX 16
#define NAUG (ARRAY_SS_NMAX + ARRAY_SS_IOMAX)

enum { VR_TIME = 0, VR_U = 1, VR_Y = 2, VR_N = 10, VR_M = 11, VR_R = 12,
       VR_A = 20, VR_B = 21, VR_C = 22, VR_D = 23, VR_X0 = 24, VR_X = 25 };

/* the modelDescription.xml's start values (tests/testfmus.py writes the same numbers) */
static const uint64_t N0 = 3, M0 = 2, R0 = 2;
static const double A0[] = {-1.0, 2.0, 0.0, -2.0, -1.0, 0.5, 0.0, 0.0, -3.0};
static const double B0[] = {1.0, 0.0, 0.0, 1.0, 0.5, -0.5};
static const double C0[] = {1.0, 0.0, 1.0, 0.0, 1.0, -1.0};
static const double D0[] = {0.0, 0.0, 0.1, 0.0};
static const double X00[] = {1.0, -0.5, 0.25};

typedef struct {
    uint64_t n, m, r;
    int configuring;   /* between fmi3EnterConfigurationMode and fmi3ExitConfigurationMode */
    double A[ARRAY_SS_NMAX * ARRAY_SS_NMAX], B[ARRAY_SS_NMAX * ARRAY_SS_IOMAX];
    double C[ARRAY_SS_IOMAX * ARRAY_SS_NMAX], D[ARRAY_SS_IOMAX * ARRAY_SS_IOMAX], x0[ARRAY_SS_NMAX];
    double x[ARRAY_SS_NMAX], u[ARRAY_SS_IOMAX], y[ARRAY_SS_IOMAX];
    double Ad[ARRAY_SS_NMAX * ARRAY_SS_NMAX], Bd[ARRAY_SS_NMAX * ARRAY_SS_IOMAX];
    double h_disc;     /* the step Ad, Bd belong to; 0: not computed for the current A, B */
} SS;

/* scratch of the discretization: not part of the FMU state */
typedef struct {
    double M[NAUG * NAUG], E[NAUG * NAUG], work[6 * NAUG * NAUG];
    int ipiv[NAUG];
} Scratch;

size_t model_state_size(void) { return sizeof(SS); }
size_t model_cache_size(void) { return sizeof(Scratch); }
size_t model_nx(void) { return 0; }

void model_reset(Instance *inst)
{
    SS *s = inst->state;
    memset(s, 0, sizeof *s);
    s->n = N0; s->m = M0; s->r = R0;
    memcpy(s->A, A0, sizeof A0); memcpy(s->B, B0, sizeof B0); memcpy(s->C, C0, sizeof C0);
    memcpy(s->D, D0, sizeof D0); memcpy(s->x0, X00, sizeof X00); memcpy(s->x, X00, sizeof X00);
}

Status model_configuration(Instance *inst, int entering)
{
    SS *s = inst->state;
    if (entering) { s->configuring = 1; return ST_OK; }
    s->configuring = 0;
    if (s->n < 1 || s->n > ARRAY_SS_NMAX)
        return fmu_fail(inst, "fmi3ExitConfigurationMode: n = %llu states: this model takes 1 <= n <= %d",
                        (unsigned long long)s->n, ARRAY_SS_NMAX);
    if (s->m < 1 || s->m > ARRAY_SS_IOMAX || s->r < 1 || s->r > ARRAY_SS_IOMAX)
        return fmu_fail(inst, "fmi3ExitConfigurationMode: m = %llu inputs, r = %llu outputs: this model takes "
                        "1 to %d of each", (unsigned long long)s->m, (unsigned long long)s->r, ARRAY_SS_IOMAX);
    if (s->n != N0 || s->m != M0 || s->r != R0) {  /* new shapes: the matrices start at zero */
        memset(s->A, 0, sizeof s->A); memset(s->B, 0, sizeof s->B); memset(s->C, 0, sizeof s->C);
        memset(s->D, 0, sizeof s->D); memset(s->x0, 0, sizeof s->x0); memset(s->x, 0, sizeof s->x);
    }
    s->h_disc = 0.0;
    return ST_OK;
}

static void output(SS *s)
{
    const size_t n = s->n, m = s->m;
    for (size_t i = 0; i < s->r; i++) {
        double acc = 0.0;
        for (size_t j = 0; j < n; j++) acc += s->C[i * n + j] * s->x[j];
        for (size_t j = 0; j < m; j++) acc += s->D[i * m + j] * s->u[j];
        s->y[i] = acc;
    }
}

int model_array_float64(Instance *inst, unsigned vr, int writing, double **p, size_t *n)
{
    SS *s = inst->state;
    const int before_init = inst->phase == PH_INSTANTIATED || inst->phase == PH_INIT;
    switch (vr) {
    case VR_U: *p = s->u; *n = s->m; return 1;
    case VR_Y:
        if (writing) break;
        output(s);
        *p = s->y; *n = s->r; return 1;
    case VR_X:
        if (writing) break;
        *p = s->x; *n = s->n; return 1;
    case VR_A: *p = s->A; *n = s->n * s->n; break;
    case VR_B: *p = s->B; *n = s->n * s->m; break;
    case VR_C: *p = s->C; *n = s->r * s->n; break;
    case VR_D: *p = s->D; *n = s->r * s->m; break;
    case VR_X0: *p = s->x0; *n = s->n; break;
    default: return 0;   /* time: a scalar */
    }
    if (!writing) return 1;
    if (vr == VR_Y || vr == VR_X || !before_init || s->configuring) {
        fmu_fail(inst, "fmi3SetFloat64: value reference %u cannot be set %s", vr,
                 s->configuring ? "in Configuration Mode (only n, m, r)" : "now (a fixed parameter or an output)");
        return -1;
    }
    s->h_disc = 0.0;   /* A or B may change: discretize again at the next step */
    return 1;
}

Status model_get_float64(Instance *inst, unsigned vr, double *v)
{
    if (vr == VR_TIME) { *v = inst->time; return ST_OK; }
    return fmu_fail(inst, "getFloat64: unknown value reference %u", vr);
}

Status model_set_float64(Instance *inst, unsigned vr, double v)
{
    (void)v;
    return fmu_fail(inst, "setFloat64: value reference %u cannot be set", vr);
}

Status model_get_int32(Instance *inst, unsigned vr, int32_t *v)
{
    (void)v;
    return fmu_fail(inst, "getInt32: unknown value reference %u", vr);
}

Status model_set_int32(Instance *inst, unsigned vr, int32_t v)
{
    (void)v;
    return fmu_fail(inst, "setInt32: unknown value reference %u", vr);
}

static uint64_t *structural(SS *s, unsigned vr)
{
    return vr == VR_N ? &s->n : vr == VR_M ? &s->m : vr == VR_R ? &s->r : NULL;
}

Status model_get_typed(Instance *inst, VarType type, unsigned vr, void *value)
{
    uint64_t *q = type == VT_UINT64 ? structural(inst->state, vr) : NULL;
    if (!q) return fmu_fail(inst, "get: value reference %u is not a variable of type %d", vr, (int)type);
    *(uint64_t *)value = *q;
    return ST_OK;
}

Status model_set_typed(Instance *inst, VarType type, unsigned vr, const void *value)
{
    SS *s = inst->state;
    uint64_t *q = type == VT_UINT64 ? structural(s, vr) : NULL;
    if (!q) return fmu_fail(inst, "set: value reference %u is not a variable of type %d", vr, (int)type);
    if (!s->configuring)
        return fmu_fail(inst, "fmi3SetUInt64: structural parameter %u is set in Configuration Mode only", vr);
    *q = *(const uint64_t *)value;
    return ST_OK;
}

Status model_exit_init(Instance *inst)
{
    SS *s = inst->state;
    memcpy(s->x, s->x0, sizeof(double) * s->n);
    s->h_disc = 0.0;
    return ST_OK;
}

/* Ad, Bd of the step h: the top rows of expm([[A h, B h], [0, 0]]) */
static Status discretize(Instance *inst, double h)
{
    SS *s = inst->state;
    Scratch *w = inst->cache;
    const int n = (int)s->n, m = (int)s->m, N = n + m;
    memset(w->M, 0, sizeof(double) * (size_t)N * N);
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) w->M[i * N + j] = s->A[i * n + j] * h;
        for (int j = 0; j < m; j++) w->M[i * N + n + j] = s->B[i * m + j] * h;
    }
    if (expm_pade13(N, w->M, w->E, w->work, w->ipiv) != 0)
        return fmu_fail(inst, "doStep: the matrix exponential of [[A, B], [0, 0]] h (h = %g s) is not finite", h);
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) s->Ad[i * n + j] = w->E[i * N + j];
        for (int j = 0; j < m; j++) s->Bd[i * m + j] = w->E[i * N + n + j];
    }
    s->h_disc = h;
    return ST_OK;
}

Status model_do_step(Instance *inst, double h)
{
    SS *s = inst->state;
    /* a master stepping t_{k+1} - t_k in floating point passes h within a few ulps of its step: the
     * same step for the discretization (bit-identical runs whichever master rounds t how) */
    if (!(fabs(h - s->h_disc) <= 1e-9 * h) && discretize(inst, h) != ST_OK) return ST_ERROR;
    const size_t n = s->n, m = s->m;
    double xn[ARRAY_SS_NMAX];
    for (size_t i = 0; i < n; i++) {
        double acc = 0.0;
        for (size_t j = 0; j < n; j++) acc += s->Ad[i * n + j] * s->x[j];
        for (size_t j = 0; j < m; j++) acc += s->Bd[i * m + j] * s->u[j];
        xn[i] = acc;
    }
    memcpy(s->x, xn, sizeof(double) * n);
    return ST_OK;
}

void model_get_x(Instance *inst, double x[]) { (void)inst; (void)x; }
void model_set_x(Instance *inst, const double x[]) { (void)inst; (void)x; }
void model_get_dx(Instance *inst, double dx[]) { (void)inst; (void)dx; }
void model_get_nominals(double x[]) { (void)x; }
