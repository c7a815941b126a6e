/* The shift register of the transport delay: see delay.h (core/delay.py). */
#include <stdio.h>

#include "delay.h"
#include "params.h"

int check_steps(long steps, char *message)
{
    if (1 <= steps && steps <= MAX_STEPS) return 0;
    snprintf(message, MESSAGE_SIZE, "steps = %ld must be in 1 .. %ld", steps, MAX_STEPS);
    return 1;
}

void initial_line(double *line, long steps, double tau_l0, double tau_r0)
{
    long k;
    for (k = 0; k < steps; k++) {
        line[2 * k] = tau_l0;
        line[2 * k + 1] = tau_r0;
    }
}

long shift(double *line, long steps, long head, double tau_l, double tau_r, double out[2])
{
    line[2 * head] = tau_l;
    line[2 * head + 1] = tau_r;
    head += 1;
    if (head == steps) head = 0;
    out[0] = line[2 * head];
    out[1] = line[2 * head + 1];
    return head;
}
