/* RobotPlant: dynamic model (1)-(4) of a differential-drive robot.
 *
 * The C counterpart of fmu_sources/RobotPlant/RobotPlant.py, a thin wrapper: the equations are
 * plant.c (the port of core/plant.py), the variables model_variables.h (generated from the
 * Python wrapper's VARIABLES).
 */
#include <stdio.h>

#include "fmi.h"
#include "model_variables.h"
#include "params.h"
#include "plant.h"
#include "shortest_repr.h"

#define V(name) (inst->v[VR_##name])
enum { N_EXTRA = 5 };      /* the integrator state (x, y, theta, v, omega) */

static void outputs(Instance *inst)
{
    const double *st = inst->extra;
    double a[2], ws[2];
    V(x) = st[0];
    V(y) = st[1];
    V(theta) = st[2];
    V(v) = st[3];
    V(omega) = st[4];
    accelerations(st[3], st[4], V(tau_l), V(tau_r), V(f1), V(f2), V(m), V(I), V(r), V(b), V(d), a);
    V(v_dot) = a[0];
    V(omega_dot) = a[1];
    wheel_speeds(st[3], st[4], V(r), V(b), ws);
    V(omega_wl) = ws[0];
    V(omega_wr) = ws[1];
}

static void start(Instance *inst, double start_time)
{
    (void)start_time;
    inst->extra[0] = V(x0);
    inst->extra[1] = V(y0);
    inst->extra[2] = V(theta0);
    inst->extra[3] = V(v0);
    inst->extra[4] = V(omega0);
    V(f1) = V(f1_ext);
    V(f2) = V(f2_ext);
    outputs(inst);
}

static int outputs_finite(const Instance *inst)
{
    size_t k;
    for (k = 0; k < N_VARIABLES; k++)
        if (VARIABLES[k].kind == KIND_OUTPUT && !finite_value(inst->v[k])) return 0;
    return 1;
}

static int step(Instance *inst, double current_time, double step_size)
{
    double state[5], saved_state[5], saved[N_VARIABLES], f[2], f_max[2], sigma[2];
    char message[MESSAGE_SIZE], r[REPR_SIZE], r2[REPR_SIZE], r3[REPR_SIZE];
    size_t k;
    int j;
    for (j = 0; j < 5; j++) state[j] = saved_state[j] = inst->extra[j];
    f_max[0] = V(f_m1);
    f_max[1] = V(f_m2);
    sigma[0] = V(sigma1);
    sigma[1] = V(sigma2);
    if (advance(state, current_time, step_size, V(h_max), V(h_d), V(tau_l), V(tau_r), V(f1_ext),
                V(f2_ext), (int64_t)V(seed), f_max, sigma, V(m), V(I), V(r), V(b), V(d), f,
                message)) {
        log_error(inst, "doStep at t = %s s refused: %s", repr_real(current_time, r), message);
        return 0;
    }
    for (k = 0; k < N_VARIABLES; k++) saved[k] = inst->v[k];
    for (j = 0; j < 5 && finite_value(state[j]); j++) {}
    if (j == 5) {
        for (j = 0; j < 5; j++) inst->extra[j] = state[j];
        V(f1) = f[0];
        V(f2) = f[1];
        outputs(inst);
        if (outputs_finite(inst)) return 1;
    }
    for (j = 0; j < 5; j++) inst->extra[j] = saved_state[j];
    for (k = 0; k < N_VARIABLES; k++)
        if (VARIABLES[k].kind == KIND_OUTPUT) inst->v[k] = saved[k];
    log_error(inst, "state became non-finite at t = %s s (tau_l = %s, tau_r = %s); step "
              "discarded, the state and outputs keep their values at the start of the step",
              repr_real(current_time + step_size, r), repr_real(V(tau_l), r2),
              repr_real(V(tau_r), r3));
    return 0;
}

/* RobotPlant.py's check_extra_state: the integrator state is five finite numbers. */
static int check_state(const Instance *inst, const double *v, const double *extra, char *message)
{
    static const char *NAMES[5] = {"x", "y", "theta", "v", "omega"};
    char r[REPR_SIZE];
    int j;
    (void)inst;
    (void)v;
    for (j = 0; j < 5; j++) {
        if (!finite_value(extra[j])) {
            snprintf(message, MESSAGE_SIZE, "state 'extra': integrator state %s = %s is not a "
                     "finite number", NAMES[j], repr_real(extra[j], r));
            return 1;
        }
    }
    return 0;
}

const Model MODEL = {MODEL_IDENTIFIER, MODEL_GUID, VARIABLES, N_VARIABLES, N_EXTRA, 0,
                     NULL, start, NULL, step, check_state};
