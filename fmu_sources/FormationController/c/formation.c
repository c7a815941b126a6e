/* Formation geometry (5)-(9), sliding surface (10), (14) and the control law: the C port of
 * src/formation_fmu/core/formation.py (see formation.h). */
#include <math.h>

#include "formation.h"
#include "plant.h"

void offsets(double rho_d, double phi_d, double out[2])
{
    out[0] = rho_d * cos(phi_d);
    out[1] = rho_d * sin(phi_d);
}

void virtual_follower(double x_f, double y_f, double theta_f, double v_f, double omega_f,
                      double D_f, double out[6])
{
    double c = cos(theta_f), s = sin(theta_f);
    out[0] = x_f + D_f * c;
    out[1] = y_f + D_f * s;
    out[2] = theta_f;
    out[3] = c * v_f - D_f * s * omega_f;
    out[4] = s * v_f + D_f * c * omega_f;
    out[5] = omega_f;
}

void virtual_leader(double x_l, double y_l, double theta_l, double v_l, double omega_l,
                    double D_l, double out[6])
{
    double c = cos(theta_l), s = sin(theta_l);
    out[0] = x_l + D_l * s;
    out[1] = y_l - D_l * c;
    out[2] = theta_l;
    out[3] = c * (v_l + D_l * omega_l);
    out[4] = s * (v_l + D_l * omega_l);
    out[5] = omega_l;
}

double wrap_angle(double a)
{
    return atan2(sin(a), cos(a));
}

/* rho: C's hypot; Python's math.hypot (CPython's own vector_norm) can differ in the last bit. */
void formation_measures(double x_l, double y_l, double theta_l, double x_f, double y_f, double out[2])
{
    double dx = x_l - x_f, dy = y_l - y_f;
    double c = cos(theta_l), s = sin(theta_l);
    out[0] = hypot(dx, dy);
    out[1] = atan2(-s * dx + c * dy, c * dx + s * dy);
}

SurfaceTerms surface_terms(double x_l, double y_l, double theta_l, double v_l, double omega_l,
                           double v_dot_l, double omega_dot_l, double x_f, double y_f,
                           double theta_f, double v_f, double omega_f, double D_f, double D_l,
                           double k1, double k2, double k3, double kappa1)
{
    SurfaceTerms st;
    double c = cos(theta_f), s = sin(theta_f);
    double cl = cos(theta_l), sl = sin(theta_l);
    double rh[6], rv[6];
    /* the virtual follower's acceleration without the z' part */
    double ww = omega_f * omega_f;
    double xh_dd0 = -s * omega_f * v_f - D_f * c * ww;
    double yh_dd0 = c * omega_f * v_f - D_f * s * ww;
    /* the virtual leader's acceleration */
    double vv = v_l + D_l * omega_l;
    double av = v_dot_l + D_l * omega_dot_l;
    double xv_dd = -sl * omega_l * vv + cl * av;
    double yv_dd = cl * omega_l * vv + sl * av;
    /* errors (9) and their derivatives: R_h (5), (6) less R_v (7), (8) */
    double x_e, y_e, th_e, xe_d, ye_d, the_d;
    virtual_follower(x_f, y_f, theta_f, v_f, omega_f, D_f, rh);
    virtual_leader(x_l, y_l, theta_l, v_l, omega_l, D_l, rv);
    x_e = rh[0] - rv[0];
    y_e = rh[1] - rv[1];
    th_e = wrap_angle(rh[2] - rv[2]);
    xe_d = rh[3] - rv[3];
    ye_d = rh[4] - rv[4];
    the_d = rh[5] - rv[5];
    /* sliding variables (10) and their derivatives (z' part excluded) */
    double s_x = xe_d + k1 * x_e;
    double s_y = ye_d + k2 * y_e;
    double s_t = the_d + k3 * th_e;
    double sx_d0 = xh_dd0 - xv_dd + k1 * xe_d;
    double sy_d0 = yh_dd0 - yv_dd + k2 * ye_d;
    double st_d0 = -omega_dot_l + k3 * the_d;
    /* alpha and T */
    double alpha = tanh(v_l / kappa1);
    double alpha_d = (1.0 - alpha * alpha) * v_dot_l / kappa1;
    double u = y_e * s_t;
    double T = tanh(u);
    double sech2 = 1.0 - T * T;
    double T_d0 = sech2 * (ye_d * s_t + y_e * st_d0);
    /* surface (14), multiplied out */
    double Ts = T * s_t;
    double s1 = c * s_x + s * s_y + s * Ts;
    double w = -s * s_x + c * s_y + c * Ts;
    double s2 = alpha * w;
    /* dS/dt with z' = 0 */
    double h1 = (-s * omega_f * s_x + c * sx_d0 + c * omega_f * s_y + s * sy_d0
                 + c * omega_f * Ts + s * (T_d0 * s_t + T * st_d0));
    double w_d0 = (-c * omega_f * s_x - s * sx_d0 - s * omega_f * s_y + c * sy_d0
                   - s * omega_f * Ts + c * (T_d0 * s_t + T * st_d0));
    double h2 = alpha_d * w + alpha * w_d0;
    /* G, the z' coefficients */
    double q = T + u * sech2;
    st.x_e = x_e;
    st.y_e = y_e;
    st.theta_e = th_e;
    st.s_x = s_x;
    st.s_y = s_y;
    st.s_theta = s_t;
    st.alpha = alpha;
    st.T = T;
    st.s1 = s1;
    st.s2 = s2;
    st.g12 = s * q;
    st.g22 = alpha * (D_f + c * q);
    st.h1 = h1;
    st.h2 = h2;
    return st;
}

double switching(double s, double epsilon)
{
    if (epsilon > 0.0) {
        double z = s / epsilon;
        return z > 1.0 ? 1.0 : (z < -1.0 ? -1.0 : z);
    }
    return s > 0.0 ? 1.0 : (s < 0.0 ? -1.0 : 0.0);
}

void reaching_law(double s1, double s2, double l1, double l2, double p1, double p2,
                  double epsilon, double out[2])
{
    out[0] = -l1 * s1 - p1 * switching(s1, epsilon);
    out[1] = -l2 * s2 - p2 * switching(s2, epsilon);
}

int solve_g(double g12, double g22, double rhs1, double rhs2, double g_min, double out[2])
{
    double z2;
    int reg;
    if (fabs(g22) >= g_min) {
        z2 = rhs2 / g22;
        reg = 0;
    } else {
        z2 = rhs2 * g22 / (g_min * g_min);
        reg = 1;
    }
    out[0] = rhs1 - g12 * z2;
    out[1] = z2;
    return reg;
}

ControlOutput control(double x_l, double y_l, double theta_l, double v_l, double omega_l,
                      double v_dot_l, double omega_dot_l, double x_f, double y_f, double theta_f,
                      double v_f, double omega_f, double rho_d, double phi_d, const Gains *gains,
                      const RobotParams *robot, double g_min, double tau_max)
{
    ControlOutput out;
    const Gains *g = gains;
    double D[2], r[2], zd[2], tau[2];
    SurfaceTerms st;
    int reg;
    offsets(rho_d, phi_d, D);
    st = surface_terms(x_l, y_l, theta_l, v_l, omega_l, v_dot_l, omega_dot_l,
                       x_f, y_f, theta_f, v_f, omega_f, D[0], D[1], g->k1, g->k2, g->k3, g->kappa1);
    reaching_law(st.s1, st.s2, g->l1, g->l2, g->p1, g->p2, g->epsilon, r);
    reg = solve_g(st.g12, st.g22, r[0] - st.h1, r[1] - st.h2, g_min, zd);
    computed_torque(zd[0], zd[1], v_f, omega_f, robot->m, robot->I, robot->r, robot->b, robot->d, tau);
    if (tau[0] > tau_max) tau[0] = tau_max;
    else if (tau[0] < -tau_max) tau[0] = -tau_max;
    if (tau[1] > tau_max) tau[1] = tau_max;
    else if (tau[1] < -tau_max) tau[1] = -tau_max;
    out.tau_l = tau[0];
    out.tau_r = tau[1];
    out.v_dot_star = zd[0];
    out.omega_dot_star = zd[1];
    out.s1 = st.s1;
    out.s2 = st.s2;
    out.x_e = st.x_e;
    out.y_e = st.y_e;
    out.theta_e = st.theta_e;
    out.det_G = st.g22;
    out.regularized = reg;
    return out;
}
