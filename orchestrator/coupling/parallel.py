"""Parallel explicit coupling (preCICE's parallel-explicit scheme): both units step [t, t + dt] at
the same time, each from the other's outputs at t.

One communication step, ``predictor = "linear"`` (the default):
    the fluid gets the structure motion extrapolated as in the serial fluid-first scheme,
        V = 2 v_n - v_{n-1},  U = u_n - dt/2 (v_n - v_{n-1});
    the structure gets the loads extrapolated as in the serial structure-first scheme,
        the loads of P = 2 p_n - p_{n-1}, or with a fluid's look-ahead K (contract 1.6)
        P = K_{n+1} + 2 (p_n - K_n) - (p_{n-1} - K_{n-1}) (:class:`.explicit.Extrapolation`);
    fluid.doStep and structure.doStep run concurrently, each in its unit's worker thread (the
    kernels of numpy, BLAS and numba release the GIL, so the units' heavy parts overlap);
    then the new pressure is mapped to loads and the new motion to the fluid elements (used by the
    next step's extrapolations).
``predictor = "none"``: the fluid gets the motion at t, the structure the loads at t (first order).

Both inputs are second order with the predictor, so the scheme is; its price is the stability
limit: the dashpot reaches the structure two steps late, a = rho c dt / m < 0.2767 (a structure
holding its load; 0.3867 taking it linearly) with the predictor, < 2 sqrt(2) - 2 = 0.828 (linear;
1 holding) without (docs/coupling.md §3.2).
"""
from __future__ import annotations

import time

from .explicit import LOAD_MEMORY, ExplicitScheme, Extrapolation
from .scheme import StepReport


class ParallelExplicit(ExplicitScheme):
    """Both units of a :class:`~orchestrator.master.Master` step at once, with ``predictor``."""

    sequence = "parallel"
    #: the structure does not get the fluid's pressure of the same step
    fluid_first = False

    def __init__(self, predictor: str = "linear"):
        self.predictor = predictor
        self.extrapolation = Extrapolation(("v_prev", *LOAD_MEMORY))

    def loaded_pressure(self, p_new, p_old):
        """The fluid pressure (Pa) behind the load the structure got: the one at t, or its
        extrapolation to t + dt."""
        return p_old if self.predictor == "none" else self.extrapolation.p_loads

    def step(self, master, dt: float) -> StepReport:
        if self.starts_up(master):
            return self.start_up(master, dt)
        s, f, t, timers = master.structure, master.fluid, master.t, master.timers
        motion, loads = master.motion_map, master.load_map
        tic = time.perf_counter()
        if self.predictor != "none":
            self.extrapolation.send_motion(motion, dt)
            self.extrapolation.send_loads(master, dt)
        else:
            motion.send()
            loads.send()
        t1 = time.perf_counter()
        timers.exchange += t1 - tic
        f.start_step(t, dt)
        s.start_step(t, dt)
        errors = []
        for unit in (f, s):          # wait for both, whatever the first does
            try:
                unit.finish_step()
            except BaseException as exc:
                errors.append(exc)
        if errors:
            raise errors[0]
        timers.parallel += time.perf_counter() - t1
        loads.transfer(send=False)
        motion.read()
        motion.accept(send=False)
        return StepReport()
