/* replay: one FMU binary on recorded inputs, its outputs written after every step.
 *
 *     replay LIBRARY GUID CASE OUT
 *
 * The same C99 program for every platform (tests/test_native_platforms.py compiles it with
 * gcc, x86_64-w64-mingw32-gcc and aarch64-linux-gnu-gcc, and runs it natively, under wine64
 * and under qemu-aarch64): LoadLibrary on Windows, dlopen elsewhere.  CASE is doubles in the
 * machine's (little-endian) byte order:
 *
 *     n_params n_inputs n_outputs n_steps h
 *     n_params x (value reference, is_integer, value)     set before initialization
 *     n_inputs x (value reference)                        Real inputs, set before each step
 *     n_outputs x (value reference, is_integer)
 *     n_steps x n_inputs values
 *
 * Each step sets the inputs, calls fmi2DoStep(k h, h) and appends the outputs (doubles) to
 * OUT.  Any status but fmi2OK ends the run with exit status 1 and the FMU's messages on
 * stderr.  Compiled with -DREPLAY_FMI3 (and the FMI 3.0 headers) it is an FMI 3.0 host doing
 * the same through the fmi3 functions (GUID: the instantiationToken). */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
typedef HMODULE Library;
static Library open_library(const char *path) { return LoadLibraryA(path); }
static void *symbol(Library lib, const char *name) { return (void *)GetProcAddress(lib, name); }
#else
#include <dlfcn.h>
typedef void *Library;
static Library open_library(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *symbol(Library lib, const char *name) { return dlsym(lib, name); }
#endif

static void *need(Library lib, const char *name)
{
    void *f = symbol(lib, name);
    if (f == NULL) {
        fprintf(stderr, "replay: the library exports no %s\n", name);
        exit(2);
    }
    return f;
}

static double *read_doubles(FILE *f, size_t n)
{
    double *p = malloc((n ? n : 1) * sizeof *p);
    if (p == NULL || fread(p, sizeof *p, n, f) != n) {
        fprintf(stderr, "replay: the case file is too short\n");
        exit(2);
    }
    return p;
}

/* The FMI calls the replay makes, for FMI 2.0 or (REPLAY_FMI3) FMI 3.0; each returns the
 * status (0 = OK). */
#ifdef REPLAY_FMI3
#include "fmi3Functions.h"

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message)
{
    (void)env;
    fprintf(stderr, "replay [%s, status %d]: %s\n", category, (int)status, message);
}

static fmi3Instance c;
static fmi3SetFloat64TYPE *set_real_;
static fmi3SetInt32TYPE *set_integer_;
static fmi3GetFloat64TYPE *get_real_;
static fmi3GetInt32TYPE *get_integer_;
static fmi3EnterInitializationModeTYPE *enter_;
static fmi3ExitInitializationModeTYPE *leave_;
static fmi3DoStepTYPE *do_step_;
static fmi3TerminateTYPE *terminate_;
static fmi3FreeInstanceTYPE *free_instance_;

static int instantiate(Library lib, const char *token)
{
    fmi3InstantiateCoSimulationTYPE *inst =
        (fmi3InstantiateCoSimulationTYPE *)need(lib, "fmi3InstantiateCoSimulation");
    set_real_ = (fmi3SetFloat64TYPE *)need(lib, "fmi3SetFloat64");
    set_integer_ = (fmi3SetInt32TYPE *)need(lib, "fmi3SetInt32");
    get_real_ = (fmi3GetFloat64TYPE *)need(lib, "fmi3GetFloat64");
    get_integer_ = (fmi3GetInt32TYPE *)need(lib, "fmi3GetInt32");
    enter_ = (fmi3EnterInitializationModeTYPE *)need(lib, "fmi3EnterInitializationMode");
    leave_ = (fmi3ExitInitializationModeTYPE *)need(lib, "fmi3ExitInitializationMode");
    do_step_ = (fmi3DoStepTYPE *)need(lib, "fmi3DoStep");
    terminate_ = (fmi3TerminateTYPE *)need(lib, "fmi3Terminate");
    free_instance_ = (fmi3FreeInstanceTYPE *)need(lib, "fmi3FreeInstance");
    c = inst("replay", token, NULL, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL,
             logger, NULL);
    return c != NULL;
}
static int set_real(const unsigned *vr, size_t n, const double *v) { return set_real_(c, vr, n, v, n); }
static int set_integer(unsigned vr, int v) { return set_integer_(c, &vr, 1, &v, 1); }
static int get_real(unsigned vr, double *v) { return get_real_(c, &vr, 1, v, 1); }
static int get_integer(unsigned vr, int *v) { return get_integer_(c, &vr, 1, v, 1); }
static int enter(void) { return enter_(c, fmi3False, 0.0, 0.0, fmi3False, 0.0); }
static int leave(void) { return leave_(c); }
static int do_step(double t, double h)
{
    fmi3Boolean event, terminate, early;
    fmi3Float64 last;
    return do_step_(c, t, h, fmi3True, &event, &terminate, &early, &last);
}
static int finish(void)
{
    int st = terminate_(c);
    free_instance_(c);
    return st;
}
#else
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    va_list args;
    (void)env;
    va_start(args, message);
    fprintf(stderr, "%s [%s, status %d]: ", name, category, (int)status);
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static fmi2Component c;
static fmi2SetupExperimentTYPE *setup_;
static fmi2EnterInitializationModeTYPE *enter_;
static fmi2ExitInitializationModeTYPE *leave_;
static fmi2SetRealTYPE *set_real_;
static fmi2SetIntegerTYPE *set_integer_;
static fmi2GetRealTYPE *get_real_;
static fmi2GetIntegerTYPE *get_integer_;
static fmi2DoStepTYPE *do_step_;
static fmi2TerminateTYPE *terminate_;
static fmi2FreeInstanceTYPE *free_instance_;
static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static int instantiate(Library lib, const char *guid)
{
    fmi2InstantiateTYPE *inst = (fmi2InstantiateTYPE *)need(lib, "fmi2Instantiate");
    setup_ = (fmi2SetupExperimentTYPE *)need(lib, "fmi2SetupExperiment");
    enter_ = (fmi2EnterInitializationModeTYPE *)need(lib, "fmi2EnterInitializationMode");
    leave_ = (fmi2ExitInitializationModeTYPE *)need(lib, "fmi2ExitInitializationMode");
    set_real_ = (fmi2SetRealTYPE *)need(lib, "fmi2SetReal");
    set_integer_ = (fmi2SetIntegerTYPE *)need(lib, "fmi2SetInteger");
    get_real_ = (fmi2GetRealTYPE *)need(lib, "fmi2GetReal");
    get_integer_ = (fmi2GetIntegerTYPE *)need(lib, "fmi2GetInteger");
    do_step_ = (fmi2DoStepTYPE *)need(lib, "fmi2DoStep");
    terminate_ = (fmi2TerminateTYPE *)need(lib, "fmi2Terminate");
    free_instance_ = (fmi2FreeInstanceTYPE *)need(lib, "fmi2FreeInstance");
    c = inst("replay", fmi2CoSimulation, guid, "", &callbacks, fmi2False, fmi2False);
    return c != NULL && setup_(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK;
}
static int set_real(const unsigned *vr, size_t n, const double *v) { return set_real_(c, vr, n, v); }
static int set_integer(unsigned vr, int v) { return set_integer_(c, &vr, 1, &v); }
static int get_real(unsigned vr, double *v) { return get_real_(c, &vr, 1, v); }
static int get_integer(unsigned vr, int *v) { return get_integer_(c, &vr, 1, v); }
static int enter(void) { return enter_(c); }
static int leave(void) { return leave_(c); }
static int do_step(double t, double h) { return do_step_(c, t, h, fmi2True); }
static int finish(void)
{
    int st = terminate_(c);
    free_instance_(c);
    return st;
}
#endif

#define CHECK(call)                                                                  \
    do {                                                                             \
        int st_ = (call);                                                            \
        if (st_ != 0) {                                                              \
            fprintf(stderr, "replay: %s returned %d at step %ld\n", #call, (int)st_, k); \
            return 1;                                                                \
        }                                                                            \
    } while (0)

int main(int argc, char **argv)
{
    Library lib;
    FILE *in, *out;
    double *head, *params, *in_vr, *out_spec, *inputs;
    size_t n_params, n_inputs, n_outputs, i;
    long n_steps, k = -1;
    double h;
    unsigned *vr_in;
    double *row;
    if (argc != 5) {
        fprintf(stderr, "usage: replay LIBRARY GUID CASE OUT\n");
        return 2;
    }
    lib = open_library(argv[1]);
    if (lib == NULL) {
        fprintf(stderr, "replay: cannot load %s\n", argv[1]);
        return 2;
    }
    in = fopen(argv[3], "rb");
    out = fopen(argv[4], "wb");
    if (in == NULL || out == NULL) {
        fprintf(stderr, "replay: cannot open %s or %s\n", argv[3], argv[4]);
        return 2;
    }
    head = read_doubles(in, 5);
    n_params = (size_t)head[0];
    n_inputs = (size_t)head[1];
    n_outputs = (size_t)head[2];
    n_steps = (long)head[3];
    h = head[4];
    params = read_doubles(in, 3 * n_params);
    in_vr = read_doubles(in, n_inputs);
    out_spec = read_doubles(in, 2 * n_outputs);
    inputs = read_doubles(in, n_inputs * (size_t)n_steps);
    fclose(in);
    vr_in = malloc((n_inputs ? n_inputs : 1) * sizeof *vr_in);
    row = malloc((n_outputs ? n_outputs : 1) * sizeof *row);
    for (i = 0; i < n_inputs; i++)
        vr_in[i] = (unsigned)in_vr[i];
    if (!instantiate(lib, argv[2])) {
        fprintf(stderr, "replay: instantiation failed\n");
        return 1;
    }
    for (i = 0; i < n_params; i++) {
        unsigned vr = (unsigned)params[3 * i];
        if (params[3 * i + 1] != 0.0)
            CHECK(set_integer(vr, (int)params[3 * i + 2]));
        else
            CHECK(set_real(&vr, 1, &params[3 * i + 2]));
    }
    CHECK(enter());
    CHECK(leave());
    for (k = 0; k < n_steps; k++) {
        if (n_inputs)
            CHECK(set_real(vr_in, n_inputs, inputs + (size_t)k * n_inputs));
        CHECK(do_step((double)k * h, h));
        for (i = 0; i < n_outputs; i++) {
            unsigned vr = (unsigned)out_spec[2 * i];
            if (out_spec[2 * i + 1] != 0.0) {
                int v;
                CHECK(get_integer(vr, &v));
                row[i] = (double)v;
            } else {
                CHECK(get_real(vr, &row[i]));
            }
        }
        if (fwrite(row, sizeof *row, n_outputs, out) != n_outputs) {
            fprintf(stderr, "replay: cannot write %s\n", argv[4]);
            return 2;
        }
    }
    CHECK(finish());
    fclose(out);
    free(head), free(params), free(in_vr), free(out_spec), free(inputs), free(vr_in), free(row);
    return 0;
}
