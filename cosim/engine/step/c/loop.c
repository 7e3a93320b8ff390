/* The native run loop: k communication steps of a compiled step plan in one foreign call.
 *
 * cosim/engine/step/native_loop.py lowers the typed instructions of the step plan (cosim/engine/step/plan.py,
 * cosim/engine/step/instructions.py), in their order, into the instructions below; this loop executes them for steps
 * n0 .. n1 - 1 exactly as the Python loop would: t = t0 + n h, the same executor runs for the FMUs'
 * calls (cosim_run_ops of exec.c, through its address), the same arithmetic for connections
 * (factor * x + offset), Sum/Gain/Delay blocks and recording, the controllers' C law and the
 * vector blocks (native_block()) through their own functions.  It returns at n1 or at the first failing executor run (which op, in
 * loop_t.fail_k/fail_j; the Python side raises the same error the Python loop raises).
 *
 * Crash attribution: before each call into a component, its index goes to *where (a shared map
 * of a file in the run folder), so a process killed inside native code still names it.
 */
#include <stddef.h>
#include <stdint.h>

#define EXPORT __attribute__((visibility("default")))

enum {
    I_MOVE = 0,    /* *dst = value(src) */
    I_REC = 1,     /* dst[r] = value(src) */
    I_REC_T = 2,   /* dst[r] = t */
    I_RINC = 3,    /* r += 1 */
    I_EXEC = 4,    /* executor run a (run_t* p, cosim_run_ops q) */
    I_COUT = 5,    /* *dst = out(handle, t) */
    I_CUPD = 6,    /* upd(handle, value(src)) */
    I_SUM = 7,     /* *dst = sum_j signs[j] * src[j], j < a, from 0.0 */
    I_GAIN = 8,    /* *dst = f * src[0] */
    I_NOP = 9,
    I_IF_N = 10,   /* at step 0, skip the next a instructions (the Jacobi exchange of plan.py) */
    I_VOUT = 11,   /* vout(handle, t, dst): a vector block's outputs */
    I_VUPD = 12,   /* vupd(handle, src): a vector block's update from its inputs */
    I_PACE = 13    /* pace(p, n): wait for step n's wall-clock deadline (c/pace.c, [run] realtime) */
};
enum { HAS_FACTOR = 1, HAS_OFFSET = 2, IS_CONST = 4 };

typedef struct {
    int32_t kind;
    int32_t comp;        /* component called (crash attribution), -1: none */
    int32_t a;           /* executor run index / number of Sum inputs */
    int32_t flags;
    double f, o;         /* factor, offset (or the constant) */
    double *dst;
    const double *src;
    void *p, *q;         /* run_t* and cosim_run_ops; out/upd function and handle; Sum signs */
} ins_t;

typedef int (*run_ops_t)(const void *run);
typedef double (*out_t)(void *handle, double t);
typedef void (*upd_t)(void *handle, double x);
typedef void (*vout_t)(void *handle, double t, double *y);
typedef void (*vupd_t)(void *handle, const double *u);
typedef void (*pace_fn_t)(void *state, int64_t n);

typedef struct {
    const ins_t *part[4];   /* body, record, delays, doSteps */
    int32_t count[4];
    double t0, h;
    int64_t k;              /* record every k-th step */
    double *th;             /* the executor's communication point */
    int64_t n0, n1, r;      /* in: steps and rows; out: r */
    int64_t n;              /* out: the step reached (failing step) */
    int32_t fail_k, fail_j; /* out: failing executor run and op */
    int64_t *where;         /* component being called, -1 in between */
} loop_t;

static inline double value(const ins_t *x)
{
    if (x->flags & IS_CONST) return x->o;
    double v = *x->src;
    if (x->flags & HAS_FACTOR) v = x->f * v;
    if (x->flags & HAS_OFFSET) v = v + x->o;
    return v;
}

/* Run one part of the step; returns 0, or 1 after an executor failure (L->fail_*). */
static int part(loop_t *L, int which, int64_t n, double t, int64_t *r)
{
    const ins_t *x = L->part[which];
    const int32_t m = L->count[which];
    for (int32_t i = 0; i < m; i++, x++) {
        switch (x->kind) {
        case I_MOVE: *x->dst = value(x); break;
        case I_REC: x->dst[*r] = value(x); break;
        case I_REC_T: x->dst[*r] = t; break;
        case I_RINC: (*r)++; break;
        case I_EXEC: {
            *L->where = x->comp;
            const int s = ((run_ops_t)x->q)(x->p);
            if (s >= 0) {
                L->fail_k = x->a;
                L->fail_j = s;
                return 1;
            }
            break;
        }
        case I_COUT: *L->where = x->comp; *x->dst = ((out_t)x->p)(x->q, t); break;
        case I_CUPD: *L->where = x->comp; ((upd_t)x->p)(x->q, value(x)); break;
        case I_VOUT: *L->where = x->comp; ((vout_t)x->p)(x->q, t, x->dst); break;
        case I_VUPD: *L->where = x->comp; ((vupd_t)x->p)(x->q, x->src); break;
        case I_PACE: ((pace_fn_t)x->q)(x->p, n); break;
        case I_SUM: {
            const double *signs = x->p;
            double acc = 0.0;
            for (int32_t j = 0; j < x->a; j++) acc += signs[j] * x->src[j];
            *x->dst = acc;
            break;
        }
        case I_GAIN: *x->dst = x->f * x->src[0]; break;
        case I_IF_N:
            if (n == 0) {
                i += x->a;
                x += x->a;
            }
            break;
        default: break;
        }
    }
    return 0;
}

/* Steps n0 .. n1 - 1.  Returns 0 (L->r: rows after them) or 1 (failure at step L->n, L->r rows). */
EXPORT int cosim_native_steps(loop_t *L)
{
    int64_t r = L->r;
    for (int64_t n = L->n0; n < L->n1; n++) {
        const double t = L->t0 + (double)n * L->h;
        L->th[0] = t;
        if (part(L, 0, n, t, &r) || (n % L->k == 0 && part(L, 1, n, t, &r)) || part(L, 2, n, t, &r)
            || part(L, 3, n, t, &r)) {
            L->n = n;
            L->r = r;
            *L->where = -1;
            return 1;
        }
    }
    L->n = L->n1;
    L->r = r;
    *L->where = -1;
    return 0;
}

/* The final point n0 (outputs and record, no doStep). */
EXPORT int cosim_native_final(loop_t *L)
{
    int64_t r = L->r;
    const double t = L->t0 + (double)L->n0 * L->h;
    L->th[0] = t;
    L->n = L->n0;
    const int failed = part(L, 0, L->n0, t, &r) || part(L, 1, L->n0, t, &r);
    L->r = r;
    *L->where = -1;
    return failed;
}
