"""The robot link's sample delay offline: a shift register of D communication steps.

``y(t_k) = u(t_(k-D))`` for k >= D, the initial values before (fmu_sources/TransportDelay).
The register is a ring of D entries ``line`` and the index ``head`` of its oldest entry:
a step writes the new input over the oldest entry and shows the entry that is then the
oldest.  Values are copied, never computed, so every implementation gives the same bits.
The C port (fmu_sources/TransportDelay/c/delay.c) follows these functions one for one.
"""

#: The longest delay [communication steps].
MAX_STEPS = 100_000


def check_steps(steps):
    """The message refusing the delay *steps*, or None when it is in ``1 .. MAX_STEPS``."""
    if 1 <= steps <= MAX_STEPS:
        return None
    return f"steps = {steps!r} must be in 1 .. {MAX_STEPS}"


def initial_line(steps, tau_l0, tau_r0):
    """The register at the start: *steps* entries ``(tau_l0, tau_r0)``, the oldest at 0."""
    return [(tau_l0, tau_r0)] * steps


def shift(line, head, tau_l, tau_r):
    """One communication step: ``(tau_l, tau_r)`` replaces the oldest entry ``line[head]``
    (in place).

    Returns
    -------
    ((float, float), int)
        The output, the entry that is then the oldest (the input of ``len(line)`` steps
        before, or the initial values), and the new head.
    """
    line[head] = (tau_l, tau_r)
    head += 1
    if head == len(line):
        head = 0
    return line[head], head


def ordered(line, head):
    """The register's entries, the oldest first."""
    return line[head:] + line[:head]
