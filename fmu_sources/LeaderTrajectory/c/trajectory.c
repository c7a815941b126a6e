/* Leader trajectories: the C port of src/formation_fmu/core/trajectory.py (see trajectory.h). */
#include <math.h>
#include <stddef.h>

#include "trajectory.h"

static const double PI = 3.141592653589793;     /* math.pi */

int curve(int profile, double t, double v_ref, double radius, double amplitude,
          double wavelength, double size, double period, double out[8])
{
    (void)radius;
    if (profile == 2) {
        double k = 2.0 * PI / wavelength * v_ref;
        double s = sin(k * t), c = cos(k * t);
        out[0] = v_ref * t;
        out[1] = amplitude * s;
        out[2] = v_ref;
        out[3] = amplitude * k * c;
        out[4] = 0.0;
        out[5] = -amplitude * k * k * s;
        out[6] = 0.0;
        out[7] = -amplitude * k * k * k * c;
        return 0;
    }
    if (profile == 3) {
        double W = 2.0 * PI / period;
        double s1 = sin(W * t), c1 = cos(W * t);
        double s2 = sin(2 * W * t), c2 = cos(2 * W * t);
        double a = size;
        out[0] = a * s1;
        out[1] = 0.5 * a * s2;
        out[2] = a * W * c1;
        out[3] = a * W * c2;
        out[4] = -a * W * W * s1;
        out[5] = -2.0 * a * W * W * s2;
        out[6] = -a * pow(W, 3.0) * c1;
        out[7] = -4.0 * a * pow(W, 3.0) * c2;
        return 0;
    }
    return 1;
}

double initial_heading(int profile, double v_ref, double radius, double amplitude,
                       double wavelength, double size, double period)
{
    double c[8] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    curve(profile, 0.0, v_ref, radius, amplitude, wavelength, size, period, c);
    return atan2(c[3], c[2]);
}

void leader_state(int profile, double t, double x0, double y0, double theta0, double v_ref,
                  double radius, double amplitude, double wavelength, double size, double period,
                  const double *theta_prev, double out[7])
{
    double c, s;
    if (profile == 0) {
        double d = v_ref * t;
        c = cos(theta0);
        s = sin(theta0);
        out[0] = x0 + d * c;
        out[1] = y0 + d * s;
        out[2] = theta0;
        out[3] = v_ref;
        out[4] = out[5] = out[6] = 0.0;
        return;
    }
    if (profile == 1) {
        double w = v_ref / radius;
        double th = w * t;
        double lx = radius * sin(th), ly = radius * (1.0 - cos(th));
        c = cos(theta0);
        s = sin(theta0);
        out[0] = x0 + c * lx - s * ly;
        out[1] = y0 + s * lx + c * ly;
        out[2] = theta0 + th;
        out[3] = v_ref;
        out[4] = w;
        out[5] = out[6] = 0.0;
        return;
    }
    {
        double p[8] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
        double px, py, dx, dy, ddx, ddy, d3x, d3y, rot, vv, v, cross, omega, v_dot, omega_dot, th;
        curve(profile, t, v_ref, radius, amplitude, wavelength, size, period, p);
        px = p[0]; py = p[1]; dx = p[2]; dy = p[3]; ddx = p[4]; ddy = p[5]; d3x = p[6]; d3y = p[7];
        /* the local curve's initial heading is turned onto theta0 */
        rot = theta0 - initial_heading(profile, v_ref, radius, amplitude, wavelength, size, period);
        c = cos(rot);
        s = sin(rot);
        vv = dx * dx + dy * dy;
        v = sqrt(vv);
        cross = dx * ddy - dy * ddx;
        omega = cross / vv;
        v_dot = (dx * ddx + dy * ddy) / v;
        omega_dot = (dx * d3y - dy * d3x) / vv - 2.0 * omega * v_dot / v;
        th = atan2(dy, dx) + rot;
        if (theta_prev != NULL)
            th = *theta_prev + atan2(sin(th - *theta_prev), cos(th - *theta_prev));
        out[0] = x0 + c * px - s * py;
        out[1] = y0 + s * px + c * py;
        out[2] = th;
        out[3] = v;
        out[4] = omega;
        out[5] = v_dot;
        out[6] = omega_dot;
    }
}

void unicycle_step(double x, double y, double theta, double v, double omega, double h, double out[3])
{
    double dth = omega * h;
    if (fabs(dth) > 1e-9) {
        double th1 = theta + dth;
        double rad = v / omega;
        out[0] = x + rad * (sin(th1) - sin(theta));
        out[1] = y - rad * (cos(th1) - cos(theta));
        out[2] = th1;
        return;
    }
    /* second-order expansion of the arc for tiny turns */
    {
        double mid = theta + 0.5 * dth;
        out[0] = x + v * h * cos(mid);
        out[1] = y + v * h * sin(mid);
        out[2] = theta + dth;
    }
}
