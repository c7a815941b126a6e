/* The fmi2 functions of every native FMU for what the models do not have: no asynchronous
 * step (cancel, status), no input or output derivatives, no directional derivatives; each
 * refused with a message, but fmi2LastSuccessfulTime (as fmi3_refused.c for FMI 3.0). */
#include "fmi.h"

fmi2Status fmi2CancelStep(fmi2Component c)
{
    CHECK_INSTANCE(c);
    log_error(INSTANCE(c), "fmi2CancelStep: doStep never returns fmi2Pending, there is no step to cancel");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s;
    (void)value;
    CHECK_INSTANCE(c);
    log_error(INSTANCE(c), "fmi2GetStatus: doStep never returns fmi2Pending, no status to ask for");
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Instance *inst = INSTANCE(c);
    CHECK_INSTANCE(c);
    if (s == fmi2LastSuccessfulTime && value != NULL) {
        *value = inst->s[S_TIME];
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s;
    (void)value;
    CHECK_INSTANCE(c);
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    CHECK_INSTANCE(c);
    if (s == fmi2Terminated && value != NULL) {
        *value = fmi2False;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s;
    (void)value;
    CHECK_INSTANCE(c);
    return fmi2Discard;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    CHECK_INSTANCE(c);
    log_error(INSTANCE(c), "fmi2SetRealInputDerivatives: the FMU does not interpolate inputs "
              "(canInterpolateInputs = false)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    CHECK_INSTANCE(c);
    log_error(INSTANCE(c), "fmi2GetRealOutputDerivatives: the FMU provides no output derivatives "
              "(maxOutputDerivativeOrder = 0)");
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    CHECK_INSTANCE(c);
    log_error(INSTANCE(c), "fmi2GetDirectionalDerivative: the FMU provides no directional "
              "derivatives (providesDirectionalDerivative = false)");
    return fmi2Error;
}
