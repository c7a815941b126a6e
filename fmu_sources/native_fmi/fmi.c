/* The fmi2 functions of every native FMU (see fmi.h); the model is the global MODEL.  The FMU
 * state functions (get, set, serialize) are in fmi_state.c, what the models do not have
 * (asynchronous steps, derivatives) in fmi_refused.c. */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi.h"
#include "params.h"
#include "shortest_repr.h"

/* ------------------------------------------------------------------------------ log */

static const char *CATEGORY[] = {"logStatusOK", "logStatusWarning", "logStatusDiscard",
                                 "logStatusError", "logStatusFatal", "logStatusPending"};

static void vlog(Instance *inst, fmi2Status status, const char *format, va_list args)
{
    char text[2048];
    int n;
    if (inst == NULL || inst->logger == NULL) return;
    n = snprintf(text, sizeof text, "%s: ", inst->name);
    if (n < 0 || (size_t)n >= sizeof text) n = 0;
    vsnprintf(text + n, sizeof text - (size_t)n, format, args);
    /* the text goes as an argument: a '%' in a name or value is never a directive */
    inst->logger(inst->environment, inst->name, status, CATEGORY[status], "%s", text);
}

void log_error(Instance *inst, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vlog(inst, fmi2Error, format, args);
    va_end(args);
}

int warned(const Instance *inst, size_t key)
{
    return key < inst->model->n_warnings && inst->warned[key] != 0.0;
}

void warn_once(Instance *inst, size_t key, const char *format, ...)
{
    va_list args;
    if (key >= inst->model->n_warnings || inst->warned[key] != 0.0) return;
    inst->warned[key] = 1.0;
    va_start(args, format);
    vlog(inst, fmi2Warning, format, args);
    va_end(args);
}

/* ------------------------------------------------------------------ the state machine */

#define PHASE(inst) ((Phase)(int)(inst)->s[S_PHASE])
#define BIT(p) (1u << (p))

static const char *PHASE_NAME[N_PHASES] = {
    "instantiated", "initialization mode", "step complete", "step failed (after a discarded step)",
    "terminated", "error (after a refused value or a failed initialization)"};

/* fmi2Error, with a message, unless the instance is in one of the phases of *allowed*. */
static int refuse_phase(Instance *inst, const char *function, unsigned allowed)
{
    Phase p = PHASE(inst);
    if (allowed & BIT(p)) return 0;
    log_error(inst, "%s is not allowed in the state %s%s", function, PHASE_NAME[p],
              p == PHASE_ERROR || p == PHASE_STEP_FAILED
                  ? "; call fmi2Reset, fmi2SetFMUstate or fmi2FreeInstance" : "");
    return 1;
}

static void set_phase(Instance *inst, Phase p) { inst->s[S_PHASE] = (double)p; }

static void reset_values(Instance *inst)
{
    const Model *m = inst->model;
    size_t k;
    memset(inst->s, 0, inst->n_state * sizeof(double));
    for (k = 0; k < m->n_variables; k++) inst->v[k] = m->variables[k].start;
    set_phase(inst, PHASE_INSTANTIATED);
}

/* ------------------------------------------------------------------ common functions */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Instance *inst = INSTANCE(c);
    size_t k, j;
    CHECK_INSTANCE(c);
    if (nCategories > 0 && categories == NULL) {
        log_error(inst, "fmi2SetDebugLogging: %zu categories but no array", nCategories);
        return fmi2Error;
    }
    for (k = 0; k < nCategories; k++) {
        int known = categories[k] != NULL && strcmp(categories[k], "logAll") == 0;
        for (j = 0; j < sizeof CATEGORY / sizeof CATEGORY[0] && !known; j++)
            known = categories[k] != NULL && strcmp(categories[k], CATEGORY[j]) == 0;
        if (!known) {
            log_error(inst, "fmi2SetDebugLogging: unknown log category %s",
                      categories[k] ? categories[k] : "(null)");
            return fmi2Error;
        }
    }
    inst->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    const Model *m = &MODEL;
    Instance tmp, *inst;
    (void)fmuResourceLocation;
    (void)visible;
    memset(&tmp, 0, sizeof tmp);
    tmp.model = m;
    tmp.name = (char *)(instanceName != NULL ? instanceName : "(unnamed)");
    if (functions != NULL) {
        tmp.logger = functions->logger;
        tmp.environment = functions->componentEnvironment;
    }
    if (instanceName == NULL || instanceName[0] == '\0') {
        log_error(&tmp, "fmi2Instantiate: the instance name is missing");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        log_error(&tmp, "fmi2Instantiate: %s is a co-simulation FMU (fmuType = %d asked)",
                  m->identifier, (int)fmuType);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, m->guid) != 0) {
        log_error(&tmp, "fmi2Instantiate: GUID %s does not match %s's %s (another build of the "
                  "model description?)", fmuGUID ? fmuGUID : "(null)", m->identifier, m->guid);
        return NULL;
    }
    if (m->n_variables > MAX_VARIABLES) {
        log_error(&tmp, "fmi2Instantiate: %s has %zu variables, more than this FMI layer's %d",
                  m->identifier, m->n_variables, MAX_VARIABLES);
        return NULL;
    }
    inst = (Instance *)calloc(1, sizeof *inst);
    if (inst == NULL) return NULL;
    *inst = tmp;
    inst->logging_on = loggingOn ? 1 : 0;
    inst->name = (char *)malloc(strlen(instanceName) + 1);
    inst->n_state = S_HEADER + m->n_variables + m->n_extra + m->n_warnings;
    inst->s = (double *)calloc(inst->n_state, sizeof(double));
    if (inst->name == NULL || inst->s == NULL) {
        free(inst->name);
        free(inst->s);
        free(inst);
        return NULL;
    }
    strcpy(inst->name, instanceName);
    inst->v = inst->s + S_HEADER;
    inst->extra = inst->v + m->n_variables;
    inst->warned = inst->extra + m->n_extra;
    reset_values(inst);
    return inst;
}

void fmi2FreeInstance(fmi2Component c)
{
    Instance *inst = INSTANCE(c);
    if (inst == NULL) return;
    free(inst->s);
    free(inst->name);
    free(inst);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *inst = INSTANCE(c);
    char r[REPR_SIZE];
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    CHECK_INSTANCE(c);
    if (refuse_phase(inst, "fmi2SetupExperiment", BIT(PHASE_INSTANTIATED))) return fmi2Error;
    if (!finite_value(startTime)) {
        log_error(inst, "fmi2SetupExperiment: start time = %s s is not finite", repr_real(startTime, r));
        return fmi2Error;
    }
    inst->s[S_TIME] = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Instance *inst = INSTANCE(c);
    CHECK_INSTANCE(c);
    if (refuse_phase(inst, "fmi2EnterInitializationMode", BIT(PHASE_INSTANTIATED))) return fmi2Error;
    set_phase(inst, PHASE_INITIALIZATION);
    inst->s[S_INIT_PENDING] = 1.0;
    return fmi2OK;
}

/* Every Real parameter passes its check (fmi.py's validate), then the model's own. */
static int validate(Instance *inst)
{
    const Model *m = inst->model;
    char message[MESSAGE_SIZE];
    size_t k;
    for (k = 0; k < m->n_variables; k++) {
        const Variable *var = &m->variables[k];
        if ((var->kind == KIND_PARAMETER || var->kind == KIND_TUNABLE) && var->type == TYPE_REAL
            && check_variable(var->check, var->name, inst->v[k], message)) {
            log_error(inst, "%s", message);
            return 1;
        }
    }
    return m->validate != NULL ? m->validate(inst) : 0;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Instance *inst = INSTANCE(c);
    CHECK_INSTANCE(c);
    if (refuse_phase(inst, "fmi2ExitInitializationMode", BIT(PHASE_INITIALIZATION))) return fmi2Error;
    inst->s[S_INIT_PENDING] = 0.0;
    if (validate(inst)) {
        set_phase(inst, PHASE_ERROR);
        return fmi2Error;
    }
    inst->model->start(inst, inst->s[S_TIME]);
    set_phase(inst, PHASE_STEP_COMPLETE);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    Instance *inst = INSTANCE(c);
    CHECK_INSTANCE(c);
    if (refuse_phase(inst, "fmi2Terminate", BIT(PHASE_STEP_COMPLETE) | BIT(PHASE_STEP_FAILED)))
        return fmi2Error;
    set_phase(inst, PHASE_TERMINATED);
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    Instance *inst = INSTANCE(c);
    CHECK_INSTANCE(c);
    reset_values(inst);
    return fmi2OK;
}

/* ------------------------------------------------------------------ values */

/* fmi2Error unless every value reference names a variable of *type*. */
static int refuse_references(Instance *inst, const char *function, const fmi2ValueReference vr[],
                             size_t nvr, const void *values, VariableType type)
{
    size_t k;
    if (nvr > 0 && (vr == NULL || values == NULL)) {
        log_error(inst, "%s: %zu values but a null array", function, nvr);
        return 1;
    }
    for (k = 0; k < nvr; k++) {
        if (vr[k] >= inst->model->n_variables || inst->model->variables[vr[k]].type != type) {
            log_error(inst, "%s: value reference %u is not %s variable of %s", function,
                      (unsigned)vr[k], type == TYPE_REAL ? "a Real" : "an Integer",
                      inst->model->identifier);
            return 1;
        }
    }
    return 0;
}

/* Outputs asked for in initialization mode: computed from the values set so far (fmi.py). */
static void initial_outputs(Instance *inst)
{
    if (PHASE(inst) == PHASE_INITIALIZATION && inst->s[S_INIT_PENDING] != 0.0) {
        inst->s[S_INIT_PENDING] = 0.0;
        inst->model->start(inst, inst->s[S_TIME]);
    }
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    Instance *inst = INSTANCE(c);
    size_t k;
    CHECK_INSTANCE(c);
    if (refuse_references(inst, "fmi2GetReal", vr, nvr, value, TYPE_REAL)) return fmi2Error;
    initial_outputs(inst);
    for (k = 0; k < nvr; k++) value[k] = inst->v[vr[k]];
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    Instance *inst = INSTANCE(c);
    size_t k;
    CHECK_INSTANCE(c);
    if (refuse_references(inst, "fmi2GetInteger", vr, nvr, value, TYPE_INTEGER)) return fmi2Error;
    for (k = 0; k < nvr; k++) value[k] = (fmi2Integer)inst->v[vr[k]];
    return fmi2OK;
}

fmi2Status no_variables(Instance *inst, const char *function, size_t nvr)
{
    if (nvr == 0) return fmi2OK;
    log_error(inst, "%s: %s has no variables of this type", function, inst->model->identifier);
    return fmi2Error;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    CHECK_INSTANCE(c);
    return no_variables(INSTANCE(c), "fmi2GetBoolean", nvr);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    (void)vr;
    (void)value;
    CHECK_INSTANCE(c);
    return no_variables(INSTANCE(c), "fmi2GetString", nvr);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    CHECK_INSTANCE(c);
    return no_variables(INSTANCE(c), "fmi2SetBoolean", nvr);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    (void)vr;
    (void)value;
    CHECK_INSTANCE(c);
    return no_variables(INSTANCE(c), "fmi2SetString", nvr);
}

/* The value as the Python FMU shows it in a message (an Integer without a decimal point). */
static const char *shown(const Variable *var, double value, char *buf)
{
    if (var->type == TYPE_INTEGER) {
        snprintf(buf, REPR_SIZE, "%d", (int)value);
        return buf;
    }
    return repr_real(value, buf);
}

/* One value for one variable: 0 = set, else refused (logged; the instance enters the error
 * state, as the Python FMU refuses it with an exception).  Formats only when it refuses. */
static int set_value(Instance *inst, fmi2ValueReference vr, double value)
{
    const Variable *var = &inst->model->variables[vr];
    char message[MESSAGE_SIZE], r[REPR_SIZE];
    if (var->kind == KIND_OUTPUT) {
        log_error(inst, "%s is an output and cannot be set (value %s)", var->name, shown(var, value, r));
        return 1;
    }
    if (var->kind != KIND_INPUT && PHASE(inst) == PHASE_STEP_COMPLETE) {
        if (var->kind == KIND_PARAMETER) {
            log_error(inst, "%s is a fixed parameter and cannot be set after initialization "
                      "(value %s)", var->name, shown(var, value, r));
            return 1;
        }
        if (check_variable(var->check == CHECK_NONE ? CHECK_FINITE : var->check, var->name,
                           value, message)) {
            log_error(inst, "%s", message);
            return 1;
        }
    }
    inst->v[vr] = value;
    return 0;
}

static const unsigned SET_PHASES = BIT(PHASE_INSTANTIATED) | BIT(PHASE_INITIALIZATION)
                                   | BIT(PHASE_STEP_COMPLETE);

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    Instance *inst = INSTANCE(c);
    size_t k;
    CHECK_INSTANCE(c);
    if (refuse_phase(inst, "fmi2SetReal", SET_PHASES)) return fmi2Error;
    if (refuse_references(inst, "fmi2SetReal", vr, nvr, value, TYPE_REAL)) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        if (set_value(inst, vr[k], value[k])) {
            set_phase(inst, PHASE_ERROR);
            return fmi2Error;
        }
    }
    if (PHASE(inst) == PHASE_INITIALIZATION) inst->s[S_INIT_PENDING] = 1.0;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    Instance *inst = INSTANCE(c);
    size_t k;
    CHECK_INSTANCE(c);
    if (refuse_phase(inst, "fmi2SetInteger", SET_PHASES)) return fmi2Error;
    if (refuse_references(inst, "fmi2SetInteger", vr, nvr, value, TYPE_INTEGER)) return fmi2Error;
    for (k = 0; k < nvr; k++) {
        if (set_value(inst, vr[k], (double)value[k])) {
            set_phase(inst, PHASE_ERROR);
            return fmi2Error;
        }
    }
    if (PHASE(inst) == PHASE_INITIALIZATION) inst->s[S_INIT_PENDING] = 1.0;
    return fmi2OK;
}

/* ------------------------------------------------------------------ stepping */

/* fmi.py's bad_inputs: the first non-finite input is logged and the step discarded. */
int bad_inputs(Instance *inst)
{
    const Model *m = inst->model;
    char r[REPR_SIZE], t[REPR_SIZE];
    size_t k;
    for (k = 0; k < m->n_variables; k++) {
        if (m->variables[k].kind == KIND_INPUT && !finite_value(inst->v[k])) {
            log_error(inst, "input %s = %s at t = %s s is not finite; step discarded",
                      m->variables[k].name, repr_real(inst->v[k], r), repr_real(inst->s[S_TIME], t));
            return 1;
        }
    }
    return 0;
}

/* fmi.py's check_step_arguments: 0, or 1 with the message naming the argument. */
static int check_step_arguments(double current_time, double step_size, char *message)
{
    char r[REPR_SIZE];
    if (!finite_value(current_time)) {
        snprintf(message, MESSAGE_SIZE, "current communication point = %s s is not finite",
                 repr_real(current_time, r));
        return 1;
    }
    if (!(finite_value(step_size) && step_size > 0.0)) {
        snprintf(message, MESSAGE_SIZE, "communication step size = %s s must be finite and > 0",
                 repr_real(step_size, r));
        return 1;
    }
    return 0;
}

/* "name = value, ..." of the first *limit* variables of *kind* (non-finite ones only if
 * *non_finite*), or "none"; text holds TEXT_SIZE chars. */
#define TEXT_SIZE 768
static const char *describe(const Instance *inst, VariableKind kind, int non_finite, int limit, char *text)
{
    const Model *m = inst->model;
    char r[REPR_SIZE];
    size_t k, n = 0;
    int count = 0;
    text[0] = '\0';
    for (k = 0; k < m->n_variables && count < limit; k++) {
        if (m->variables[k].kind != kind || m->variables[k].type != TYPE_REAL) continue;
        if (non_finite && finite_value(inst->v[k])) continue;
        n += (size_t)snprintf(text + n, n < TEXT_SIZE ? TEXT_SIZE - n : 0, "%s%s = %s",
                              count ? ", " : "", m->variables[k].name, repr_real(inst->v[k], r));
        if (n >= TEXT_SIZE) break;
        count++;
    }
    return count ? text : "none";
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Instance *inst = INSTANCE(c);
    const Model *m;
    char t[REPR_SIZE], message[MESSAGE_SIZE], bad[TEXT_SIZE], inputs[TEXT_SIZE];
    double saved[MAX_VARIABLES];
    size_t k;
    Phase p;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(c);
    m = inst->model;
    p = PHASE(inst);
    if (check_step_arguments(currentCommunicationPoint, communicationStepSize, message)) {
        log_error(inst, "doStep at t = %s s refused: %s; the instance keeps its state",
                  repr_real(currentCommunicationPoint, t), message);
        return fmi2Error;
    }
    if (p == PHASE_INSTANTIATED || p == PHASE_INITIALIZATION) {
        log_error(inst, "doStep at t = %s s refused: the instance is not initialized "
                  "(exitInitializationMode was not called)", repr_real(currentCommunicationPoint, t));
        return fmi2Error;
    }
    if (p == PHASE_ERROR) {
        log_error(inst, "doStep at t = %s s refused: an earlier call failed (exitInitializationMode "
                  "or a refused value, see above); call fmi2Reset or fmi2SetFMUstate",
                  repr_real(currentCommunicationPoint, t));
        return fmi2Error;
    }
    if (refuse_phase(inst, "fmi2DoStep", BIT(PHASE_STEP_COMPLETE))) return fmi2Error;
    inst->s[S_TIME] = currentCommunicationPoint;
    memcpy(saved, inst->v, m->n_variables * sizeof(double));
    if ((m->bad_inputs != NULL ? m->bad_inputs(inst) : bad_inputs(inst))
        || !m->step(inst, currentCommunicationPoint, communicationStepSize)) {
        set_phase(inst, PHASE_STEP_FAILED);
        return fmi2Discard;
    }
    for (k = 0; k < m->n_variables; k++) {
        if (m->variables[k].kind == KIND_OUTPUT && !finite_value(inst->v[k])) {
            describe(inst, KIND_OUTPUT, 1, 3, bad);
            for (k = 0; k < m->n_variables; k++)
                if (m->variables[k].kind == KIND_OUTPUT) inst->v[k] = saved[k];
            log_error(inst, "doStep at t = %s s: outputs became non-finite (%s) with inputs %s; "
                      "step discarded, the outputs keep their values",
                      repr_real(currentCommunicationPoint, t), bad,
                      describe(inst, KIND_INPUT, 0, 1000, inputs));
            set_phase(inst, PHASE_STEP_FAILED);
            return fmi2Discard;
        }
    }
    inst->s[S_TIME] = currentCommunicationPoint + communicationStepSize;
    return fmi2OK;
}
