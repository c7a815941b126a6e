/* What fmi3.c and fmi3_refused.c share: the FMI 3.0 FMUs' layer over fmi.c (-DNATIVE_FMI3). */
#ifndef FMI3_LAYER_H
#define FMI3_LAYER_H

#include "fmi.h"
#include "fmi3Functions.h"

#define INST(i) ((Instance *)(i))
#define ST(expr) ((fmi3Status)(expr))

/* fmi3Error with a message: *function* is not something these FMUs do (NULL: no message). */
NATIVE_INTERNAL fmi3Status refuse(fmi3Instance instance, const char *function, const char *why);

#define NO_EVENT_MODE "the FMU has no event mode (hasEventMode = false)"
#define NO_CLOCKS "the FMU has no clocks"
#define CS_ONLY "the FMU is a co-simulation FMU only"

#endif
