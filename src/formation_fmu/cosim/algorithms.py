"""The two stepping loops: Jacobi and Gauss-Seidel, each a :class:`Stepper` run chunk by chunk.

``jacobi`` (default, as libcosim and ecos)
    step every FMU from ``t_k`` to ``t_k + h``, then read every output and
    set every connected input.  The row at ``t_(k+1)`` holds the outputs after
    the step.
``gauss-seidel``
    step the components one by one in the stepping order
    (:func:`formation_fmu.cosim.graph.stepping_order`); each first takes its
    inputs from the newest outputs.

A stepper prepares everything a step needs once (call tuples, buffers, flags
as plain locals) and then advances the run with :meth:`Stepper.run_chunk`,
from communication point ``k0`` to ``k1``.  The run calls it chunk after
chunk and does the bookkeeping between chunks (Ctrl-C, CSV, progress), so a
stepper written in another language can take its place chunk for chunk.
Times are ``t_k = start + k h`` (integer step counting, no accumulation; the
last point is exactly the stop time).
"""
import numpy as np

from .errors import WARNING


class Stepper:
    """Advances a run over a range of steps; updates ``run.t``, ``run.steps_done`` and its rows.

    Parameters
    ----------
    run : formation_fmu.cosim.run.Run
        With its exchange buffers, rows and (for real-time or hooked runs) ``hil``.
    """

    def __init__(self, run):
        self.run = run
        sim = run.sim
        self.grid = (sim.start, sim.h, sim.every, sim.n, sim.stop)
        hil = run.hil
        self.point = hil.point if hil is not None else None
        self.reapply = hil.reapply if hil is not None else None

    def run_chunk(self, k0, k1):
        """Steps ``k0`` .. ``k1 - 1``: from ``t_k0`` to ``t_k1``, recording due rows.

        Raises
        ------
        FMUError, HookError, KeyboardInterrupt
            ``run.t`` is the time of the failing call, ``run.steps_done`` the
            steps completed.
        """
        raise NotImplementedError


class JacobiStepper(Stepper):
    """Every FMU steps from the same inputs; outputs are exchanged after the step."""

    def __init__(self, run):
        super().__init__(run)
        ex = run.exchange
        self.dosteps = [(inst.fn["fmi2DoStep"], inst.c, inst) for inst in run.sim.instances]
        self.gets = [call for g in ex.gets for call in g]
        self.sets = [call for s in ex.sets for call in s]
        self.simple = run.sim.passes == 1
        self.props = [(ex.out[k], ex.src_idx[k], ex.inp[k]) for k in ex.kinds_in]

    def run_chunk(self, k0, k1):
        run, rows, ex = self.run, self.run.rows, self.run.exchange
        t0, h, every, last, stop = self.grid
        dosteps, gets, sets, simple, props = (self.dosteps, self.gets, self.sets, self.simple,
                                              self.props)
        point, reapply, fail, take = self.point, self.reapply, run.fail, np.take
        data, row_is_out = rows.data, rows.row_is_out
        real = ex.out["Real"]
        ncols = data.shape[1] - 1
        for k in range(k0, k1):
            t = t0 + k * h
            run.t = t
            for fn, c, inst in dosteps:
                st = fn(c, t, h, 1)
                if st > WARNING:
                    raise fail(inst, "fmi2DoStep", st)
            run.steps_done = k + 1
            run.t = t_next = t0 + (k + 1) * h if k + 1 < last else stop
            if simple:
                for fn, c, vr, n, ptr, inst, fname in gets:
                    st = fn(c, vr, n, ptr)
                    if st > WARNING:
                        raise fail(inst, fname, st)
                for src, idx, dst in props:
                    take(src, idx, out=dst)
            else:
                ex.exchange()
            if (k + 1) % every == 0 or k + 1 == last:
                if row_is_out:
                    r = data[rows.row]
                    r[0] = t_next
                    r[1:] = real[:ncols]
                    rows.row += 1
                else:
                    rows.record(t_next)
            if point is not None:
                point(t_next, k + 1, k + 1 == last)
                if not simple and reapply is not None:
                    ex.exchange(reapply)
            if simple:
                for fn, c, vr, n, ptr, inst, fname in sets:
                    st = fn(c, vr, n, ptr)
                    if st > WARNING:
                        raise fail(inst, fname, st)


class GaussSeidelStepper(Stepper):
    """The FMUs step one after the other, each from the newest outputs."""

    def __init__(self, run):
        super().__init__(run)
        sim, ex = run.sim, run.exchange
        pos = {inst.name: i for i, inst in enumerate(sim.instances)}
        self.plan = []
        for name in sim.order:
            i = pos[name]
            inst = sim.instances[i]
            props = []
            for kind in ex.kinds_in:
                js = [j for (c, v), (kk, j) in ex.in_slot.items() if c == name and kk == kind]
                if js:
                    js.sort()
                    sl = slice(js[0], js[-1] + 1)
                    props.append((ex.out[kind], ex.src_idx[kind][sl], ex.inp[kind][sl]))
            self.plan.append((inst.fn["fmi2DoStep"], inst.c, inst, props, ex.sets[i], ex.gets[i]))

    def run_chunk(self, k0, k1):
        run, rows = self.run, self.run.rows
        t0, h, every, last, stop = self.grid
        plan, point, reapply, fail = self.plan, self.point, self.reapply, run.fail
        take, transfer, record = np.take, run.exchange.transfer, rows.record
        for k in range(k0, k1):
            t = t0 + k * h
            t_next = t0 + (k + 1) * h if k + 1 < last else stop
            for dostep, c, inst, props, sets, gets in plan:
                run.t = t
                for src, idx, dst in props:
                    take(src, idx, out=dst)
                if reapply is not None:
                    reapply()
                transfer((sets,))
                st = dostep(c, t, h, 1)
                if st > WARNING:
                    raise fail(inst, "fmi2DoStep", st)
                run.t = t_next
                transfer((gets,))
            run.steps_done = k + 1
            if (k + 1) % every == 0 or k + 1 == last:
                record(t_next)
            if point is not None:
                point(t_next, k + 1, k + 1 == last)


#: ``Simulation.algorithm`` -> its stepper.
STEPPERS = {"jacobi": JacobiStepper, "gauss-seidel": GaussSeidelStepper}
