/* A non-Python host for tests/test_clean_exit.py: it links no libpython (the test preloads
 * it), so the first FMU library initializes Python and finalizes it at exit.
 *
 * Usage: exit_host LIBRARY GUID RESOURCE_URI [LIBRARY GUID RESOURCE_URI ...]
 * For each FMU: instantiate, set up, initialize, 10 steps of 1 ms, terminate, free; then
 * return from main (exit through exit() and the libraries' destructors).  Prints one line
 * per FMU; exit status 0 when every call returned fmi2OK.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    (void)category;
    printf("[%s %d] %s\n", name, (int)status, message);
}

#define LOAD(var, type, symbol)                                   \
    type *var = (type *)dlsym(lib, symbol);                       \
    if (var == NULL) {                                            \
        printf("%s: no %s\n", argv[i], symbol);                   \
        return 1;                                                 \
    }

int main(int argc, char **argv)
{
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    int failed = 0;
    if (argc < 4 || (argc - 1) % 3 != 0) {
        printf("usage: %s LIBRARY GUID RESOURCE_URI ...\n", argv[0]);
        return 2;
    }
    for (int i = 1; i < argc; i += 3) {
        void *lib = dlopen(argv[i], RTLD_NOW | RTLD_LOCAL);
        if (lib == NULL) {
            printf("%s\n", dlerror());
            return 1;
        }
        LOAD(instantiate, fmi2InstantiateTYPE, "fmi2Instantiate")
        LOAD(setup, fmi2SetupExperimentTYPE, "fmi2SetupExperiment")
        LOAD(enter, fmi2EnterInitializationModeTYPE, "fmi2EnterInitializationMode")
        LOAD(leave, fmi2ExitInitializationModeTYPE, "fmi2ExitInitializationMode")
        LOAD(step, fmi2DoStepTYPE, "fmi2DoStep")
        LOAD(terminate, fmi2TerminateTYPE, "fmi2Terminate")
        LOAD(free_instance, fmi2FreeInstanceTYPE, "fmi2FreeInstance")
        fmi2Component c = instantiate("c", fmi2CoSimulation, argv[i + 1], argv[i + 2], &cb,
                                      fmi2False, fmi2True);
        if (c == NULL) {
            printf("%s: fmi2Instantiate failed\n", argv[i]);
            return 1;
        }
        int ok = setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK && enter(c) == fmi2OK
                 && leave(c) == fmi2OK;
        for (int k = 0; ok && k < 10; k++) {
            ok = step(c, k * 1e-3, 1e-3, fmi2True) == fmi2OK;
        }
        ok = ok && terminate(c) == fmi2OK;
        free_instance(c);
        printf("%s: %s\n", argv[i], ok ? "ok" : "failed");
        failed |= !ok;
    }
    return failed;
}
