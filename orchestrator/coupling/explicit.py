"""Explicit serial staggered coupling (the paper's Table 1) and its structure predictor.

One communication step [t, t+dt], ``sequence="fluid_first"`` (the paper's):
    (c) fluid.doStep      with the structure motion at t mapped to the fluid elements -> p(t+dt)
    (d) map the pressure to structure loads (MLS, consistent or conservative)
    (e,f) structure.doStep with the loads at t+dt                                    -> motion(t+dt)
    (g) map the motion to the fluid element centroids (used by the next step)
``sequence="structure_first"``: the structure steps first with the loads at t, then the fluid with the
motion at t+dt, (u1, v1), sent as V = v1, U = u1 - dt v1 so that a fluid holding it (displacement
U + (tau - t) V) ends the step at u1 (MotionMap.send_end_state; docs/coupling.md §4).

``predictor="linear"`` (the default; ``"none"``: the lagged value, first order): the unit that steps
second gets its input from the last two steps instead of the lagged value. Fluid first: the fluid
gets the structure motion extrapolated, in the form a fluid that holds its motion input over the
step (velocity V, displacement U + (tau - t_n) V) needs:

    V = 2 v_n - v_{n-1}                     (v at t_{n+1}, second order: the dashpot rho c V)
    U = u_n - (dt/2) (v_n - v_{n-1})        (so U + dt/2 V = u_n + dt/2 v_n, U + dt V = the
                                             Adams-Bashforth displacement u_n + dt (3 v_n - v_{n-1})/2)

Structure first: the structure gets the loads of the extrapolated pressure, P = 2 p_n - p_{n-1}
(the mapped p_s or f_s). A fluid that offers the pressure's look-ahead (contract 1.6: ``p_instant``
K, the part of p that follows the incident field at the output time alone, and ``p_instant_next``,
K at the end of a next step of the same length) has the jumps a front puts into p extrapolated
exactly: P = K_{n+1} + 2 (p_n - K_n) - (p_{n-1} - K_{n-1}), the remainder p - K being continuous
(docs/coupling.md §3.3); when the step's length changes, or before the first step, 2 p_n - p_{n-1}.

The corrector is the other unit's step: every prediction starts again from the actual last two
steps, never from a previous prediction, so the fluid's displacement cannot drift from the
structure's; the interface work is counted on the actual motion with the load the structure took
(docs/coupling.md §1). First step: the missing step -1 is taken equal to step 0 (no prediction).
Stability limit: docs/coupling.md §3.1-3.2 (a = rho c dt / m < 1.6 without, < 2/3 with the
predictor); the limits, defaults and validation of every scheme are in :mod:`.scheme`.
"""
from __future__ import annotations

import math
import time

import numpy as np

from .scheme import StepReport

SERIAL = ("fluid_first", "structure_first")
#: the load predictor's memory: step n-1's fluid pressure, its look-ahead part K and the step's length
LOAD_MEMORY = ("p_prev", "K_prev", "dt_prev")


class Extrapolation:
    """The linear predictor's memory (step n-1's element velocity, structure loads and fluid
    pressure; None before the first step) and its two extrapolations, of the motion to the fluid and
    of the loads to the structure (docs/coupling.md §3.1)."""

    def __init__(self, keys):
        self.memory = {k: None for k in keys}
        self._U = self._V = None  # scratch: the predicted motion
        self._P = None            # scratch: the predicted pressure
        #: the fluid pressure behind the last predicted loads (Pa)
        self.p_loads = None

    def get_state(self) -> dict:
        """The memory (copies; None before the first step)."""
        return {k: None if v is None else v.copy() for k, v in self.memory.items()}

    def set_state(self, state: dict) -> None:
        """Restore ``get_state``'s memory; a key it lacks (a state saved by another version) is None,
        as before the first step."""
        self.memory = {k: None if state.get(k) is None else np.array(state[k], copy=True)
                       for k in self.memory}

    def _linear(self, x, key):
        """2 x - x_prev into new scratch (x_prev = x on the first step); x becomes x_prev."""
        prev = self.memory[key]
        if prev is None:
            prev = self.memory[key] = x.copy()
        out = np.subtract(x, prev)
        out += x
        np.copyto(prev, x)
        return out

    def send_motion(self, motion, dt: float) -> None:
        """Send the fluid V = 2 v_n - v_{n-1}, U = u_n - dt/2 (v_n - v_{n-1}) (U + dt V is the
        Adams-Bashforth displacement at t + dt)."""
        u, v = motion.current()
        if self.memory["v_prev"] is None:
            self.memory["v_prev"] = v.copy()
        if self._V is None:
            self._U, self._V = np.empty_like(u), np.empty_like(v)
        v_prev = self.memory["v_prev"]
        dv = np.subtract(v, v_prev, out=self._V)             # v_n - v_{n-1}
        np.multiply(dv, -0.5 * dt, out=self._U)
        self._U += u                                           # U = u_n - dt/2 (v_n - v_{n-1})
        self._V += v                                           # V = 2 v_n - v_{n-1}
        np.copyto(v_prev, v)
        motion.send(self._U, self._V)

    def predicted_velocity(self):
        """The velocity last sent to the fluid by :meth:`send_motion` (scratch)."""
        return self._V

    def send_loads(self, master, dt: float) -> None:
        """Send the structure the loads of the extrapolated pressure (``p_loads``, Pa, scratch):
        with the fluid's look-ahead K (``LoadMap.look_ahead``) and a step as long as the last,
        K_{n+1} + 2 (p_n - K_n) - (p_{n-1} - K_{n-1}); else 2 p_n - p_{n-1}."""
        mem, loads = self.memory, master.load_map
        p = master.p_f
        K, K_next = loads.look_ahead()
        last_dt = mem["dt_prev"]
        ahead = (K is not None and mem["K_prev"] is not None and last_dt is not None
                 and abs(float(last_dt) - dt) <= 1e-9 * dt and math.isfinite(K_next.sum()))
        if ahead:
            if self._P is None:
                self._P = np.empty_like(p)
            P = np.subtract(p, K, out=self._P)
            P *= 2.0
            P -= mem["p_prev"]
            P += mem["K_prev"]
            P += K_next
            np.copyto(mem["p_prev"], p)
            np.copyto(mem["K_prev"], K)
        else:
            P = self._linear(p, "p_prev")
            mem["K_prev"] = None if K is None else K.copy()
        mem["dt_prev"] = np.array(dt)
        self.p_loads = P
        loads.send_predicted(P)

    def remember_loads(self, master, dt: float) -> None:
        """Start the load memory with the pressure now, its look-ahead part K and the step ``dt``,
        without sending anything (the start-up step of :meth:`ExplicitScheme.start_up`)."""
        mem = self.memory
        mem["p_prev"] = master.p_f.copy()
        mem["K_prev"] = master.load_map.look_ahead()[0].copy()
        mem["dt_prev"] = np.array(dt)


class ExplicitScheme:
    """What the explicit schemes (serial here, parallel in :mod:`.parallel`) share: no check of
    the units, the predictor's memory ``extrapolation`` as their state, their diagnostics."""

    name = "explicit"
    vector_motion = False

    def check(self, master) -> None:
        """Every unit can be coupled explicitly."""

    def get_state(self) -> dict:
        """The predictor's memory (copies; None before the first step)."""
        return self.extrapolation.get_state()

    def set_state(self, state: dict) -> None:
        self.extrapolation.set_state(state)

    def diagnostics(self) -> dict:
        return {"scheme": self.name, "sequence": self.sequence, "predictor": self.predictor}

    def starts_up(self, master) -> bool:
        """The first step of a scheme that extrapolates the loads, when the fluid has the
        look-ahead, is a fluid-first start-up step (:meth:`start_up`)."""
        return (self.predictor != "none" and master.load_map.instant
                and "dt_prev" in self.extrapolation.memory
                and self.extrapolation.memory["dt_prev"] is None)

    def start_up(self, master, dt: float) -> StepReport:
        """The first step, fluid first: no step before it to extrapolate the loads from. With the
        look-ahead the later steps do not overshoot where a front arrives, so a first step on the
        loads at t (the missing step -1 taken equal to step 0) would miss the impulse of a front
        already on the body at t0 for good (2 p_1 - p_0 made up for it in the next step). The fluid
        gets the motion as in the scheme's later steps where it has a motion predictor
        (parallel), the motion at t otherwise; the load memory starts from p_0, K_0 and dt."""
        motion, ext = master.motion_map, self.extrapolation
        tic = time.perf_counter()
        ext.remember_loads(master, dt)
        if "v_prev" in ext.memory:
            ext.send_motion(motion, dt)
        else:
            motion.send()
        master.timers.exchange += time.perf_counter() - tic
        fluid_then_structure(master, dt)
        ext.p_loads = master.p_f.copy()
        motion.accept(send=False)
        return StepReport()


def fluid_then_structure(master, dt: float) -> None:
    """One serial fluid-first step after the fluid's motion input is set: fluid.doStep, its
    pressure mapped and sent to the structure, structure.doStep, its motion read (the caller
    accepts it)."""
    s, f, t, timers = master.structure, master.fluid, master.t, master.timers
    tic = time.perf_counter()
    f.do_step(t, dt)
    timers.fluid += time.perf_counter() - tic
    master.load_map.transfer()
    tic = time.perf_counter()
    s.do_step(t, dt)
    timers.structure += time.perf_counter() - tic
    master.motion_map.read()


class SerialExplicit(ExplicitScheme):
    """The staggered step of a :class:`~orchestrator.master.Master`, in ``sequence`` (one of
    ``SERIAL``), with ``predictor`` ("none" | "linear"); validated by :mod:`.scheme`."""

    def __init__(self, sequence: str = "fluid_first", predictor: str = "linear"):
        self.sequence, self.predictor = sequence, predictor
        #: True when the structure gets the pressure at t + dt for the step's end (else the one at t)
        self.fluid_first = sequence == "fluid_first"
        self.extrapolation = Extrapolation(("v_prev",) if self.fluid_first else LOAD_MEMORY)

    def loaded_pressure(self, p_new, p_old):
        """The fluid pressure (Pa) behind the load the structure got for the end of the step just
        taken: the new one (fluid first), the one at t (structure first), or its extrapolation
        (predicted)."""
        if self.fluid_first:
            return p_new
        return p_old if self.predictor == "none" else self.extrapolation.p_loads

    def step(self, master, dt: float) -> StepReport:
        s, f, t, timers = master.structure, master.fluid, master.t, master.timers
        motion = master.motion_map
        predict = self.predictor != "none"
        if self.fluid_first:
            if predict:
                tic = time.perf_counter()
                self.extrapolation.send_motion(motion, dt)
                timers.exchange += time.perf_counter() - tic
            fluid_then_structure(master, dt)
            motion.accept(send=not predict)
        elif self.starts_up(master):
            return self.start_up(master, dt)
        else:
            if predict:
                self.extrapolation.send_loads(master, dt)
            tic = time.perf_counter()
            s.do_step(t, dt)
            timers.structure += time.perf_counter() - tic
            motion.read()
            motion.accept(send=False)
            motion.send_end_state(dt)     # the motion at t + dt, reached at the step end
            tic = time.perf_counter()
            f.do_step(t, dt)
            timers.fluid += time.perf_counter() - tic
            master.load_map.transfer(send=not predict)
        return StepReport()
