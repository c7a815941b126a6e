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
 * stderr. */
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

#define CHECK(call)                                                                  \
    do {                                                                             \
        fmi2Status st_ = (call);                                                     \
        if (st_ != fmi2OK) {                                                         \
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
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    fmi2ValueReference *vr_in;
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
        vr_in[i] = (fmi2ValueReference)in_vr[i];
    {
        fmi2InstantiateTYPE *instantiate = (fmi2InstantiateTYPE *)need(lib, "fmi2Instantiate");
        fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)need(lib, "fmi2SetupExperiment");
        fmi2EnterInitializationModeTYPE *enter =
            (fmi2EnterInitializationModeTYPE *)need(lib, "fmi2EnterInitializationMode");
        fmi2ExitInitializationModeTYPE *leave =
            (fmi2ExitInitializationModeTYPE *)need(lib, "fmi2ExitInitializationMode");
        fmi2SetRealTYPE *set_real = (fmi2SetRealTYPE *)need(lib, "fmi2SetReal");
        fmi2SetIntegerTYPE *set_integer = (fmi2SetIntegerTYPE *)need(lib, "fmi2SetInteger");
        fmi2GetRealTYPE *get_real = (fmi2GetRealTYPE *)need(lib, "fmi2GetReal");
        fmi2GetIntegerTYPE *get_integer = (fmi2GetIntegerTYPE *)need(lib, "fmi2GetInteger");
        fmi2DoStepTYPE *do_step = (fmi2DoStepTYPE *)need(lib, "fmi2DoStep");
        fmi2TerminateTYPE *terminate = (fmi2TerminateTYPE *)need(lib, "fmi2Terminate");
        fmi2FreeInstanceTYPE *free_instance = (fmi2FreeInstanceTYPE *)need(lib, "fmi2FreeInstance");
        c = instantiate("replay", fmi2CoSimulation, argv[2], "", &callbacks, fmi2False, fmi2False);
        if (c == NULL) {
            fprintf(stderr, "replay: fmi2Instantiate failed\n");
            return 1;
        }
        CHECK(setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        for (i = 0; i < n_params; i++) {
            fmi2ValueReference vr = (fmi2ValueReference)params[3 * i];
            if (params[3 * i + 1] != 0.0) {
                fmi2Integer v = (fmi2Integer)params[3 * i + 2];
                CHECK(set_integer(c, &vr, 1, &v));
            } else {
                CHECK(set_real(c, &vr, 1, &params[3 * i + 2]));
            }
        }
        CHECK(enter(c));
        CHECK(leave(c));
        for (k = 0; k < n_steps; k++) {
            if (n_inputs)
                CHECK(set_real(c, vr_in, n_inputs, inputs + (size_t)k * n_inputs));
            CHECK(do_step(c, (double)k * h, h, fmi2True));
            for (i = 0; i < n_outputs; i++) {
                fmi2ValueReference vr = (fmi2ValueReference)out_spec[2 * i];
                if (out_spec[2 * i + 1] != 0.0) {
                    fmi2Integer v;
                    CHECK(get_integer(c, &vr, 1, &v));
                    row[i] = (double)v;
                } else {
                    CHECK(get_real(c, &vr, 1, &row[i]));
                }
            }
            if (fwrite(row, sizeof *row, n_outputs, out) != n_outputs) {
                fprintf(stderr, "replay: cannot write %s\n", argv[4]);
                return 2;
            }
        }
        CHECK(terminate(c));
        free_instance(c);
    }
    fclose(out);
    free(head), free(params), free(in_vr), free(out_spec), free(inputs), free(vr_in), free(row);
    return 0;
}
