/* fmi2_wrapper.c - the FMI 2.0 API (Co-Simulation and Model Exchange) as a
 * thin layer over fmu_common.c.  Model specifics live in the model file. */
#include "fmi2Functions.h"
#include "fmu_common.h"

#include <stdbool.h>

#include <stddef.h>

#define INST ((Instance *)c)
#define RET(expr) return (fmi2Status)(expr)

static void bridge(const Instance *inst, Status status, const char *category, const char *message)
{
    fmi2CallbackLogger logger = (fmi2CallbackLogger)inst->logger;
    char buf[2048];
    size_t j = 0;
    if (!logger) return;
    /* FMI 2.0 treats the message as a printf format: escape '%' (a GUID passed in could hold one). */
    for (size_t i = 0; message[i] && j + 2 < sizeof buf; i++) {
        if (message[i] == '%') buf[j++] = '%';
        buf[j++] = message[i];
    }
    buf[j] = '\0';
    logger((fmi2ComponentEnvironment)inst->env, inst->name, (fmi2Status)status, category, buf);
}

static fmi2Status unsupported(fmi2Component c, const char *fname)
{
    RET(fmu_fail(INST, "%s is not supported by %s", fname, fmu_identifier));
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String categories[])
{
    (void)n; (void)categories;
    if (!c) return fmi2Error;
    INST->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    (void)fmuResourceLocation; (void)visible;
    Instance probe = {0};
    probe.name = (char *)(instanceName ? instanceName : "?");
    probe.bridge = bridge;
    probe.logger = functions ? (AnyFn)functions->logger : NULL;
    probe.env = functions ? functions->componentEnvironment : NULL;
    int is_me = fmuType == fmi2ModelExchange;
    if (is_me != fmu_is_me) {
        fmu_log(&probe, ST_ERROR, "logStatusError", "fmi2Instantiate: this build of %s is for %s only",
                fmu_identifier, fmu_is_me ? "Model Exchange" : "Co-Simulation");
        return NULL;
    }
    return fmu_instantiate(probe.name, fmuGUID, is_me, bridge, probe.logger, probe.env, loggingOn);
}

void fmi2FreeInstance(fmi2Component c) { fmu_free(INST); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)stopTimeDefined; (void)stopTime;
    if (fmu_check_phase(INST, "fmi2SetupExperiment", PHASES(PH_INSTANTIATED))) return fmi2Error;
    INST->time = startTime;
    INST->tolerance = toleranceDefined ? tolerance : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    if (!c) return fmi2Error;
    RET(fmu_enter_init(INST, INST->time));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) { RET(fmu_exit_init(INST)); }
fmi2Status fmi2Terminate(fmi2Component c) { RET(fmu_terminate(INST)); }
fmi2Status fmi2Reset(fmi2Component c) { RET(fmu_reset(INST)); }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    RET(fmu_get_float64(INST, vr, nvr, value));
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    RET(fmu_get_int32(INST, vr, nvr, (int32_t *)value));
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    for (size_t i = 0; i < nvr; i++) {  /* fmi2Boolean is an int, the model's is a bool */
        bool b = false;
        Status s = fmu_get_typed(INST, VT_BOOL, &vr[i], 1, &b);
        if (s >= ST_ERROR) RET(s);
        value[i] = b ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    RET(fmu_get_typed(INST, VT_STRING, vr, nvr, (void *)value));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    RET(fmu_set_float64(INST, vr, nvr, value));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    RET(fmu_set_int32(INST, vr, nvr, (const int32_t *)value));
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    for (size_t i = 0; i < nvr; i++) {
        bool b = value[i] != fmi2False;
        Status s = fmu_set_typed(INST, VT_BOOL, &vr[i], 1, &b);
        if (s >= ST_ERROR) RET(s);
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    RET(fmu_set_typed(INST, VT_STRING, vr, nvr, (const void *)value));
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { RET(fmu_get_state(INST, (void **)s)); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { RET(fmu_set_state(INST, s)); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { RET(fmu_free_state(INST, (void **)s)); }

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{
    (void)c; (void)s;
    *size = fmu_serialized_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte buf[], size_t size)
{
    RET(fmu_serialize(INST, s, buf, size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte buf[], size_t size, fmi2FMUstate *s)
{
    RET(fmu_deserialize(INST, buf, size, (void **)s));
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

/* ---- Model Exchange ---- */

fmi2Status fmi2EnterEventMode(fmi2Component c) { RET(fmu_enter_event_mode(INST, "fmi2EnterEventMode")); }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info)
{
    EventInfo e;
    Status s = fmu_update_discrete(INST, "fmi2NewDiscreteStates", &e);
    if (s >= ST_ERROR) RET(s);
    info->newDiscreteStatesNeeded = e.discrete_states_need_update ? fmi2True : fmi2False;
    info->terminateSimulation = e.terminate ? fmi2True : fmi2False;
    info->nominalsOfContinuousStatesChanged = e.nominals_changed ? fmi2True : fmi2False;
    info->valuesOfContinuousStatesChanged = e.values_changed ? fmi2True : fmi2False;
    info->nextEventTimeDefined = e.next_event_time_defined ? fmi2True : fmi2False;
    info->nextEventTime = e.next_event_time;
    RET(s);
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    RET(fmu_enter_continuous_mode(INST, "fmi2EnterContinuousTimeMode"));
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    RET(fmu_completed_integrator_step(INST, "fmi2CompletedIntegratorStep", enterEventMode, terminateSimulation));
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) { RET(fmu_set_time(INST, time)); }

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) { RET(fmu_set_x(INST, x, nx)); }
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) { RET(fmu_get_dx(INST, dx, nx)); }
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) { RET(fmu_get_x(INST, x, nx)); }

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    RET(fmu_get_nominals(INST, x, nx));
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) { RET(fmu_get_z(INST, z, nz)); }

/* ---- Co-Simulation ---- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    Status s = fmu_do_step(INST, currentCommunicationPoint, communicationStepSize);
    /* FMI 2 says "terminate" as fmi2Discard with fmi2GetBooleanStatus(fmi2Terminated) true */
    if (s < ST_DISCARD && INST->terminate) return fmi2Discard;
    RET(s);
}

fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    if (s == fmi2LastSuccessfulTime && c) { *value = INST->time; return fmi2OK; }
    return unsupported(c, "fmi2GetRealStatus");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s; (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    if (s == fmi2Terminated && c) { *value = INST->terminate ? fmi2True : fmi2False; return fmi2OK; }
    return unsupported(c, "fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}
