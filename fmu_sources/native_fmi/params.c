/* Range checks: the C port of src/formation_fmu/core/params.py (see params.h). */
#include <stdio.h>

#include "params.h"
#include "shortest_repr.h"

int check_finite(const char *name, double value, char *message)
{
    char r[REPR_SIZE];
    if (!finite_value(value)) {
        snprintf(message, MESSAGE_SIZE, "%s = %s is not a finite number", name, repr_real(value, r));
        return 1;
    }
    return 0;
}

int check_positive(const char *name, double value, char *message)
{
    char r[REPR_SIZE];
    if (check_finite(name, value, message)) return 1;
    if (!(value > 0.0)) {
        snprintf(message, MESSAGE_SIZE, "%s = %s must be > 0", name, repr_real(value, r));
        return 1;
    }
    return 0;
}

int check_nonnegative(const char *name, double value, char *message)
{
    char r[REPR_SIZE];
    if (check_finite(name, value, message)) return 1;
    if (value < 0.0) {
        snprintf(message, MESSAGE_SIZE, "%s = %s must be >= 0", name, repr_real(value, r));
        return 1;
    }
    return 0;
}

int check_nonzero(const char *name, double value, char *message)
{
    char r[REPR_SIZE];
    if (!finite_value(value) || value == 0.0) {
        snprintf(message, MESSAGE_SIZE, "%s = %s must be finite and non-zero", name, repr_real(value, r));
        return 1;
    }
    return 0;
}

int check_variable(VariableCheck check, const char *name, double value, char *message)
{
    switch (check) {
    case CHECK_NONE: return 0;
    case CHECK_FINITE: return check_finite(name, value, message);
    case CHECK_POSITIVE: return check_positive(name, value, message);
    case CHECK_NONNEGATIVE: return check_nonnegative(name, value, message);
    case CHECK_NONZERO: return check_nonzero(name, value, message);
    }
    snprintf(message, MESSAGE_SIZE, "%s: unknown check %d", name, (int)check);
    return 1;
}
