/* Differential-drive robot: the C port of src/formation_fmu/core/plant.py, function for
 * function (same names, same operations in the same order, so the same bits).  A state is
 * double[5] = (x, y, theta, v, omega); tuples returned by the Python functions are output
 * arrays here. */
#ifndef NATIVE_PLANT_H
#define NATIVE_PLANT_H

#include <stdint.h>

#include "native.h"

/* plant.MASK64 is implicit in uint64_t arithmetic. */
#define GOLDEN_GAMMA UINT64_C(0x9E3779B97F4A7C15)
#define BOUNDARY_TOL 1e-6
#define MAX_SUBSTEPS 100000

/* out = (v_dot, omega_dot) */
NATIVE_INTERNAL void accelerations(double v, double omega, double tau_l, double tau_r, double f1,
                                   double f2, double m, double I, double r, double b, double d,
                                   double out[2]);
NATIVE_INTERNAL void rk4_step(const double state[5], double h, double tau_l, double tau_r,
                              double f1, double f2, double m, double I, double r, double b,
                              double d, double out[5]);
NATIVE_INTERNAL long substeps(double h, double h_max);
/* state is advanced in place */
NATIVE_INTERNAL void integrate(double state[5], double h, double h_max, double tau_l, double tau_r,
                               double f1, double f2, double m, double I, double r, double b,
                               double d);
/* out = (tau_l, tau_r) */
NATIVE_INTERNAL void computed_torque(double v_dot, double omega_dot, double v, double omega,
                                     double m, double I, double r, double b, double d,
                                     double out[2]);
/* out = (omega_wl, omega_wr) */
NATIVE_INTERNAL void wheel_speeds(double v, double omega, double r, double b, double out[2]);

/* The disturbance: a pure function of (seed, sample index), /work/DISTURBANCE_SPEC.md. */
NATIVE_INTERNAL uint64_t mix64(uint64_t z);
NATIVE_INTERNAL uint64_t disturbance_key(int64_t seed);
NATIVE_INTERNAL double uniform(uint64_t key, int64_t k, int j);
/* plant._component */
NATIVE_INTERNAL double component(uint64_t key, int64_t k, int i, double f_max, double sigma);
/* out = (f1, f2) of sample k */
NATIVE_INTERNAL void disturbance_sample(int64_t seed, int64_t k, const double f_max[2],
                                        const double sigma[2], double out[2]);
NATIVE_INTERNAL int64_t sample_index(double t, double h_d);
/* plant.check_step: 0, or 1 with the StepError message in message[MESSAGE_SIZE] */
NATIVE_INTERNAL int check_step(double h, double h_max, double h_d, char *message);

/* plant.sample_pieces as an iterator: sample_pieces() starts it, next_piece() gives (k, dt)
 * per piece in time order and returns 0 after the last. */
typedef struct { double a, end, last, h, h_d; int64_t k; long count; int done; } Pieces;
NATIVE_INTERNAL void sample_pieces(double t, double h, double h_d, Pieces *pieces);
NATIVE_INTERNAL int next_piece(Pieces *pieces, int64_t *k, double *dt);

/* plant.advance: state advanced in place over [t, t + h]; f = the disturbance in effect at the
 * end.  0, or 1 with the StepError message in message[MESSAGE_SIZE] (state untouched). */
NATIVE_INTERNAL int advance(double state[5], double t, double h, double h_max, double h_d,
                            double tau_l, double tau_r, double f1_ext, double f2_ext, int64_t seed,
                            const double f_max[2], const double sigma[2], double m, double I,
                            double r, double b, double d, double f[2], char *message);

#endif
