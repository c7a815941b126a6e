/* LeaderTrajectory: the leader robot's reference motion.
 *
 * The C counterpart of fmu_sources/LeaderTrajectory/LeaderTrajectory.py, a thin wrapper: the
 * curves are trajectory.c (the port of core/trajectory.py), the variables model_variables.h
 * (generated from the Python wrapper's VARIABLES).
 */
#include <stdio.h>

#include "fmi.h"
#include "model_variables.h"
#include "params.h"
#include "shortest_repr.h"
#include "trajectory.h"

#define V(name) (inst->v[VR_##name])
enum { EXTRA_T0, N_EXTRA };

static int validate(Instance *inst)
{
    double p = V(profile);
    if (!(p == 0 || p == 1 || p == 2 || p == 3 || p == 4)) {
        log_error(inst, "profile = %d must be 0 (line), 1 (circle), 2 (sinusoid), 3 (eight) or 4 (input)",
                  (int)p);
        return 1;
    }
    return 0;
}

static void set(Instance *inst, double t)
{
    double out[7], theta_prev = V(theta);
    leader_state((int)V(profile), t - inst->extra[EXTRA_T0], V(x0), V(y0), V(theta0), V(v_ref),
                 V(radius), V(amplitude), V(wavelength), V(size), V(period), &theta_prev, out);
    V(x) = out[0];
    V(y) = out[1];
    V(theta) = out[2];
    V(v) = out[3];
    V(omega) = out[4];
    V(v_dot) = out[5];
    V(omega_dot) = out[6];
}

static void start(Instance *inst, double start_time)
{
    inst->extra[EXTRA_T0] = start_time;
    if ((int)V(profile) == PROFILE_INPUT) {
        V(x) = V(x0);
        V(y) = V(y0);
        V(theta) = V(theta0);
        V(v) = V(v_in);
        V(omega) = V(omega_in);
        V(v_dot) = V(omega_dot) = 0.0;
    } else {
        set(inst, start_time);
    }
}

/* v_in and omega_in are read only in the input profile */
static int leader_bad_inputs(Instance *inst)
{
    return (int)V(profile) == PROFILE_INPUT && bad_inputs(inst);
}

static int step(Instance *inst, double current_time, double step_size)
{
    if ((int)V(profile) == PROFILE_INPUT) {
        double v = V(v_in), w = V(omega_in), pose[3];
        unicycle_step(V(x), V(y), V(theta), v, w, step_size, pose);
        V(x) = pose[0];
        V(y) = pose[1];
        V(theta) = pose[2];
        V(v_dot) = (v - V(v)) / step_size;
        V(omega_dot) = (w - V(omega)) / step_size;
        V(v) = v;
        V(omega) = w;
    } else {
        set(inst, current_time + step_size);
    }
    return 1;
}

/* LeaderTrajectory.py's check_state and check_extra_state: a profile, a finite start time. */
static int check_state(const Instance *inst, const double *v, const double *extra, char *message)
{
    char r[REPR_SIZE];
    double p = v[VR_profile];
    (void)inst;
    if (!(p == 0 || p == 1 || p == 2 || p == 3 || p == 4)) {
        snprintf(message, MESSAGE_SIZE, "state value of profile = %d must be 0 to 4", (int)p);
        return 1;
    }
    if (!finite_value(extra[EXTRA_T0])) {
        snprintf(message, MESSAGE_SIZE, "state 'extra': start time t0 = %s s is not a finite number",
                 repr_real(extra[EXTRA_T0], r));
        return 1;
    }
    return 0;
}

const Model MODEL = {MODEL_IDENTIFIER, MODEL_GUID, VARIABLES, N_VARIABLES, N_EXTRA, 0,
                     validate, start, leader_bad_inputs, step, check_state};
