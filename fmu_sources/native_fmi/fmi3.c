/* The fmi3 functions of the FMI 3.0 co-simulation FMUs: a thin layer over fmi.c.
 *
 * Everything an instance does (state machine, values and their checks, the model's step,
 * FMU state, log) is fmi.c's, called through its fmi2 functions, which an FMI 3.0 binary
 * (compiled with -DNATIVE_FMI3, see fmi2_internal.h) keeps internal.  This file maps the
 * FMI 3.0 calling sequence onto them: fmi3EnterInitializationMode = fmi2SetupExperiment +
 * fmi2EnterInitializationMode, Float64 = Real, Int32 = Integer (the statuses have the same
 * numbers; fmi.c never returns fmi2Pending), the fmi3 log callback behind an fmi2 logger.
 * What the models do not have (event mode, clocks, model exchange, scheduled execution,
 * derivatives, variable types other than Float64 and Int32) is refused with a message
 * (fmi3_refused.c).
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi3_layer.h"

/* The host's FMI 3.0 logger, reached through fmi.c's fmi2 logger (componentEnvironment). */
typedef struct {
    fmi3LogMessageCallback log;
    fmi3InstanceEnvironment environment;
} Fmi3Logger;

static void relay(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                  fmi2String category, fmi2String message, ...)
{
    const Fmi3Logger *logger = (const Fmi3Logger *)env;
    char text[2048];
    va_list args;
    (void)name;
    if (logger == NULL || logger->log == NULL) return;
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args);
    va_end(args);
    logger->log(logger->environment, (fmi3Status)status, category, text);
}

/* ------------------------------------------------------------------ common functions */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    return ST(fmi2SetDebugLogging(instance, loggingOn ? fmi2True : fmi2False, nCategories,
                                  categories));
}

static fmi3Instance no_instance(fmi3String instanceName, fmi3InstanceEnvironment environment,
                                fmi3LogMessageCallback logMessage, const char *what)
{
    char text[512];
    if (logMessage == NULL) return NULL;
    snprintf(text, sizeof text, "%s: %s is a co-simulation FMU (%s asked)",
             instanceName ? instanceName : "(unnamed)", MODEL.identifier, what);
    logMessage(environment, fmi3Error, "logStatusError", text);
    return NULL;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    return no_instance(instanceName, instanceEnvironment, logMessage, "model exchange");
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    fmi2CallbackFunctions functions = {relay, NULL, NULL, NULL, NULL};
    Fmi3Logger *logger;
    fmi2Component c;
    (void)earlyReturnAllowed;       /* doStep never returns early */
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;       /* providesIntermediateUpdate = false */
    if (eventModeUsed)
        return no_instance(instanceName, instanceEnvironment, logMessage,
                           "co-simulation with event mode; it has none");
    logger = (Fmi3Logger *)malloc(sizeof *logger);
    if (logger == NULL) return NULL;
    logger->log = logMessage;
    logger->environment = instanceEnvironment;
    functions.componentEnvironment = logger;
    c = fmi2Instantiate(instanceName, fmi2CoSimulation, instantiationToken, resourcePath,
                        &functions, visible ? fmi2True : fmi2False, loggingOn ? fmi2True : fmi2False);
    if (c == NULL) free(logger);
    return c;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName,
                                               fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    return no_instance(instanceName, instanceEnvironment, logMessage, "scheduled execution");
}

void fmi3FreeInstance(fmi3Instance instance)
{
    void *logger;
    if (instance == NULL) return;
    logger = INST(instance)->environment;
    fmi2FreeInstance(instance);
    free(logger);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    fmi2Status status = fmi2SetupExperiment(instance, toleranceDefined ? fmi2True : fmi2False,
                                            tolerance, startTime,
                                            stopTimeDefined ? fmi2True : fmi2False, stopTime);
    return status != fmi2OK ? ST(status) : ST(fmi2EnterInitializationMode(instance));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    return ST(fmi2ExitInitializationMode(instance));
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    return refuse(instance, "fmi3EnterEventMode", NO_EVENT_MODE);
}

fmi3Status fmi3Terminate(fmi3Instance instance) { return ST(fmi2Terminate(instance)); }
fmi3Status fmi3Reset(fmi3Instance instance) { return ST(fmi2Reset(instance)); }

/* ------------------------------------------------------------------ values */

/* fmi3Error unless every variable is a scalar: one value per value reference. */
static int not_scalar(fmi3Instance instance, const char *function, size_t nvr, size_t nValues)
{
    if (nvr == nValues) return 0;
    log_error(INST(instance), "%s: %zu values for %zu value references (every variable is a "
              "scalar)", function, nValues, nvr);
    return 1;
}

/* The independent variable time (FMI 3.0 asks for one): the value reference after the model's. */
#define TIME_VR ((fmi3ValueReference)MODEL.n_variables)

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues)
{
    fmi2Status status;
    size_t k;
    if (instance == NULL) return fmi3Error;
    if (not_scalar(instance, "fmi3GetFloat64", nvr, nValues)) return fmi3Error;
    for (k = 0; vr != NULL && values != NULL && k < nvr && vr[k] != TIME_VR; k++) {}
    if (vr == NULL || values == NULL || k == nvr) return ST(fmi2GetReal(instance, vr, nvr, values));
    for (k = 0; k < nvr; k++) {      /* time among them: one by one */
        if (vr[k] == TIME_VR) {
            values[k] = INST(instance)->s[S_TIME];
            continue;
        }
        status = fmi2GetReal(instance, &vr[k], 1, &values[k]);
        if (status != fmi2OK) return ST(status);
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues)
{
    if (instance == NULL) return fmi3Error;
    if (not_scalar(instance, "fmi3SetFloat64", nvr, nValues)) return fmi3Error;
    return ST(fmi2SetReal(instance, vr, nvr, values));
}

/* fmi3Int32 is fmi2Integer (int, 32 bits on every platform built for). */
typedef char int32_is_fmi2Integer[sizeof(fmi3Int32) == sizeof(fmi2Integer) ? 1 : -1];

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Int32 values[], size_t nValues)
{
    if (instance == NULL) return fmi3Error;
    if (not_scalar(instance, "fmi3GetInt32", nvr, nValues)) return fmi3Error;
    return ST(fmi2GetInteger(instance, vr, nvr, (fmi2Integer *)values));
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Int32 values[], size_t nValues)
{
    if (instance == NULL) return fmi3Error;
    if (not_scalar(instance, "fmi3SetInt32", nvr, nValues)) return fmi3Error;
    return ST(fmi2SetInteger(instance, vr, nvr, (const fmi2Integer *)values));
}

/* ------------------------------------------------------------------ FMU state */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return ST(fmi2GetFMUstate(instance, FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    return ST(fmi2SetFMUstate(instance, FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return ST(fmi2FreeFMUstate(instance, FMUState));
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    return ST(fmi2SerializedFMUstateSize(instance, FMUState, size));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size)
{
    return ST(fmi2SerializeFMUstate(instance, FMUState, (fmi2Byte *)serializedState, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState)
{
    return ST(fmi2DeSerializeFMUstate(instance, (const fmi2Byte *)serializedState, size, FMUState));
}

/* ------------------------------------------------------------------ co-simulation */

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    return refuse(instance, "fmi3EnterStepMode", "the FMU is in step mode after "
                  "fmi3ExitInitializationMode (" NO_EVENT_MODE ")");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[],
                                    size_t nvr, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues)
{
    (void)vr;
    (void)nvr;
    (void)orders;
    (void)values;
    (void)nValues;
    return refuse(instance, "fmi3GetOutputDerivatives",
                  "the FMU provides no output derivatives (maxOutputDerivativeOrder = 0)");
}

/* fmi2DoStep; the step is never cut short and never asks for an event or the end: the flags
 * are false, lastSuccessfulTime the end of a done step or the start of a discarded one. */
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    fmi2Status status;
    if (instance == NULL) return fmi3Error;
    status = fmi2DoStep(instance, currentCommunicationPoint, communicationStepSize,
                        noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False);
    if (eventHandlingNeeded != NULL) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation != NULL) *terminateSimulation = fmi3False;
    if (earlyReturn != NULL) *earlyReturn = fmi3False;
    if (lastSuccessfulTime != NULL) *lastSuccessfulTime = INST(instance)->s[S_TIME];
    return ST(status);
}
