/* The fmi2 FMU state functions of every native FMU: get, set, free, serialize and deserialize
 * a copy of the instance's doubles, each checked before use (core/fmi.py's FmuState). */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi.h"
#include "params.h"
#include "shortest_repr.h"

/* A saved state: a tag (its owner's model), the number of doubles and the doubles. */
typedef struct {
    const Model *model;
    size_t n;
    double s[1];
} Saved;

/* Serialized: MAGIC, the GUID (GUID_FIELD bytes, zero padded), n as 8 bytes, the doubles. */
static const char MAGIC[8] = {'F', 'O', 'R', 'M', 'N', 'A', 'T', '1'};
#define GUID_FIELD 64
#define SERIAL_HEADER (sizeof MAGIC + GUID_FIELD + 8)

static int refuse_state(const Instance *inst, const double *s, char *message);

static Saved *saved_of(Instance *inst, fmi2FMUstate state, const char *function)
{
    Saved *saved = (Saved *)state;
    if (saved == NULL || saved->model != inst->model || saved->n != inst->n_state) {
        log_error(inst, "%s: the FMU state is null or was not made by %s", function,
                  inst->model->identifier);
        return NULL;
    }
    return saved;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Instance *inst = INSTANCE(c);
    Saved *saved;
    CHECK_INSTANCE(c);
    if (FMUstate == NULL) {
        log_error(inst, "fmi2GetFMUstate: null pointer for the state");
        return fmi2Error;
    }
    if (*FMUstate != NULL) {
        saved = saved_of(inst, *FMUstate, "fmi2GetFMUstate");
        if (saved == NULL) return fmi2Error;
    } else {
        saved = (Saved *)malloc(sizeof(Saved) + (inst->n_state - 1) * sizeof(double));
        if (saved == NULL) {
            log_error(inst, "fmi2GetFMUstate: out of memory");
            return fmi2Error;
        }
        saved->model = inst->model;
        saved->n = inst->n_state;
        *FMUstate = saved;
    }
    memcpy(saved->s, inst->s, inst->n_state * sizeof(double));
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    Instance *inst = INSTANCE(c);
    char message[MESSAGE_SIZE];
    Saved *saved;
    CHECK_INSTANCE(c);
    saved = saved_of(inst, FMUstate, "fmi2SetFMUstate");
    if (saved == NULL) return fmi2Error;
    if (refuse_state(inst, saved->s, message)) {
        log_error(inst, "setFMUstate refused: %s; the instance keeps its state", message);
        return fmi2Error;
    }
    memcpy(inst->s, saved->s, inst->n_state * sizeof(double));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Instance *inst = INSTANCE(c);
    CHECK_INSTANCE(c);
    if (FMUstate == NULL || *FMUstate == NULL) return fmi2OK;
    if (saved_of(inst, *FMUstate, "fmi2FreeFMUstate") == NULL) return fmi2Error;
    free(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    Instance *inst = INSTANCE(c);
    CHECK_INSTANCE(c);
    if (saved_of(inst, FMUstate, "fmi2SerializedFMUstateSize") == NULL) return fmi2Error;
    if (size == NULL) {
        log_error(inst, "fmi2SerializedFMUstateSize: null pointer for the size");
        return fmi2Error;
    }
    *size = SERIAL_HEADER + inst->n_state * sizeof(double);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    Instance *inst = INSTANCE(c);
    Saved *saved;
    uint64_t n;
    size_t need;
    CHECK_INSTANCE(c);
    saved = saved_of(inst, FMUstate, "fmi2SerializeFMUstate");
    if (saved == NULL) return fmi2Error;
    need = SERIAL_HEADER + inst->n_state * sizeof(double);
    if (serializedState == NULL || size != need) {
        log_error(inst, "fmi2SerializeFMUstate: the buffer holds %zu bytes, the state needs %zu",
                  serializedState == NULL ? (size_t)0 : size, need);
        return fmi2Error;
    }
    memset(serializedState, 0, SERIAL_HEADER);
    memcpy(serializedState, MAGIC, sizeof MAGIC);
    strncpy((char *)serializedState + sizeof MAGIC, inst->model->guid, GUID_FIELD - 1);
    n = (uint64_t)inst->n_state;
    memcpy(serializedState + sizeof MAGIC + GUID_FIELD, &n, 8);
    memcpy(serializedState + SERIAL_HEADER, saved->s, inst->n_state * sizeof(double));
    return fmi2OK;
}

/* 1 for a double that is an fmi2Integer (32 bits; no conversion of an out-of-range value). */
static int is_integer(double x)
{
    return x >= -2147483648.0 && x <= 2147483647.0 && x == floor(x);
}

/* fmi.py's check_state: a state is admissible when every number is what the instance could
 * hold; in an initialized state every parameter passes its check, every output is finite
 * and the model's own state passes the model's check (inputs may be non-finite: a doStep
 * refuses them).  0, or 1 with the reason in message[MESSAGE_SIZE]. */
static int refuse_state(const Instance *inst, const double *s, char *message)
{
    const Model *m = inst->model;
    const double *v = s + S_HEADER, *extra = v + m->n_variables, *warned = extra + m->n_extra;
    char check[MESSAGE_SIZE], r[REPR_SIZE];
    double phase = s[S_PHASE];
    int initialized;
    size_t k;
    if (!(phase >= 0 && phase < N_PHASES && phase == floor(phase))) {
        snprintf(message, MESSAGE_SIZE, "state 'phase' = %s is not a state of the FMU", repr_real(phase, r));
        return 1;
    }
    if (!finite_value(s[S_TIME])) {
        snprintf(message, MESSAGE_SIZE, "state 'time' = %s is not a finite number", repr_real(s[S_TIME], r));
        return 1;
    }
    if (s[S_INIT_PENDING] != 0.0 && s[S_INIT_PENDING] != 1.0) {
        snprintf(message, MESSAGE_SIZE, "state header is corrupt");
        return 1;
    }
    initialized = (int)phase == PHASE_STEP_COMPLETE || (int)phase == PHASE_STEP_FAILED
                  || (int)phase == PHASE_TERMINATED;
    for (k = 0; k < m->n_variables; k++) {
        const Variable *var = &m->variables[k];
        if (var->type == TYPE_INTEGER) {
            if (!is_integer(v[k])) {
                snprintf(message, MESSAGE_SIZE, "state value of %s = %s is not a 32-bit integer",
                         var->name, repr_real(v[k], r));
                return 1;
            }
            continue;
        }
        if (!initialized || var->kind == KIND_INPUT) continue;
        if (check_variable(var->check == CHECK_NONE ? CHECK_FINITE : var->check, var->name, v[k], check)) {
            snprintf(message, MESSAGE_SIZE, "state value %.*s", MESSAGE_SIZE - 16, check);
            return 1;
        }
    }
    for (k = 0; k < m->n_warnings; k++) {
        if (warned[k] != 0.0 && warned[k] != 1.0) {
            snprintf(message, MESSAGE_SIZE, "state warning flags are corrupt");
            return 1;
        }
    }
    return initialized && m->check_state != NULL ? m->check_state(inst, v, extra, message) : 0;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    Instance *inst = INSTANCE(c);
    Saved *saved;
    double *s;
    uint64_t n;
    size_t need;
    char guid[GUID_FIELD], message[MESSAGE_SIZE];
    fmi2Status status = fmi2OK;
    CHECK_INSTANCE(c);
    need = SERIAL_HEADER + inst->n_state * sizeof(double);
    if (FMUstate == NULL || serializedState == NULL) {
        log_error(inst, "fmi2DeSerializeFMUstate: null pointer");
        return fmi2Error;
    }
    if (size < SERIAL_HEADER || memcmp(serializedState, MAGIC, sizeof MAGIC) != 0) {
        log_error(inst, "fmi2DeSerializeFMUstate: %zu bytes that are not a serialized state of %s "
                  "(%zu bytes starting with FORMNAT1)", size, inst->model->identifier, need);
        return fmi2Error;
    }
    memcpy(guid, serializedState + sizeof MAGIC, GUID_FIELD);
    guid[GUID_FIELD - 1] = '\0';
    if (strcmp(guid, inst->model->guid) != 0) {
        log_error(inst, "fmi2DeSerializeFMUstate: the state was made by another model or build "
                  "(GUID %s; %s's is %s)", guid, inst->model->identifier, inst->model->guid);
        return fmi2Error;
    }
    memcpy(&n, serializedState + sizeof MAGIC + GUID_FIELD, 8);
    if (size != need || n != (uint64_t)inst->n_state) {
        log_error(inst, "fmi2DeSerializeFMUstate: %zu bytes that are not a serialized state of %s "
                  "(%zu bytes starting with FORMNAT1)", size, inst->model->identifier, need);
        return fmi2Error;
    }
    s = (double *)malloc(inst->n_state * sizeof(double));
    if (s == NULL) {
        log_error(inst, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    memcpy(s, serializedState + SERIAL_HEADER, inst->n_state * sizeof(double));
    if (refuse_state(inst, s, message)) {
        log_error(inst, "deSerializeFMUstate refused: %s", message);
        status = fmi2Error;
    } else {
        if (*FMUstate != NULL) {
            saved = saved_of(inst, *FMUstate, "fmi2DeSerializeFMUstate");
        } else {
            saved = (Saved *)malloc(sizeof(Saved) + (inst->n_state - 1) * sizeof(double));
            if (saved != NULL) {
                saved->model = inst->model;
                saved->n = inst->n_state;
                *FMUstate = saved;
            } else {
                log_error(inst, "fmi2DeSerializeFMUstate: out of memory");
            }
        }
        if (saved == NULL) status = fmi2Error;
        else memcpy(saved->s, s, inst->n_state * sizeof(double));
    }
    free(s);
    return status;
}
