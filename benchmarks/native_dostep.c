/* fmi2DoStep of a native FMU in a C loop, no Python: the model's own cost per step.
 *
 * Usage: native_dostep LIBRARY GUID STEPS   (prints microseconds per fmi2DoStep)
 * Built and run by benchmarks/bench_native.py.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    (void)status;
    (void)category;
    printf("%s: %s\n", name, message);
}

int main(int argc, char **argv)
{
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    struct timespec a, b;
    fmi2Component c;
    long k, steps;
    void *lib;
    if (argc != 4) return 2;
    steps = strtol(argv[3], NULL, 10);
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) return 1;
    {
        fmi2InstantiateTYPE *instantiate = (fmi2InstantiateTYPE *)dlsym(lib, "fmi2Instantiate");
        fmi2EnterInitializationModeTYPE *enter = (fmi2EnterInitializationModeTYPE *)dlsym(lib, "fmi2EnterInitializationMode");
        fmi2ExitInitializationModeTYPE *exit_ = (fmi2ExitInitializationModeTYPE *)dlsym(lib, "fmi2ExitInitializationMode");
        fmi2DoStepTYPE *do_step = (fmi2DoStepTYPE *)dlsym(lib, "fmi2DoStep");
        fmi2FreeInstanceTYPE *free_instance = (fmi2FreeInstanceTYPE *)dlsym(lib, "fmi2FreeInstance");
        c = instantiate("bench", fmi2CoSimulation, argv[2], "", &cb, fmi2False, fmi2False);
        if (c == NULL || enter(c) != fmi2OK || exit_(c) != fmi2OK) return 1;
        clock_gettime(CLOCK_MONOTONIC, &a);
        for (k = 0; k < steps; k++)
            if (do_step(c, (double)k * 1e-3, 1e-3, fmi2True) != fmi2OK) return 1;
        clock_gettime(CLOCK_MONOTONIC, &b);
        printf("%.4f\n", ((double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec)) / (double)steps / 1e3);
        free_instance(c);
    }
    dlclose(lib);
    return 0;
}
