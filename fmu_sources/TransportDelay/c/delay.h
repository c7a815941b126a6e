/* The robot link's sample delay offline: the C port of src/formation_fmu/core/delay.py,
 * function for function (same names; values copied, never computed: the same bits).  The
 * register is a ring of `steps` entries, double[2 * steps] = (tau_l, tau_r) per entry, and
 * the index `head` of its oldest entry.  delay.ordered (the Python FMU's state format) has
 * no counterpart: the native FMU's state holds the ring and its head as they are. */
#ifndef NATIVE_DELAY_H
#define NATIVE_DELAY_H

#include "native.h"

/* delay.MAX_STEPS: the longest delay [communication steps]. */
#define MAX_STEPS 100000L

/* delay.check_steps: 0 when 1 <= steps <= MAX_STEPS, else 1 with the message in
 * message[MESSAGE_SIZE]. */
NATIVE_INTERNAL int check_steps(long steps, char *message);
/* delay.initial_line: line[0 .. 2 steps) = (tau_l0, tau_r0) per entry (the oldest at 0). */
NATIVE_INTERNAL void initial_line(double *line, long steps, double tau_l0, double tau_r0);
/* delay.shift: (tau_l, tau_r) replaces the oldest entry, out = the entry that is then the
 * oldest; returns the new head. */
NATIVE_INTERNAL long shift(double *line, long steps, long head, double tau_l, double tau_r,
                           double out[2]);

#endif
