/* fmu_common.h - the FMI-version-independent core shared by all our FMUs.
 *
 * Layering: fmi2_wrapper.c / fmi3_wrapper.c (one thin layer per FMI version)
 * -> fmu_common.c (instance life cycle, time keeping, checks, FMU state)
 * -> one model file (lti_model.c or disturbance.c) implementing the model_*
 * interface below.  The status codes match fmi2Status and fmi3Status 1:1.
 * Only the model file and the generated fmu_config.c differ between FMUs, so
 * the wrappers and this core are compiled once per FMI version and reused.
 */
#ifndef FMU_COMMON_H
#define FMU_COMMON_H

#include <stddef.h>
#include <stdint.h>

typedef enum { ST_OK = 0, ST_WARNING = 1, ST_DISCARD = 2, ST_ERROR = 3, ST_FATAL = 4 } Status;

typedef enum {
    PH_INSTANTIATED, PH_INIT, PH_STEP, PH_EVENT, PH_CONTINUOUS, PH_TERMINATED, PH_ERROR
} Phase;

typedef struct Instance Instance;
typedef void (*AnyFn)(void);   /* a master callback, stored type-erased */

/* Forwards one finished message to the master's logger (version specific). */
typedef void (*LogBridge)(const Instance *inst, Status status, const char *category, const char *message);

struct Instance {
    char *name;
    LogBridge bridge;
    AnyFn logger;        /* the master's callback, cast back by the bridge */
    void *env;           /* componentEnvironment / instanceEnvironment */
    int logging_on;
    int is_me;           /* instantiated for Model Exchange */
    Phase phase;
    double time;         /* the FMU's current time */
    void *state;         /* model state: plain data of model_state_size() bytes */
    void *cache;         /* derived data that is not part of the FMU state */
    int terminate;       /* Co-Simulation: the model asks to end the simulation (doStep reports it) */
    double tolerance;    /* the master's relative tolerance (fmi2SetupExperiment / fmi3EnterInitializationMode),
                          * 0 when it defined none */
};

/* ---- identity of this build, from the generated fmu_config.c ---- */
extern const char fmu_guid[];        /* GUID / instantiationToken of the modelDescription.xml */
extern const char fmu_identifier[];  /* modelIdentifier */
extern const int fmu_is_me;          /* 1: Model Exchange build, 0: Co-Simulation build */

/* ---- services of fmu_common.c, called by the wrappers ---- */
Instance *fmu_instantiate(const char *name, const char *token, int is_me, LogBridge bridge,
                          AnyFn logger, void *env, int logging_on);
void fmu_free(Instance *inst);
void fmu_log(const Instance *inst, Status status, const char *category, const char *fmt, ...);
Status fmu_fail(Instance *inst, const char *fmt, ...);
Status fmu_check_phase(Instance *inst, const char *fname, unsigned allowed_mask);
#define PHASES(...) fmu_mask(__VA_ARGS__, -1)
unsigned fmu_mask(int first, ...);
Status fmu_reset(Instance *inst);
Status fmu_enter_init(Instance *inst, double start_time);
Status fmu_exit_init(Instance *inst);
Status fmu_terminate(Instance *inst);
Status fmu_enter_event_mode(Instance *inst, const char *fname);
Status fmu_enter_continuous_mode(Instance *inst, const char *fname);
Status fmu_completed_integrator_step(Instance *inst, const char *fname, int *enter_event, int *terminate);
Status fmu_do_step(Instance *inst, double t, double h);
Status fmu_get_float64(Instance *inst, const unsigned vr[], size_t n, double v[]);
Status fmu_set_float64(Instance *inst, const unsigned vr[], size_t n, const double v[]);
Status fmu_get_int32(Instance *inst, const unsigned vr[], size_t n, int32_t v[]);
Status fmu_set_int32(Instance *inst, const unsigned vr[], size_t n, const int32_t v[]);
/* Variables of the other FMI types (FMI 3 Float32, Int8..UInt64, Boolean, String; FMI 2 Boolean and
 * String): v is an array of the type's C representation (bool for VT_BOOL, const char * for VT_STRING). */
typedef enum {
    VT_FLOAT32, VT_INT8, VT_UINT8, VT_INT16, VT_UINT16, VT_UINT32, VT_INT64, VT_UINT64, VT_BOOL, VT_STRING,
    VT_BINARY
} VarType;
/* One FMI 3 Binary value (VT_BINARY): the bytes and their count.  A got value must stay valid until
 * the next call into the instance, as fmi3GetBinary requires; a set value is copied by the model. */
typedef struct {
    const uint8_t *data;
    size_t size;
} BinaryValue;
Status fmu_get_typed(Instance *inst, VarType type, const unsigned vr[], size_t n, void *v);
Status fmu_set_typed(Instance *inst, VarType type, const unsigned vr[], size_t n, const void *v);
Status fmu_get_state(Instance *inst, void **saved);
Status fmu_set_state(Instance *inst, const void *saved);
Status fmu_free_state(Instance *inst, void **saved);
size_t fmu_serialized_size(void);
Status fmu_serialize(Instance *inst, const void *saved, char *buf, size_t size);
Status fmu_deserialize(Instance *inst, const char *buf, size_t size, void **saved);
/* Model Exchange */
Status fmu_set_time(Instance *inst, double t);
Status fmu_get_x(Instance *inst, double x[], size_t nx);
Status fmu_set_x(Instance *inst, const double x[], size_t nx);
Status fmu_get_dx(Instance *inst, double dx[], size_t nx);
Status fmu_get_nominals(Instance *inst, double x[], size_t nx);
Status fmu_check_nx(Instance *inst, const char *fname, size_t nx);
/* Events (Model Exchange): the eventInfo of fmi2NewDiscreteStates / the out-arguments of
 * fmi3UpdateDiscreteStates, in one version-independent struct (all zero = nothing happened). */
typedef struct {
    int discrete_states_need_update;  /* newDiscreteStatesNeeded / discreteStatesNeedUpdate */
    int terminate;                    /* terminateSimulation */
    int nominals_changed;             /* nominalsOfContinuousStatesChanged */
    int values_changed;               /* valuesOfContinuousStatesChanged */
    int next_event_time_defined;
    double next_event_time;
} EventInfo;
Status fmu_get_z(Instance *inst, double z[], size_t nz);
Status fmu_update_discrete(Instance *inst, const char *fname, EventInfo *info);

/* ---- the model interface, implemented once per model ---- */
size_t model_state_size(void);
size_t model_cache_size(void);
void model_reset(Instance *inst);                        /* start values into inst->state */
Status model_get_float64(Instance *inst, unsigned vr, double *v);
Status model_set_float64(Instance *inst, unsigned vr, double v);
Status model_get_int32(Instance *inst, unsigned vr, int32_t *v);
Status model_set_int32(Instance *inst, unsigned vr, int32_t v);  /* weak default: refuses */
/* Optional (weak defaults in fmu_common.c refuse every value reference): one value of another type;
 * *value is the type's C representation; a string stays owned by the model until its next call. */
Status model_get_typed(Instance *inst, VarType type, unsigned vr, void *value);
Status model_set_typed(Instance *inst, VarType type, unsigned vr, const void *value);
Status model_do_step(Instance *inst, double h);         /* state at inst->time -> inst->time + h
                                                           * (weak default: refused, for ME-only models) */
Status model_exit_init(Instance *inst);                  /* parameters are final: set up what depends on them */
size_t model_nx(void);                                   /* continuous states (Model Exchange) */
void model_get_x(Instance *inst, double x[]);
void model_set_x(Instance *inst, const double x[]);
void model_get_dx(Instance *inst, double dx[]);
void model_get_nominals(double x[]);                      /* typical magnitudes of x (solver tolerances) */
/* Optional events (weak defaults in fmu_common.c: no event indicators, no time or step events, so
 * the existing models are unchanged).  model_update_discrete runs in event mode at inst->time (also
 * right after initialization) with *info zeroed; model_completed_step after each integrator step. */
size_t model_nz(void);                                    /* event indicators */
void model_get_z(Instance *inst, double z[]);
Status model_update_discrete(Instance *inst, EventInfo *info);
void model_completed_step(Instance *inst, int *enter_event, int *terminate);

#endif
