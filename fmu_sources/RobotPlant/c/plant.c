/* Differential-drive robot (1)-(4), RK4, computed torque (15), the sampled disturbance: the C
 * port of src/formation_fmu/core/plant.py (see plant.h). */
#include <math.h>
#include <stdio.h>

#include "params.h"
#include "plant.h"
#include "shortest_repr.h"

void accelerations(double v, double omega, double tau_l, double tau_r, double f1, double f2,
                   double m, double I, double r, double b, double d, double out[2])
{
    out[0] = (tau_l + tau_r) / (m * r) + d * omega * omega - f1;
    out[1] = (b * (tau_r - tau_l) / r - m * d * v * omega) / I - f2;
}

void rk4_step(const double state[5], double h, double tau_l, double tau_r, double f1, double f2,
              double m, double I, double r, double b, double d, double out[5])
{
    double x = state[0], y = state[1], th = state[2], v = state[3], w = state[4];
    /* The torque part of the acceleration is constant over the step. */
    double a0 = (tau_l + tau_r) / (m * r) - f1;
    double b0 = (b * (tau_r - tau_l) / r) / I - f2;
    double mdI = m * d / I;
    double k1x = v * cos(th), k1y = v * sin(th), k1t = w;
    double k1v = a0 + d * w * w, k1w = b0 - mdI * v * w;
    double hh = 0.5 * h;
    double th2 = th + hh * k1t, v2 = v + hh * k1v, w2 = w + hh * k1w;
    double k2x = v2 * cos(th2), k2y = v2 * sin(th2), k2t = w2;
    double k2v = a0 + d * w2 * w2, k2w = b0 - mdI * v2 * w2;
    double th3 = th + hh * k2t, v3 = v + hh * k2v, w3 = w + hh * k2w;
    double k3x = v3 * cos(th3), k3y = v3 * sin(th3), k3t = w3;
    double k3v = a0 + d * w3 * w3, k3w = b0 - mdI * v3 * w3;
    double th4 = th + h * k3t, v4 = v + h * k3v, w4 = w + h * k3w;
    double k4x = v4 * cos(th4), k4y = v4 * sin(th4), k4t = w4;
    double k4v = a0 + d * w4 * w4, k4w = b0 - mdI * v4 * w4;
    double h6 = h / 6.0;
    out[0] = x + h6 * (k1x + 2.0 * (k2x + k3x) + k4x);
    out[1] = y + h6 * (k1y + 2.0 * (k2y + k3y) + k4y);
    out[2] = th + h6 * (k1t + 2.0 * (k2t + k3t) + k4t);
    out[3] = v + h6 * (k1v + 2.0 * (k2v + k3v) + k4v);
    out[4] = w + h6 * (k1w + 2.0 * (k2w + k3w) + k4w);
}

long substeps(double h, double h_max)
{
    double n = ceil(h / h_max * (1.0 - 1e-12));
    return n > 1 ? (long)n : 1;
}

void integrate(double state[5], double h, double h_max, double tau_l, double tau_r, double f1,
               double f2, double m, double I, double r, double b, double d)
{
    long n = substeps(h, h_max), i;
    double dt = h / (double)n, next[5];
    int j;
    for (i = 0; i < n; i++) {
        rk4_step(state, dt, tau_l, tau_r, f1, f2, m, I, r, b, d, next);
        for (j = 0; j < 5; j++) state[j] = next[j];
    }
}

void computed_torque(double v_dot, double omega_dot, double v, double omega, double m, double I,
                     double r, double b, double d, double out[2])
{
    double common = m * (v_dot - d * omega * omega);     /* (1/r)(tau_l + tau_r) */
    double diff = I * omega_dot + m * d * v * omega;     /* (b/r)(tau_r - tau_l) */
    double half = 0.5 * r;
    out[0] = half * (common - diff / b);
    out[1] = half * (common + diff / b);
}

void wheel_speeds(double v, double omega, double r, double b, double out[2])
{
    out[0] = (v - b * omega) / r;
    out[1] = (v + b * omega) / r;
}

/* -- the disturbance: a function of (seed, sample index) ------------------------------ */

uint64_t mix64(uint64_t z)
{
    z = (z ^ (z >> 30)) * UINT64_C(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94D049BB133111EB);
    return z ^ (z >> 31);
}

uint64_t disturbance_key(int64_t seed)
{
    return mix64((uint64_t)seed);
}

double uniform(uint64_t key, int64_t k, int j)
{
    /* k taken modulo 2**64 (two's complement), as Python's & MASK64 */
    uint64_t w = mix64(key + ((uint64_t)k * 4u + (uint64_t)(j + 1)) * GOLDEN_GAMMA);
    return ((double)(w >> 11) + 0.5) * 1.1102230246251565e-16;    /* 2**-53 */
}

double component(uint64_t key, int64_t k, int i, double f_max, double sigma)
{
    double g, f;
    if (f_max == 0.0) return 0.0;
    g = sqrt(-2.0 * log(uniform(key, k, 2 * i))) * cos(6.283185307179586 * uniform(key, k, 2 * i + 1));
    f = sigma * g;
    return f > f_max ? f_max : (f < -f_max ? -f_max : f);
}

void disturbance_sample(int64_t seed, int64_t k, const double f_max[2], const double sigma[2],
                        double out[2])
{
    uint64_t key = disturbance_key(seed);
    out[0] = component(key, k, 0, f_max[0], sigma[0]);
    out[1] = component(key, k, 1, f_max[1], sigma[1]);
}

int64_t sample_index(double t, double h_d)
{
    return (int64_t)floor(t / h_d + BOUNDARY_TOL);
}

int check_step(double h, double h_max, double h_d, char *message)
{
    char r[REPR_SIZE], r2[REPR_SIZE];
    double finest;
    if (!(finite_value(h) && h > 0.0)) {
        snprintf(message, MESSAGE_SIZE, "communication step size = %s s must be finite and > 0",
                 repr_real(h, r));
        return 1;
    }
    finest = h_d < h_max ? h_d : h_max;
    if (h / finest > MAX_SUBSTEPS) {
        snprintf(message, MESSAGE_SIZE,
                 "communication step size = %s s needs more than %d RK4 sub-steps or disturbance "
                 "samples (h / min(h_max, h_d) = %.6g); take steps of at most %s s",
                 repr_real(h, r), MAX_SUBSTEPS, h / finest, repr_real(MAX_SUBSTEPS * finest, r2));
        return 1;
    }
    return 0;
}

void sample_pieces(double t, double h, double h_d, Pieces *p)
{
    p->k = sample_index(t, h_d);
    p->end = t + h;
    p->last = p->end - BOUNDARY_TOL * h_d;
    p->a = t;
    p->h = h;
    p->h_d = h_d;
    p->count = 0;
    p->done = 0;
}

int next_piece(Pieces *p, int64_t *k, double *dt)
{
    double boundary;
    if (p->done) return 0;
    boundary = (double)(p->k + 1) * p->h_d;
    *k = p->k;
    p->count += 1;
    if (boundary >= p->last) {
        *dt = p->count > 1 ? p->end - p->a : p->h;     /* a step of one piece: h itself */
        p->done = 1;
        return 1;
    }
    *dt = boundary - p->a;
    p->a = boundary;
    p->k += 1;
    return 1;
}

int advance(double state[5], double t, double h, double h_max, double h_d, double tau_l,
            double tau_r, double f1_ext, double f2_ext, int64_t seed, const double f_max[2],
            const double sigma[2], double m, double I, double r, double b, double d, double f[2],
            char *message)
{
    Pieces pieces;
    int64_t k;
    double dt, fr[2];
    char shown[REPR_SIZE];
    if (check_step(h, h_max, h_d, message)) return 1;
    if (!(fabs(t / h_d) < 9.0e15)) {     /* a sample index beyond 2**53 (Python: any int) */
        snprintf(message, MESSAGE_SIZE, "t = %s s is beyond the disturbance's sample range "
                 "(|t / h_d| >= 9e15)", repr_real(t, shown));
        return 1;
    }
    f[0] = f[1] = 0.0;
    sample_pieces(t, h, h_d, &pieces);
    while (next_piece(&pieces, &k, &dt)) {
        disturbance_sample(seed, k, f_max, sigma, fr);
        f[0] = fr[0] + f1_ext;
        f[1] = fr[1] + f2_ext;
        integrate(state, dt, h_max, tau_l, tau_r, f[0], f[1], m, I, r, b, d);
    }
    return 0;
}
