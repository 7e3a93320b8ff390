/* fmi3_wrapper.c - the FMI 3.0 API (Co-Simulation and Model Exchange) as a
 * thin layer over fmu_common.c.  Model specifics live in the model file. */
#include "fmi3Functions.h"
#include "fmu_common.h"
#include "fmi3_arrays.h"

#include <math.h>
#include <stddef.h>

#define INST ((Instance *)instance)
#define RET(expr) return (fmi3Status)(expr)
#define VRS const fmi3ValueReference vr[], size_t nvr

static void bridge(const Instance *inst, Status status, const char *category, const char *message)
{
    fmi3LogMessageCallback log = (fmi3LogMessageCallback)inst->logger;
    if (log) log((fmi3InstanceEnvironment)inst->env, (fmi3Status)status, category, message);
}

static fmi3Status unsupported(fmi3Instance instance, const char *fname)
{
    RET(fmu_fail(INST, "%s is not supported by %s", fname, fmu_identifier));
}

/* Getters/setters of types our models do not have: fine for zero variables. */
#define NO_VARIABLES(fname) \
    do { (void)vr; if (nvr) return unsupported(instance, fname); return fmi3OK; } while (0)

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t n, const fmi3String c[])
{
    (void)n; (void)c;
    if (!instance) return fmi3Error;
    INST->logging_on = loggingOn;
    return fmi3OK;
}

static fmi3Instance instantiate(fmi3String name, fmi3String token, int is_me, fmi3Boolean loggingOn,
                                fmi3InstanceEnvironment env, fmi3LogMessageCallback log)
{
    if (is_me != fmu_is_me) {
        Instance probe = {0};
        probe.name = (char *)(name ? name : "?");
        probe.bridge = bridge;
        probe.logger = (AnyFn)log;
        probe.env = env;
        fmu_log(&probe, ST_ERROR, "logStatusError", "instantiate: this build of %s is for %s only",
                fmu_identifier, fmu_is_me ? "Model Exchange" : "Co-Simulation");
        return NULL;
    }
    return fmu_instantiate(name, token, is_me, bridge, (AnyFn)log, env, loggingOn);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)resourcePath; (void)visible;
    return instantiate(instanceName, instantiationToken, 1, loggingOn, instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)resourcePath; (void)visible; (void)eventModeUsed; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    return instantiate(instanceName, instantiationToken, 0, loggingOn, instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    Instance probe = {0};
    probe.name = (char *)(instanceName ? instanceName : "?");
    probe.bridge = bridge;
    probe.logger = (AnyFn)logMessage;
    probe.env = instanceEnvironment;
    fmu_log(&probe, ST_ERROR, "logStatusError",
            "fmi3InstantiateScheduledExecution: %s supports no Scheduled Execution", fmu_identifier);
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { fmu_free(INST); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    (void)stopTimeDefined; (void)stopTime;
    if (instance) INST->tolerance = toleranceDefined ? tolerance : 0.0;
    RET(fmu_enter_init(INST, startTime));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) { RET(fmu_exit_init(INST)); }

fmi3Status fmi3EnterEventMode(fmi3Instance instance) { RET(fmu_enter_event_mode(INST, "fmi3EnterEventMode")); }

fmi3Status fmi3Terminate(fmi3Instance instance) { RET(fmu_terminate(INST)); }
fmi3Status fmi3Reset(fmi3Instance instance) { RET(fmu_reset(INST)); }

/* Float64 values of vr[0..nvr-1] in order, an array variable contributing all its elements
 * (row-major): the model's arrays (fmi3_arrays.h) copied element by element, scalars as before. */
static fmi3Status float64_values(Instance *inst, const fmi3ValueReference vr[], size_t nvr, double *get,
                                 const double *set, size_t nValues)
{
    const char *fname = get ? "fmi3GetFloat64" : "fmi3SetFloat64";
    if (!inst) return fmi3Error;
    if (set && fmu_check_phase(inst, fname, PHASES(PH_INSTANTIATED, PH_INIT, PH_STEP, PH_EVENT, PH_CONTINUOUS)))
        return fmi3Error;
    size_t k = 0;
    for (size_t i = 0; i < nvr; i++) {
        double *p = NULL;
        size_t n = 1;
        int a = model_array_float64(inst, vr[i], set != NULL, &p, &n);
        if (a < 0) return fmi3Error;
        if (k + (a ? n : 1) > nValues)
            RET(fmu_fail(inst, "%s: nValues = %zu is less than the values of the %zu value references", fname,
                         nValues, nvr));
        if (!a) {
            Status s = get ? fmu_get_float64(inst, &vr[i], 1, &get[k]) : fmu_set_float64(inst, &vr[i], 1, &set[k]);
            if (s >= ST_ERROR) return (fmi3Status)s;
            k++;
            continue;
        }
        for (size_t j = 0; j < n; j++, k++) {
            if (get) {
                get[k] = p[j];
            } else if (!isfinite(set[k])) {
                RET(fmu_fail(inst, "%s: value reference %u element %zu: value %g is not finite", fname, vr[i],
                             j + 1, set[k]));
            } else {
                p[j] = set[k];
            }
        }
    }
    if (k != nValues)
        RET(fmu_fail(inst, "%s: nValues = %zu but the %zu value references have %zu values", fname, nValues,
                     nvr, k));
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, VRS, fmi3Float64 values[], size_t nValues)
{
    if (model_array_float64) return float64_values(INST, vr, nvr, values, NULL, nValues);
    RET(fmu_get_float64(INST, vr, nvr, values));
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, VRS, const fmi3Float64 values[], size_t nValues)
{
    if (model_array_float64) return float64_values(INST, vr, nvr, NULL, values, nValues);
    RET(fmu_set_float64(INST, vr, nvr, values));
}

fmi3Status fmi3GetInt32(fmi3Instance instance, VRS, fmi3Int32 values[], size_t nValues)
{
    (void)nValues;
    RET(fmu_get_int32(INST, vr, nvr, values));
}

fmi3Status fmi3SetInt32(fmi3Instance instance, VRS, const fmi3Int32 values[], size_t nValues)
{
    (void)nValues;
    RET(fmu_set_int32(INST, vr, nvr, values));
}

#define TYPED_GETTER(T, NAME, VT) \
    fmi3Status NAME(fmi3Instance instance, VRS, T values[], size_t nValues) \
    { (void)nValues; RET(fmu_get_typed(INST, VT, vr, nvr, (void *)values)); }
#define TYPED_SETTER(T, NAME, VT) \
    fmi3Status NAME(fmi3Instance instance, VRS, const T values[], size_t nValues) \
    { (void)nValues; RET(fmu_set_typed(INST, VT, vr, nvr, (const void *)values)); }

/* fmi3Boolean is C99 bool, fmi3String const char *: the model's own representations */
TYPED_GETTER(fmi3Float32, fmi3GetFloat32, VT_FLOAT32)
TYPED_GETTER(fmi3Int8, fmi3GetInt8, VT_INT8)
TYPED_GETTER(fmi3UInt8, fmi3GetUInt8, VT_UINT8)
TYPED_GETTER(fmi3Int16, fmi3GetInt16, VT_INT16)
TYPED_GETTER(fmi3UInt16, fmi3GetUInt16, VT_UINT16)
TYPED_GETTER(fmi3UInt32, fmi3GetUInt32, VT_UINT32)
TYPED_GETTER(fmi3Int64, fmi3GetInt64, VT_INT64)
TYPED_GETTER(fmi3UInt64, fmi3GetUInt64, VT_UINT64)
TYPED_GETTER(fmi3Boolean, fmi3GetBoolean, VT_BOOL)
TYPED_GETTER(fmi3String, fmi3GetString, VT_STRING)
TYPED_SETTER(fmi3Float32, fmi3SetFloat32, VT_FLOAT32)
TYPED_SETTER(fmi3Int8, fmi3SetInt8, VT_INT8)
TYPED_SETTER(fmi3UInt8, fmi3SetUInt8, VT_UINT8)
TYPED_SETTER(fmi3Int16, fmi3SetInt16, VT_INT16)
TYPED_SETTER(fmi3UInt16, fmi3SetUInt16, VT_UINT16)
TYPED_SETTER(fmi3UInt32, fmi3SetUInt32, VT_UINT32)
TYPED_SETTER(fmi3Int64, fmi3SetInt64, VT_INT64)
TYPED_SETTER(fmi3UInt64, fmi3SetUInt64, VT_UINT64)
TYPED_SETTER(fmi3Boolean, fmi3SetBoolean, VT_BOOL)
TYPED_SETTER(fmi3String, fmi3SetString, VT_STRING)

/* Binary values travel as (pointer, size) pairs: one BinaryValue per variable in the core */
fmi3Status fmi3GetBinary(fmi3Instance instance, VRS, size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    (void)nValues;
    for (size_t i = 0; i < nvr; i++) {
        BinaryValue b = {NULL, 0};
        Status s = fmu_get_typed(INST, VT_BINARY, &vr[i], 1, &b);
        if (s >= ST_ERROR) RET(s);
        values[i] = b.data;
        valueSizes[i] = b.size;
    }
    return fmi3OK;
}

fmi3Status fmi3SetBinary(fmi3Instance instance, VRS, const size_t valueSizes[], const fmi3Binary values[],
                         size_t nValues)
{
    (void)nValues;
    for (size_t i = 0; i < nvr; i++) {
        const BinaryValue b = {values[i], valueSizes[i]};
        Status s = fmu_set_typed(INST, VT_BINARY, &vr[i], 1, &b);
        if (s >= ST_ERROR) RET(s);
    }
    return fmi3OK;
}

fmi3Status fmi3GetClock(fmi3Instance instance, VRS, fmi3Clock values[])
{
    (void)values;
    NO_VARIABLES("fmi3GetClock");
}

fmi3Status fmi3SetClock(fmi3Instance instance, VRS, const fmi3Clock values[])
{
    (void)values;
    NO_VARIABLES("fmi3SetClock");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference; (void)nDependencies;
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies)
{
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents;
    (void)dependencyKinds; (void)nDependencies;
    return unsupported(instance, "fmi3GetVariableDependencies");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *s) { RET(fmu_get_state(INST, (void **)s)); }
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState s) { RET(fmu_set_state(INST, s)); }
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *s) { RET(fmu_free_state(INST, (void **)s)); }

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState s, size_t *size)
{
    (void)instance; (void)s;
    *size = fmu_serialized_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState s, fmi3Byte buf[], size_t size)
{
    RET(fmu_serialize(INST, s, (char *)buf, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte buf[], size_t size, fmi3FMUState *s)
{
    RET(fmu_deserialize(INST, (const char *)buf, size, (void **)s));
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return unsupported(instance, "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return unsupported(instance, "fmi3GetAdjointDerivative");
}

/* Configuration Mode: between instantiation and initialization, for models with structural
 * parameters (model_configuration of fmi3_arrays.h); the instance stays in its instantiated phase. */
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    if (!model_configuration) return unsupported(instance, "fmi3EnterConfigurationMode");
    if (fmu_check_phase(INST, "fmi3EnterConfigurationMode", PHASES(PH_INSTANTIATED))) return fmi3Error;
    RET(model_configuration(INST, 1));
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    if (!model_configuration) return unsupported(instance, "fmi3ExitConfigurationMode");
    if (fmu_check_phase(INST, "fmi3ExitConfigurationMode", PHASES(PH_INSTANTIATED))) return fmi3Error;
    RET(model_configuration(INST, 0));
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, VRS, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    (void)intervals; (void)qualifiers;
    NO_VARIABLES("fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, VRS, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[])
{
    (void)counters; (void)resolutions; (void)qualifiers;
    NO_VARIABLES("fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, VRS, fmi3Float64 shifts[])
{
    (void)shifts;
    NO_VARIABLES("fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, VRS, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)counters; (void)resolutions;
    NO_VARIABLES("fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, VRS, const fmi3Float64 intervals[])
{
    (void)intervals;
    NO_VARIABLES("fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, VRS, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)counters; (void)resolutions;
    NO_VARIABLES("fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, VRS, const fmi3Float64 shifts[])
{
    (void)shifts;
    NO_VARIABLES("fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, VRS, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[])
{
    (void)counters; (void)resolutions;
    NO_VARIABLES("fmi3SetShiftFraction");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    return instance ? fmi3OK : fmi3Error;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime)
{
    EventInfo e;
    Status s = fmu_update_discrete(INST, "fmi3UpdateDiscreteStates", &e);
    if (s >= ST_ERROR) RET(s);
    *discreteStatesNeedUpdate = e.discrete_states_need_update != 0;
    *terminateSimulation = e.terminate != 0;
    *nominalsOfContinuousStatesChanged = e.nominals_changed != 0;
    *valuesOfContinuousStatesChanged = e.values_changed != 0;
    *nextEventTimeDefined = e.next_event_time_defined != 0;
    *nextEventTime = e.next_event_time;
    RET(s);
}

/* ---- Model Exchange ---- */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    RET(fmu_enter_continuous_mode(INST, "fmi3EnterContinuousTimeMode"));
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    int enter = 0, term = 0;
    Status s = fmu_completed_integrator_step(INST, "fmi3CompletedIntegratorStep", &enter, &term);
    *enterEventMode = enter;
    *terminateSimulation = term;
    RET(s);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) { RET(fmu_set_time(INST, time)); }

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx)
{
    RET(fmu_set_x(INST, x, nx));
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 dx[], size_t nx)
{
    RET(fmu_get_dx(INST, dx, nx));
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 z[], size_t nz)
{
    RET(fmu_get_z(INST, z, nz));
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) { RET(fmu_get_x(INST, x, nx)); }

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx)
{
    RET(fmu_get_nominals(INST, x, nx));
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n)
{
    if (!instance) return fmi3Error;
    *n = model_nz();
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n)
{
    if (!instance) return fmi3Error;
    *n = model_nx();
    return fmi3OK;
}

/* ---- Co-Simulation ---- */

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    if (fmu_check_phase(INST, "fmi3EnterStepMode", PHASES(PH_EVENT, PH_STEP))) return fmi3Error;
    INST->phase = PH_STEP;
    return fmi3OK;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, VRS, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues)
{
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    return unsupported(instance, "fmi3GetOutputDerivatives");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    Status s = fmu_do_step(INST, currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = instance && INST->terminate;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime && instance) *lastSuccessfulTime = INST->time;
    RET(s);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference; (void)activationTime;
    return unsupported(instance, "fmi3ActivateModelPartition");
}
