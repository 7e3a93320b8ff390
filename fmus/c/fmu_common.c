/* fmu_common.c - instance life cycle, time keeping, argument checks and FMU
 * state handling shared by the FMI 2.0 and FMI 3.0 wrappers of all models. */
#include "fmu_common.h"

#include <stdbool.h>

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* A saved FMU state: the instance's time and phase, then the model's plain-data state. */
typedef struct {
    uint64_t magic;
    double time;
    int32_t phase;
    int32_t pad;
} SavedHeader;

#define STATE_MAGIC 0x464d5553544154ULL /* "FMUSTAT" */

static void vlog(const Instance *inst, Status status, const char *category, const char *fmt, va_list ap)
{
    char buf[1024];
    if (!inst || !inst->bridge) return;
    /* Errors are always reported; everything else only with debug logging on. */
    if (status < ST_ERROR && !inst->logging_on) return;
    vsnprintf(buf, sizeof buf, fmt, ap);
    inst->bridge(inst, status, category, buf);
}

void fmu_log(const Instance *inst, Status status, const char *category, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vlog(inst, status, category, fmt, ap);
    va_end(ap);
}

Status fmu_fail(Instance *inst, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vlog(inst, ST_ERROR, "logStatusError", fmt, ap);
    va_end(ap);
    if (inst) inst->phase = PH_ERROR;
    return ST_ERROR;
}

unsigned fmu_mask(int first, ...)
{
    unsigned mask = 0;
    va_list ap;
    va_start(ap, first);
    for (int p = first; p >= 0; p = va_arg(ap, int)) mask |= 1u << p;
    va_end(ap);
    return mask;
}

static const char *phase_name(Phase p)
{
    static const char *names[] = {"instantiated", "initialization mode", "step mode", "event mode",
                                  "continuous-time mode", "terminated", "error"};
    return names[p];
}

Status fmu_check_phase(Instance *inst, const char *fname, unsigned allowed_mask)
{
    if (!inst) return ST_ERROR;
    if (allowed_mask & (1u << inst->phase)) return ST_OK;
    if (inst->phase == PH_ERROR)
        return fmu_fail(inst, "%s: the instance is in the error state after an earlier error; "
                              "call reset or restore a saved FMU state", fname);
    return fmu_fail(inst, "%s: not allowed in %s", fname, phase_name(inst->phase));
}

Instance *fmu_instantiate(const char *name, const char *token, int is_me, LogBridge bridge,
                          AnyFn logger, void *env, int logging_on)
{
    Instance tmp = {0};
    tmp.name = (char *)(name ? name : "?");
    tmp.bridge = bridge;
    tmp.logger = logger;
    tmp.env = env;
    if (!token || strcmp(token, fmu_guid) != 0) {
        fmu_log(&tmp, ST_ERROR, "logStatusError",
                "instantiate: the GUID/instantiationToken '%s' does not match %s (expected '%s'): "
                "the modelDescription.xml and the binary are from different builds",
                token ? token : "(null)", fmu_identifier, fmu_guid);
        return NULL;
    }
    if (is_me && model_nx() == 0) {
        fmu_log(&tmp, ST_ERROR, "logStatusError", "instantiate: %s has no Model Exchange interface", fmu_identifier);
        return NULL;
    }
    Instance *inst = calloc(1, sizeof *inst);
    if (!inst) return NULL;
    inst->name = malloc(strlen(tmp.name) + 1);
    inst->state = calloc(1, model_state_size());
    inst->cache = calloc(1, model_cache_size() ? model_cache_size() : 1);
    if (!inst->name || !inst->state || !inst->cache) {
        free(inst->name); free(inst->state); free(inst->cache); free(inst);
        fmu_log(&tmp, ST_ERROR, "logStatusError", "instantiate: out of memory");
        return NULL;
    }
    strcpy(inst->name, tmp.name);
    inst->bridge = bridge;
    inst->logger = logger;
    inst->env = env;
    inst->logging_on = logging_on;
    inst->is_me = is_me;
    inst->phase = PH_INSTANTIATED;
    inst->time = 0.0;
    model_reset(inst);
    return inst;
}

void fmu_free(Instance *inst)
{
    if (!inst) return;
    free(inst->name);
    free(inst->state);
    free(inst->cache);
    free(inst);
}

Status fmu_reset(Instance *inst)
{
    if (!inst) return ST_ERROR;
    inst->phase = PH_INSTANTIATED;
    inst->time = 0.0;
    inst->terminate = 0;
    inst->tolerance = 0.0;
    model_reset(inst);   /* the cache stays valid: it depends on the model only */
    return ST_OK;
}

Status fmu_enter_init(Instance *inst, double start_time)
{
    if (fmu_check_phase(inst, "enterInitializationMode", PHASES(PH_INSTANTIATED))) return ST_ERROR;
    if (!isfinite(start_time)) return fmu_fail(inst, "enterInitializationMode: startTime is not finite");
    inst->time = start_time;
    inst->phase = PH_INIT;
    return ST_OK;
}

Status fmu_exit_init(Instance *inst)
{
    if (fmu_check_phase(inst, "exitInitializationMode", PHASES(PH_INIT))) return ST_ERROR;
    Status s = model_exit_init(inst);
    if (s >= ST_ERROR) return s;
    inst->phase = inst->is_me ? PH_EVENT : PH_STEP;
    return ST_OK;
}

Status fmu_terminate(Instance *inst)
{
    if (fmu_check_phase(inst, "terminate", PHASES(PH_STEP, PH_EVENT, PH_CONTINUOUS))) return ST_ERROR;
    inst->phase = PH_TERMINATED;
    return ST_OK;
}

Status fmu_enter_event_mode(Instance *inst, const char *fname)
{
    if (fmu_check_phase(inst, fname, PHASES(PH_STEP, PH_EVENT, PH_CONTINUOUS))) return ST_ERROR;
    inst->phase = PH_EVENT;
    return ST_OK;
}

Status fmu_enter_continuous_mode(Instance *inst, const char *fname)
{
    if (fmu_check_phase(inst, fname, PHASES(PH_EVENT))) return ST_ERROR;
    inst->phase = PH_CONTINUOUS;
    return ST_OK;
}

/* A model without step events never asks the integrator to stop (the weak default below). */
Status fmu_completed_integrator_step(Instance *inst, const char *fname, int *enter_event, int *terminate)
{
    if (fmu_check_phase(inst, fname, PHASES(PH_CONTINUOUS))) return ST_ERROR;
    *enter_event = 0;
    *terminate = 0;
    model_completed_step(inst, enter_event, terminate);
    return ST_OK;
}

Status fmu_do_step(Instance *inst, double t, double h)
{
    if (fmu_check_phase(inst, "doStep", PHASES(PH_STEP))) return ST_ERROR;
    if (!isfinite(t) || !isfinite(h))
        return fmu_fail(inst, "doStep: currentCommunicationPoint=%g and communicationStepSize=%g must be finite", t, h);
    if (h <= 0.0)
        return fmu_fail(inst, "doStep: communicationStepSize=%g must be > 0", h);
    /* The master's time and ours may differ by accumulated rounding only. */
    double tol = 1e-9 * fmax(1.0, fabs(t)) + 1e-6 * h;
    if (fabs(t - inst->time) > tol)
        return fmu_fail(inst, "doStep: currentCommunicationPoint=%.17g does not match the FMU's time %.17g "
                              "(a skipped or repeated step? restore a saved FMU state to go back)", t, inst->time);
    inst->time = t;
    Status s = model_do_step(inst, h);
    if (s >= ST_ERROR) return s;
    inst->time = t + h;
    return s;
}

/* Reading stays allowed after an error (for diagnostics and for recording what was
 * simulated so far): a failed call never leaves the model state half-updated. */
Status fmu_get_float64(Instance *inst, const unsigned vr[], size_t n, double v[])
{
    if (!inst) return ST_ERROR;
    for (size_t i = 0; i < n; i++)
        if (model_get_float64(inst, vr[i], &v[i]) >= ST_ERROR) return ST_ERROR;
    return ST_OK;
}

Status fmu_set_float64(Instance *inst, const unsigned vr[], size_t n, const double v[])
{
    if (fmu_check_phase(inst, "setReal",
                        PHASES(PH_INSTANTIATED, PH_INIT, PH_STEP, PH_EVENT, PH_CONTINUOUS))) return ST_ERROR;
    for (size_t i = 0; i < n; i++) {
        if (!isfinite(v[i]))
            return fmu_fail(inst, "setReal: value reference %u: value %g is not finite", vr[i], v[i]);
        if (model_set_float64(inst, vr[i], v[i]) >= ST_ERROR) return ST_ERROR;
    }
    return ST_OK;
}

Status fmu_get_int32(Instance *inst, const unsigned vr[], size_t n, int32_t v[])
{
    if (!inst) return ST_ERROR;
    for (size_t i = 0; i < n; i++)
        if (model_get_int32(inst, vr[i], &v[i]) >= ST_ERROR) return ST_ERROR;
    return ST_OK;
}

Status fmu_set_int32(Instance *inst, const unsigned vr[], size_t n, const int32_t v[])
{
    if (fmu_check_phase(inst, "setInteger",
                        PHASES(PH_INSTANTIATED, PH_INIT, PH_STEP, PH_EVENT, PH_CONTINUOUS))) return ST_ERROR;
    for (size_t i = 0; i < n; i++)
        if (model_set_int32(inst, vr[i], v[i]) >= ST_ERROR) return ST_ERROR;
    return ST_OK;
}

static const char *const TYPE_NAMES[] = {"Float32", "Int8", "UInt8", "Int16", "UInt16", "UInt32", "Int64",
                                         "UInt64", "Boolean", "String", "Binary"};
static const size_t TYPE_SIZES[] = {sizeof(float), 1, 1, 2, 2, 4, 8, 8, sizeof(bool), sizeof(const char *),
                                    sizeof(BinaryValue)};

__attribute__((weak)) Status model_get_typed(Instance *inst, VarType type, unsigned vr, void *value)
{
    (void)value;
    return fmu_fail(inst, "get%s: no %s variable with value reference %u", TYPE_NAMES[type], TYPE_NAMES[type], vr);
}

__attribute__((weak)) Status model_set_typed(Instance *inst, VarType type, unsigned vr, const void *value)
{
    (void)value;
    return fmu_fail(inst, "set%s: no %s variable with value reference %u", TYPE_NAMES[type], TYPE_NAMES[type], vr);
}

Status fmu_get_typed(Instance *inst, VarType type, const unsigned vr[], size_t n, void *v)
{
    if (!inst) return ST_ERROR;
    char *p = v;
    for (size_t i = 0; i < n; i++)
        if (model_get_typed(inst, type, vr[i], p + i * TYPE_SIZES[type]) >= ST_ERROR) return ST_ERROR;
    return ST_OK;
}

Status fmu_set_typed(Instance *inst, VarType type, const unsigned vr[], size_t n, const void *v)
{
    if (fmu_check_phase(inst, "set", PHASES(PH_INSTANTIATED, PH_INIT, PH_STEP, PH_EVENT, PH_CONTINUOUS)))
        return ST_ERROR;
    const char *p = v;
    for (size_t i = 0; i < n; i++)
        if (model_set_typed(inst, type, vr[i], p + i * TYPE_SIZES[type]) >= ST_ERROR) return ST_ERROR;
    return ST_OK;
}

/* ---- FMU state: the model state is plain data, so a copy is a full snapshot ---- */

size_t fmu_serialized_size(void) { return sizeof(SavedHeader) + model_state_size(); }

Status fmu_get_state(Instance *inst, void **saved)
{
    if (!inst || !saved) return ST_ERROR;
    if (!*saved) *saved = malloc(fmu_serialized_size());
    if (!*saved) return fmu_fail(inst, "getFMUState: out of memory");
    SavedHeader hdr = {STATE_MAGIC, inst->time, (int32_t)inst->phase, 0};
    memcpy(*saved, &hdr, sizeof hdr);
    memcpy((char *)*saved + sizeof hdr, inst->state, model_state_size());
    return ST_OK;
}

Status fmu_set_state(Instance *inst, const void *saved)
{
    SavedHeader hdr;
    if (!inst) return ST_ERROR;
    if (!saved) return fmu_fail(inst, "setFMUState: the FMU state is NULL");
    memcpy(&hdr, saved, sizeof hdr);
    if (hdr.magic != STATE_MAGIC) return fmu_fail(inst, "setFMUState: not an FMU state of %s", fmu_identifier);
    inst->time = hdr.time;
    inst->phase = (Phase)hdr.phase;
    memcpy(inst->state, (const char *)saved + sizeof hdr, model_state_size());
    return ST_OK;
}

Status fmu_free_state(Instance *inst, void **saved)
{
    (void)inst;
    if (saved) { free(*saved); *saved = NULL; }
    return ST_OK;
}

Status fmu_serialize(Instance *inst, const void *saved, char *buf, size_t size)
{
    if (!saved || size < fmu_serialized_size())
        return fmu_fail(inst, "serializeFMUState: buffer of %zu bytes, need %zu", size, fmu_serialized_size());
    memcpy(buf, saved, fmu_serialized_size());
    return ST_OK;
}

Status fmu_deserialize(Instance *inst, const char *buf, size_t size, void **saved)
{
    SavedHeader hdr;
    if (!buf || size != fmu_serialized_size())
        return fmu_fail(inst, "deserializeFMUState: %zu bytes, expected %zu", size, fmu_serialized_size());
    memcpy(&hdr, buf, sizeof hdr);
    if (hdr.magic != STATE_MAGIC) return fmu_fail(inst, "deserializeFMUState: not an FMU state of %s", fmu_identifier);
    if (!*saved) *saved = malloc(size);
    if (!*saved) return fmu_fail(inst, "deserializeFMUState: out of memory");
    memcpy(*saved, buf, size);
    return ST_OK;
}

/* ---- Model Exchange ---- */

Status fmu_check_nx(Instance *inst, const char *fname, size_t nx)
{
    if (!inst) return ST_ERROR;
    if (!inst->is_me) return fmu_fail(inst, "%s: the instance is not a Model Exchange instance", fname);
    if (nx != model_nx()) return fmu_fail(inst, "%s: nx=%zu but the model has %zu states", fname, nx, model_nx());
    return ST_OK;
}

Status fmu_set_time(Instance *inst, double t)
{
    if (!inst) return ST_ERROR;
    if (!isfinite(t)) return fmu_fail(inst, "setTime: time %g is not finite", t);
    inst->time = t;
    return ST_OK;
}

Status fmu_get_x(Instance *inst, double x[], size_t nx)
{
    if (fmu_check_nx(inst, "getContinuousStates", nx)) return ST_ERROR;
    model_get_x(inst, x);
    return ST_OK;
}

Status fmu_set_x(Instance *inst, const double x[], size_t nx)
{
    if (fmu_check_nx(inst, "setContinuousStates", nx)) return ST_ERROR;
    for (size_t i = 0; i < nx; i++)
        if (!isfinite(x[i])) return fmu_fail(inst, "setContinuousStates: x[%zu] = %g is not finite", i, x[i]);
    model_set_x(inst, x);
    return ST_OK;
}

Status fmu_get_dx(Instance *inst, double dx[], size_t nx)
{
    if (fmu_check_nx(inst, "getDerivatives", nx)) return ST_ERROR;
    model_get_dx(inst, dx);
    return ST_OK;
}

Status fmu_get_nominals(Instance *inst, double x[], size_t nx)
{
    if (fmu_check_nx(inst, "getNominalsOfContinuousStates", nx)) return ST_ERROR;
    model_get_nominals(x);
    return ST_OK;
}

/* ---- weak defaults of the model interface: a Model-Exchange-only model has no doStep, a model
 * without settable Int32 variables refuses every value reference ---- */

__attribute__((weak)) Status model_do_step(Instance *inst, double h)
{
    (void)h;
    return fmu_fail(inst, "doStep: %s is a Model-Exchange model", fmu_identifier);
}

__attribute__((weak)) Status model_set_int32(Instance *inst, unsigned vr, int32_t v)
{
    (void)v;
    return fmu_fail(inst, "setInt32: no settable Int32 variable with value reference %u", vr);
}

/* ---- events: weak defaults for models without any (no indicators, no time or step events) ---- */

__attribute__((weak)) size_t model_nz(void) { return 0; }
__attribute__((weak)) void model_get_z(Instance *inst, double z[]) { (void)inst; (void)z; }

__attribute__((weak)) Status model_update_discrete(Instance *inst, EventInfo *info)
{
    (void)inst; (void)info;
    return ST_OK;
}

__attribute__((weak)) void model_completed_step(Instance *inst, int *enter_event, int *terminate)
{
    (void)inst; (void)enter_event; (void)terminate;
}

Status fmu_get_z(Instance *inst, double z[], size_t nz)
{
    if (!inst) return ST_ERROR;
    if (nz != model_nz())
        return fmu_fail(inst, "getEventIndicators: nz=%zu but the model has %zu event indicators", nz, model_nz());
    if (nz) model_get_z(inst, z);
    return ST_OK;
}

Status fmu_update_discrete(Instance *inst, const char *fname, EventInfo *info)
{
    if (fmu_check_phase(inst, fname, PHASES(PH_EVENT))) return ST_ERROR;
    memset(info, 0, sizeof *info);
    Status s = model_update_discrete(inst, info);
    if (s >= ST_ERROR) inst->phase = PH_ERROR;
    return s;
}
