/* TransportDelay: the robot link's sample delay offline, y(t_k) = u(t_(k - steps)).
 *
 * The C counterpart of fmu_sources/TransportDelay/TransportDelay.py, a thin wrapper: the
 * register is delay.c (the port of core/delay.py), the variables model_variables.h
 * (generated from the Python wrapper's VARIABLES).  The internal state is the register's
 * head and its ring, sized for the longest delay (the FMU state has a fixed size:
 * 1 + 2 MAX_STEPS doubles, 1.6 MB; only the first 2 steps of the ring are used).
 */
#include <stdio.h>

#include "delay.h"
#include "fmi.h"
#include "model_variables.h"
#include "params.h"
#include "shortest_repr.h"

#define V(name) (inst->v[VR_##name])
enum { N_EXTRA = 1 + 2 * MAX_STEPS };      /* head, then the ring (tau_l, tau_r) per entry */

static int validate(Instance *inst)
{
    char message[MESSAGE_SIZE];
    if (check_steps((long)V(steps), message)) {
        log_error(inst, "%s", message);
        return 1;
    }
    return 0;
}

static void start(Instance *inst, double start_time)
{
    /* also called in initialization mode, before validate: a register of 1 .. MAX_STEPS */
    long steps = (long)V(steps);
    (void)start_time;
    if (steps < 1) steps = 1;
    if (steps > MAX_STEPS) steps = MAX_STEPS;
    inst->extra[0] = 0.0;
    initial_line(inst->extra + 1, steps, V(tau_l0), V(tau_r0));
    V(tau_l) = V(tau_l0);
    V(tau_r) = V(tau_r0);
}

static int step(Instance *inst, double current_time, double step_size)
{
    double out[2];
    (void)current_time;
    (void)step_size;
    inst->extra[0] = (double)shift(inst->extra + 1, (long)V(steps), (long)inst->extra[0],
                                   V(tau_l_in), V(tau_r_in), out);
    V(tau_l) = out[0];
    V(tau_r) = out[1];
    return 1;
}

/* TransportDelay.py's check_extra_state: steps in range, the head one of its entries, the
 * register's 2 steps numbers finite. */
static int check_state(const Instance *inst, const double *v, const double *extra, char *message)
{
    char r[REPR_SIZE];
    long steps = (long)v[VR_steps], k;
    (void)inst;
    if (check_steps(steps, message)) return 1;
    if (!(extra[0] >= 0 && extra[0] < (double)steps && extra[0] == (double)(long)extra[0])) {
        snprintf(message, MESSAGE_SIZE, "state 'extra': head = %s is not an entry of a "
                 "register of %ld", repr_real(extra[0], r), steps);
        return 1;
    }
    for (k = 0; k < 2 * steps; k++) {
        if (!finite_value(extra[1 + k])) {
            snprintf(message, MESSAGE_SIZE, "state 'extra': register entry %ld %s = %s is not a "
                     "finite number", k / 2, k % 2 ? "tau_r" : "tau_l", repr_real(extra[1 + k], r));
            return 1;
        }
    }
    return 0;
}

const Model MODEL = {MODEL_IDENTIFIER, MODEL_GUID, VARIABLES, N_VARIABLES, N_EXTRA, 0,
                     validate, start, NULL, step, check_state};
