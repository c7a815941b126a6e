/* A minimal FMI 2.0 co-simulation host without Python: loads a native FMU's binary with dlopen
 * and drives it through a run, its FMU state and its error paths.
 *
 * Usage: host LIBRARY GUID INPUT_VRS OUTPUT_VRS BAD_VR BAD_VALUE STEPS [INTEGER_VR=VALUE]
 *   INPUT_VRS, OUTPUT_VRS: comma-separated value references ("-" for none)
 *   BAD_VR, BAD_VALUE: a Real parameter and a value its check refuses
 *   INTEGER_VR=VALUE: an Integer parameter set in initialization mode (e.g. a profile)
 * Input i at step k is 0.1 * sin(0.01 k + i); the step is 1 ms.  Prints the log, one line
 * "outputs v1 v2 ..." (%.17g) after the run, and "host: ok" at the end; exits 1 at the first
 * status or value that is not the expected one.  Used by tests/test_native.py, plain, under
 * valgrind and built with -fsanitize=address,undefined.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MAX_VR 64

static int failures = 0;

#define EXPECT(cond, what) \
    do { if (!(cond)) { printf("FAILED: %s (line %d)\n", what, __LINE__); failures++; } } while (0)

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    va_list args;
    (void)env;
    printf("log [%s] %s %d: ", category, name, (int)status);
    va_start(args, message);
    vprintf(message, args);
    va_end(args);
    printf("\n");
}

static size_t parse_vrs(const char *text, fmi2ValueReference *vr)
{
    size_t n = 0;
    const char *p = text;
    if (strcmp(text, "-") == 0) return 0;
    while (*p && n < MAX_VR) {
        vr[n++] = (fmi2ValueReference)strtoul(p, (char **)&p, 10);
        if (*p == ',') p++;
    }
    return n;
}

#define LOAD(name) \
    fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name); \
    if (name == NULL) { printf("missing fmi2" #name "\n"); return 1; }

int main(int argc, char **argv)
{
    fmi2ValueReference in[MAX_VR], out[MAX_VR], bad_vr;
    fmi2Real u[MAX_VR], y[MAX_VR], y1[MAX_VR], y2[MAX_VR], bad_value, nan_value = NAN;
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c, c2;
    fmi2FMUstate state = NULL, state2 = NULL;
    fmi2Byte *bytes, garbage[16] = {0};
    fmi2ValueReference int_vr = 0;
    fmi2Integer int_value = 0;
    int has_int = 0;
    size_t n_in, n_out, size = 0, i;
    long k, steps;
    void *lib;

    if (argc != 8 && argc != 9) {
        fprintf(stderr, "usage: host LIBRARY GUID INPUT_VRS OUTPUT_VRS BAD_VR BAD_VALUE STEPS "
                "[INTEGER_VR=VALUE]\n");
        return 2;
    }
    if (argc == 9) {
        char *eq = strchr(argv[8], '=');
        if (eq == NULL) return 2;
        int_vr = (fmi2ValueReference)strtoul(argv[8], NULL, 10);
        int_value = (fmi2Integer)strtol(eq + 1, NULL, 10);
        has_int = 1;
    }
    n_in = parse_vrs(argv[3], in);
    n_out = parse_vrs(argv[4], out);
    bad_vr = (fmi2ValueReference)strtoul(argv[5], NULL, 10);
    bad_value = strtod(argv[6], NULL);
    steps = strtol(argv[7], NULL, 10);
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        printf("dlopen failed: %s\n", dlerror());
        return 1;
    }
    {
        LOAD(Instantiate) LOAD(FreeInstance) LOAD(SetupExperiment) LOAD(EnterInitializationMode)
        LOAD(ExitInitializationMode) LOAD(Terminate) LOAD(Reset) LOAD(GetReal) LOAD(SetReal)
        LOAD(DoStep) LOAD(SetInteger) LOAD(GetFMUstate) LOAD(SetFMUstate) LOAD(FreeFMUstate)
        LOAD(SerializedFMUstateSize) LOAD(SerializeFMUstate) LOAD(DeSerializeFMUstate)
        LOAD(GetTypesPlatform) LOAD(GetVersion)

        EXPECT(strcmp(GetVersion(), "2.0") == 0, "fmi2GetVersion is 2.0");
        EXPECT(strcmp(GetTypesPlatform(), "default") == 0, "types platform default");
        EXPECT(Instantiate("wrong", fmi2CoSimulation, "{not-the-guid}", "", &cb, fmi2False, fmi2False) == NULL,
               "a wrong GUID is refused");
        EXPECT(Instantiate("me", fmi2ModelExchange, argv[2], "", &cb, fmi2False, fmi2False) == NULL,
               "model exchange is refused");
        EXPECT(DoStep(NULL, 0.0, 1e-3, fmi2True) == fmi2Error, "a null instance is an error");

        c = Instantiate("host", fmi2CoSimulation, argv[2], "", &cb, fmi2False, fmi2True);
        EXPECT(c != NULL, "fmi2Instantiate");
        if (c == NULL) return 1;
        EXPECT(DoStep(c, 0.0, 1e-3, fmi2True) == fmi2Error, "doStep before initialization");
        EXPECT(ExitInitializationMode(c) == fmi2Error, "exitInitializationMode before enter");
        EXPECT(SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK, "setupExperiment");
        EXPECT(EnterInitializationMode(c) == fmi2OK, "enterInitializationMode");
        if (has_int) EXPECT(SetInteger(c, &int_vr, 1, &int_value) == fmi2OK, "fmi2SetInteger");
        EXPECT(ExitInitializationMode(c) == fmi2OK, "exitInitializationMode");
        EXPECT(GetReal(c, out, n_out, y) == fmi2OK, "initial outputs");

        for (k = 0; k < steps; k++) {
            if (k == steps / 2) {
                EXPECT(GetFMUstate(c, &state) == fmi2OK, "fmi2GetFMUstate");
                EXPECT(SerializedFMUstateSize(c, state, &size) == fmi2OK && size > 0, "state size");
            }
            for (i = 0; i < n_in; i++) u[i] = 0.1 * sin(0.01 * (double)k + (double)i);
            EXPECT(SetReal(c, in, n_in, u) == fmi2OK, "fmi2SetReal inputs");
            EXPECT(DoStep(c, (double)k * 1e-3, 1e-3, fmi2True) == fmi2OK, "fmi2DoStep");
            EXPECT(GetReal(c, out, n_out, y) == fmi2OK, "fmi2GetReal outputs");
            for (i = 0; i < n_out; i++) EXPECT(isfinite(y[i]), "finite output");
        }
        printf("outputs");
        for (i = 0; i < n_out; i++) printf(" %.17g", y[i]);
        printf("\n");

        /* restore the state of the middle of the run, serialized and read back: same outputs */
        bytes = (fmi2Byte *)malloc(size);
        EXPECT(bytes != NULL && SerializeFMUstate(c, state, bytes, size) == fmi2OK, "serialize");
        EXPECT(DeSerializeFMUstate(c, bytes, size, &state2) == fmi2OK, "deserialize");
        EXPECT(SetFMUstate(c, state2) == fmi2OK, "fmi2SetFMUstate");
        for (k = steps / 2; k < steps; k++) {
            for (i = 0; i < n_in; i++) u[i] = 0.1 * sin(0.01 * (double)k + (double)i);
            SetReal(c, in, n_in, u);
            DoStep(c, (double)k * 1e-3, 1e-3, fmi2True);
        }
        EXPECT(GetReal(c, out, n_out, y1) == fmi2OK, "outputs after the restore");
        EXPECT(memcmp(y, y1, n_out * sizeof(double)) == 0, "restored run is bit-identical");
        EXPECT(DeSerializeFMUstate(c, garbage, sizeof garbage, &state2) == fmi2Error, "garbage refused");
        if (size > 100) {
            memset(bytes + size - 8, 0xff, 8);            /* a NaN where a value belongs */
            EXPECT(DeSerializeFMUstate(c, bytes, size, &state2) == fmi2Error, "a corrupt state is refused");
        }
        free(bytes);
        EXPECT(FreeFMUstate(c, &state) == fmi2OK && state == NULL, "free state");
        EXPECT(FreeFMUstate(c, &state2) == fmi2OK && state2 == NULL, "free state 2");

        /* a non-finite input: discard, outputs of the last good step kept */
        if (n_in > 0) {
            EXPECT(SetReal(c, in, 1, &nan_value) == fmi2OK, "set NaN");
            EXPECT(DoStep(c, (double)steps * 1e-3, 1e-3, fmi2True) == fmi2Discard, "NaN input: discard");
            EXPECT(GetReal(c, out, n_out, y2) == fmi2OK, "outputs after the discard");
            EXPECT(memcmp(y, y2, n_out * sizeof(double)) == 0, "outputs kept after the discard");
            EXPECT(DoStep(c, (double)steps * 1e-3, 1e-3, fmi2True) == fmi2Error, "no step after a discard");
        }
        EXPECT(Terminate(c) == fmi2OK, "fmi2Terminate");
        EXPECT(SetReal(c, in, n_in, u) == (n_in > 0 ? fmi2Error : fmi2OK), "no set after terminate");
        EXPECT(Reset(c) == fmi2OK, "fmi2Reset");
        FreeInstance(c);

        /* a bad parameter: exitInitializationMode fails, every step is refused */
        c2 = Instantiate("bad", fmi2CoSimulation, argv[2], "", &cb, fmi2False, fmi2False);
        EXPECT(c2 != NULL, "second instance");
        if (c2 == NULL) return 1;
        SetupExperiment(c2, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        EnterInitializationMode(c2);
        if (has_int) SetInteger(c2, &int_vr, 1, &int_value);
        EXPECT(SetReal(c2, &bad_vr, 1, &bad_value) == fmi2OK, "set the bad parameter");
        EXPECT(ExitInitializationMode(c2) == fmi2Error, "bad parameter: exitInitializationMode error");
        EXPECT(DoStep(c2, 0.0, 1e-3, fmi2True) == fmi2Error, "bad parameter: no step");
        FreeInstance(c2);
    }
    dlclose(lib);
    if (failures) {
        printf("host: %d failures\n", failures);
        return 1;
    }
    printf("host: ok\n");
    return 0;
}
