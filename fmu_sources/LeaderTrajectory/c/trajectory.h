/* Leader trajectories: the C port of src/formation_fmu/core/trajectory.py, function for
 * function (same names, same operations in the same order, so the same bits). */
#ifndef NATIVE_TRAJECTORY_H
#define NATIVE_TRAJECTORY_H

#include "native.h"

/* Profile codes (trajectory.PROFILES). */
enum { PROFILE_LINE = 0, PROFILE_CIRCLE = 1, PROFILE_SINUSOID = 2, PROFILE_EIGHT = 3, PROFILE_INPUT = 4 };

/* trajectory._curve: out = (px, py, x', y', x'', y'', x''', y''') of profile 2 or 3; 0, or 1
 * for a profile without a closed-form curve (Python raises ValueError). */
NATIVE_INTERNAL int curve(int profile, double t, double v_ref, double radius, double amplitude,
                          double wavelength, double size, double period, double out[8]);

/* trajectory._initial_heading: heading of the local curve at t = 0. */
NATIVE_INTERNAL double initial_heading(int profile, double v_ref, double radius, double amplitude,
                                       double wavelength, double size, double period);

/* trajectory.leader_state: out = (x, y, theta, v, omega, v_dot, omega_dot); theta_prev NULL is
 * Python's None. */
NATIVE_INTERNAL void leader_state(int profile, double t, double x0, double y0, double theta0,
                                  double v_ref, double radius, double amplitude, double wavelength,
                                  double size, double period, const double *theta_prev,
                                  double out[7]);

/* trajectory.unicycle_step: out = (x, y, theta) after h at constant (v, omega). */
NATIVE_INTERNAL void unicycle_step(double x, double y, double theta, double v, double omega,
                                   double h, double out[3]);

#endif
