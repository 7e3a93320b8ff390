/* The step executor (cosim.engine.step.native): a contiguous run of FMU operations in one foreign call.
 *
 * The compiled step plan (cosim/engine/step/plan.py) hands each run as an array of op_t: the FMU's own
 * fmi2SetReal / fmi2GetReal / fmi2DoStep (FMI 3: fmi3SetFloat64 / fmi3GetFloat64 / fmi3DoStep)
 * function pointer (or the setter/getter of another type: fmi2GetInteger/Boolean/String, fmi3GetInt8
 * ... fmi3GetString share the call shape (instance, vr, nvr, values[, nValues]), so SET and GET run
 * them with vals pointing to a buffer of the type; fmi3GetBinary / fmi3SetBinary take a value-size array
 * as well: GETB3 / SETB3, vals an array of byte pointers), its instance, the value references and the value buffer.  Every status is
 * checked, and the outputs of a get marked check_finite are tested for NaN/inf, in the same
 * order as the Python loop did; the first failure stops the run and is reported by op index.
 */
#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define EXPORT __attribute__((visibility("default")))

enum { SET2 = 0, GET2 = 1, DO2 = 2, SET3 = 3, GET3 = 4, DO3 = 5, SETB3 = 6, GETB3 = 7 };
enum { FAIL_STATUS = 0, FAIL_NONFINITE = 1, FAIL_TERMINATE = 2 };
/* check_finite: 1 = the values are doubles, FINITE_FLOAT32 = floats (fmi3GetFloat32) */
enum { FINITE_FLOAT32 = 2 };

typedef int (*set2_t)(void *, const unsigned int *, size_t, const double *);
typedef int (*get2_t)(void *, const unsigned int *, size_t, double *);
typedef int (*do2_t)(void *, double, double, int);
typedef int (*set3_t)(void *, const uint32_t *, size_t, const double *, size_t);
typedef int (*get3_t)(void *, const uint32_t *, size_t, double *, size_t);
typedef int (*do3_t)(void *, double, double, bool, bool *, bool *, bool *, double *);
typedef int (*setb3_t)(void *, const uint32_t *, size_t, const size_t *, const void *const *, size_t);
typedef int (*getb3_t)(void *, const uint32_t *, size_t, size_t *, const void **, size_t);

typedef struct {
    int kind;          /* SET2 ... GETB3 */
    int check_finite;  /* GET*: fail if an output is NaN or infinite (1: doubles, FINITE_FLOAT32: floats) */
    void *fn;          /* the FMU's function */
    void *inst;        /* its instance handle */
    const void *vr;    /* value references (unsigned int for FMI 2, uint32_t for FMI 3) */
    size_t n;          /* number of values */
    double *vals;      /* SET: values to push; GET: where the outputs go */
    bool *out3;        /* DO3: eventHandlingNeeded, terminateSimulation, earlyReturn */
    double *last3;     /* DO3: lastSuccessfulTime */
    double hop;        /* DO*: the FMU's own step if > 0 (a component step), else the run's h */
    int nsub;          /* DO*: sub-steps of hop per call (a step finer than the master's), 1 if < 2 */
    size_t nvr;        /* SET3/GET3: number of value references (n values: an array's reference moves all
                          its elements) */
    size_t *sizes;     /* SETB3 / GETB3: the values' sizes in bytes */
} op_t;

/* One run: a single pointer argument, because ctypes' per-argument conversion costs more than
 * the call itself (~0.9 us for five converted arguments, ~0.16 us for one unconverted pointer). */
typedef struct {
    const op_t *ops;
    int n;
    const double *th;  /* the communication point t and step h, shared by the plan's runs */
    int *info;         /* on failure: FMI status, reason, index of the non-finite value */
} run_t;

/* Run ops[0..n-1] at t = th[0] with step h = th[1].  Returns -1 if all succeeded, else the
 * index of the failing op with info[0] = its FMI status and info[1] = FAIL_STATUS (status > Warning),
 * FAIL_NONFINITE (info[2] = index of the first non-finite value) or FAIL_TERMINATE (fmi3DoStep asked
 * to terminate the simulation). */
EXPORT int cosim_run_ops(const run_t *r) {
    const op_t *ops = r->ops;
    const int n = r->n;
    const double t = r->th[0], h = r->th[1];
    int *info = r->info;
    for (int k = 0; k < n; k++) {
        const op_t *o = &ops[k];
        int s = 0;
        switch (o->kind) {
        case SET2: s = ((set2_t)o->fn)(o->inst, o->vr, o->n, o->vals); break;
        case GET2: s = ((get2_t)o->fn)(o->inst, o->vr, o->n, o->vals); break;
        case DO2: case DO3: {
            /* a component step: hop instead of h, nsub sub-steps at t + j hop with the inputs held */
            const double hh = o->hop > 0 ? o->hop : h;
            const int ns = o->nsub > 1 ? o->nsub : 1;
            for (int j = 0; j < ns && s <= 1; j++) {
                const double tj = t + j * hh;
                if (o->kind == DO2) {
                    s = ((do2_t)o->fn)(o->inst, tj, hh, 1);
                } else {
                    s = ((do3_t)o->fn)(o->inst, tj, hh, true, &o->out3[0], &o->out3[1], &o->out3[2], o->last3);
                    if (o->out3[1]) break;
                }
            }
            break;
        }
        case SET3: s = ((set3_t)o->fn)(o->inst, o->vr, o->nvr, o->vals, o->n); break;
        case GET3: s = ((get3_t)o->fn)(o->inst, o->vr, o->nvr, o->vals, o->n); break;
        case SETB3:
            s = ((setb3_t)o->fn)(o->inst, o->vr, o->n, o->sizes, (const void *const *)(void *)o->vals, o->n);
            break;
        case GETB3: s = ((getb3_t)o->fn)(o->inst, o->vr, o->n, o->sizes, (const void **)(void *)o->vals, o->n); break;
        default: s = 4; break;
        }
        info[0] = s;
        if (s > 1) {
            info[1] = FAIL_STATUS;
            return k;
        }
        if (o->kind == DO3 && o->out3[1]) {
            info[1] = FAIL_TERMINATE;
            return k;
        }
        if (o->check_finite == FINITE_FLOAT32) {
            const float *v = (const float *)(const void *)o->vals;
            for (size_t j = 0; j < o->n; j++) {
                if (!isfinite(v[j])) {
                    info[1] = FAIL_NONFINITE;
                    info[2] = (int)j;
                    return k;
                }
            }
        } else if (o->check_finite) {
            for (size_t j = 0; j < o->n; j++) {
                if (!isfinite(o->vals[j])) {
                    info[1] = FAIL_NONFINITE;
                    info[2] = (int)j;
                    return k;
                }
            }
        }
    }
    return -1;
}
