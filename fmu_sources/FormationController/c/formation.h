/* Formation geometry, sliding surface and control law: the C port of
 * src/formation_fmu/core/formation.py, function for function (same names, same operations in
 * the same order).  Tuples of the Python functions are structs or output arrays here. */
#ifndef NATIVE_FORMATION_H
#define NATIVE_FORMATION_H

#include "native.h"

/* formation.SurfaceTerms */
typedef struct {
    double x_e, y_e, theta_e, s_x, s_y, s_theta, alpha, T, s1, s2, g12, g22, h1, h2;
} SurfaceTerms;

/* formation.ControlOutput */
typedef struct {
    double tau_l, tau_r, v_dot_star, omega_dot_star, s1, s2, x_e, y_e, theta_e, det_G;
    int regularized;
} ControlOutput;

/* params.Gains and params.RobotParams */
typedef struct { double k1, k2, k3, l1, l2, p1, p2, kappa1, epsilon; } Gains;
typedef struct { double m, I, r, b, d; } RobotParams;

/* out = (D_f, D_l) */
NATIVE_INTERNAL void offsets(double rho_d, double phi_d, double out[2]);
/* out = (x_h, y_h, theta_h, x_h', y_h', theta_h') */
NATIVE_INTERNAL void virtual_follower(double x_f, double y_f, double theta_f, double v_f,
                                      double omega_f, double D_f, double out[6]);
/* out = (x_v, y_v, theta_v, x_v', y_v', theta_v') */
NATIVE_INTERNAL void virtual_leader(double x_l, double y_l, double theta_l, double v_l,
                                    double omega_l, double D_l, double out[6]);
NATIVE_INTERNAL double wrap_angle(double a);
/* out = (rho, phi) */
NATIVE_INTERNAL void formation_measures(double x_l, double y_l, double theta_l, double x_f,
                                        double y_f, double out[2]);
NATIVE_INTERNAL SurfaceTerms surface_terms(double x_l, double y_l, double theta_l, double v_l,
                                           double omega_l, double v_dot_l, double omega_dot_l,
                                           double x_f, double y_f, double theta_f, double v_f,
                                           double omega_f, double D_f, double D_l, double k1,
                                           double k2, double k3, double kappa1);
NATIVE_INTERNAL double switching(double s, double epsilon);
/* out = -L S - P sgn(S) */
NATIVE_INTERNAL void reaching_law(double s1, double s2, double l1, double l2, double p1,
                                  double p2, double epsilon, double out[2]);
/* out = (z1, z2); returns regularized */
NATIVE_INTERNAL int solve_g(double g12, double g22, double rhs1, double rhs2, double g_min,
                            double out[2]);
NATIVE_INTERNAL ControlOutput control(double x_l, double y_l, double theta_l, double v_l,
                                      double omega_l, double v_dot_l, double omega_dot_l,
                                      double x_f, double y_f, double theta_f, double v_f,
                                      double omega_f, double rho_d, double phi_d,
                                      const Gains *gains, const RobotParams *robot, double g_min,
                                      double tau_max);

#endif
