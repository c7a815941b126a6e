/* Range checks of parameters: the C port of src/formation_fmu/core/params.py (the checks).
 *
 * Each function returns 0 when the value is admissible, else 1 with the message of the
 * Python function (naming the variable and the value) written to message[MESSAGE_SIZE].
 */
#ifndef NATIVE_PARAMS_H
#define NATIVE_PARAMS_H

#include "native.h"

#define MESSAGE_SIZE 512

/* The check of a parameter (core/params.py): CHECK_FINITE is the default of fmi.py. */
typedef enum { CHECK_NONE, CHECK_FINITE, CHECK_POSITIVE, CHECK_NONNEGATIVE, CHECK_NONZERO } VariableCheck;

NATIVE_INTERNAL int check_finite(const char *name, double value, char *message);
NATIVE_INTERNAL int check_positive(const char *name, double value, char *message);
NATIVE_INTERNAL int check_nonnegative(const char *name, double value, char *message);
/* LeaderTrajectory.py's _check_nonzero: finite and != 0. */
NATIVE_INTERNAL int check_nonzero(const char *name, double value, char *message);

/* The check a variable declares (VariableCheck), by its code. */
NATIVE_INTERNAL int check_variable(VariableCheck check, const char *name, double value, char *message);

#endif
