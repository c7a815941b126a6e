/* FormationController: sliding-mode formation law with computed torque.
 *
 * The C counterpart of fmu_sources/FormationController/FormationController.py, a thin
 * wrapper: the law is formation.c (the port of core/formation.py, with plant.c's
 * computed_torque), the variables model_variables.h (generated from the Python wrapper's
 * VARIABLES).  Sampled: the torques computed from the inputs at t are the outputs at t + h.
 */
#include <math.h>

#include "formation.h"
#include "fmi.h"
#include "model_variables.h"
#include "shortest_repr.h"

#define V(name) (inst->v[VR_##name])
enum { WARN_SINGULAR, N_WARNINGS };

static void start(Instance *inst, double start_time)
{
    (void)inst;
    (void)start_time;
}

static int step(Instance *inst, double current_time, double step_size)
{
    Gains gains;
    RobotParams robot;
    ControlOutput out;
    double rp[2];
    char r1[REPR_SIZE], r2[REPR_SIZE], r3[REPR_SIZE], r4[REPR_SIZE], r5[REPR_SIZE];
    (void)step_size;
    gains.k1 = V(k1); gains.k2 = V(k2); gains.k3 = V(k3); gains.l1 = V(l1); gains.l2 = V(l2);
    gains.p1 = V(p1); gains.p2 = V(p2); gains.kappa1 = V(kappa1); gains.epsilon = V(epsilon);
    robot.m = V(m); robot.I = V(I); robot.r = V(r); robot.b = V(b); robot.d = V(d);
    out = control(V(x_l), V(y_l), V(theta_l), V(v_l), V(omega_l), V(v_dot_l), V(omega_dot_l),
                  V(x_f), V(y_f), V(theta_f), V(v_f), V(omega_f), V(rho_d), V(phi_d), &gains,
                  &robot, V(g_min), V(tau_max));
    V(tau_l) = out.tau_l;
    V(tau_r) = out.tau_r;
    V(s1) = out.s1;
    V(s2) = out.s2;
    V(x_e) = out.x_e;
    V(y_e) = out.y_e;
    V(theta_e) = out.theta_e;
    V(det_G) = out.det_G;
    formation_measures(V(x_l), V(y_l), V(theta_l), V(x_f), V(y_f), rp);
    V(rho) = rp[0];
    V(phi) = rp[1];
    if (out.regularized && !warned(inst, WARN_SINGULAR))   /* format only once */
        warn_once(inst, WARN_SINGULAR,
                  "det G = %s m below g_min = %s m at t = %s s (v_l = %s m/s, D_f = %s m): the "
                  "leader is stopped or |D_f| is small; the solve is regularized and the torques "
                  "stay bounded (reported once)",
                  repr_real(out.det_G, r1), repr_real(V(g_min), r2), repr_real(current_time, r3),
                  repr_real(V(v_l), r4), repr_real(V(rho_d) * cos(V(phi_d)), r5));
    return 1;
}

const Model MODEL = {MODEL_IDENTIFIER, MODEL_GUID, VARIABLES, N_VARIABLES, 0, N_WARNINGS,
                     NULL, start, NULL, step, NULL};
