"""Explicit serial staggered coupling (the paper's Table 1) and its stability limit.

One communication step [t, t+dt], ``order="fluid_first"`` (the paper's):
    (c) fluid.doStep      with the structure motion at t mapped to the fluid elements -> p(t+dt)
    (d) map the pressure to structure loads (MLS, consistent or conservative)
    (e,f) structure.doStep with the loads at t+dt                                    -> motion(t+dt)
    (g) map the motion to the fluid element centroids (used by the next step)
``order="structure_first"``: the structure steps first with the loads at t, then the fluid with the
motion at t+dt. Stability limit: docs/coupling.md §3.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from ..errors import StabilityError

ORDERS = ("fluid_first", "structure_first")


class SerialExplicit:
    """The staggered step of a :class:`~orchestrator.master.Master`, in ``order``."""

    def __init__(self, order: str = "fluid_first"):
        if order not in ORDERS:
            raise ValueError(f"order: expected one of {', '.join(ORDERS)}, got {order!r}")
        self.order = order
        #: True when the structure holds the pressure at t + dt over the step (else the one at t)
        self.fluid_first = order == "fluid_first"

    def step(self, master, dt: float) -> None:
        s, f, t, timers = master.structure, master.fluid, master.t, master.timers
        if self.fluid_first:
            tic = time.perf_counter()
            f.do_step(t, dt)
            timers.fluid += time.perf_counter() - tic
            master.load_map.transfer()
            tic = time.perf_counter()
            s.do_step(t, dt)
            timers.structure += time.perf_counter() - tic
            master.motion_map.read()
            master.motion_map.accept()
        else:
            tic = time.perf_counter()
            s.do_step(t, dt)
            timers.structure += time.perf_counter() - tic
            master.motion_map.read()
            master.motion_map.accept()
            tic = time.perf_counter()
            f.do_step(t, dt)
            timers.fluid += time.perf_counter() - tic
            master.load_map.transfer()


def explicit_stability(case, master) -> dict:
    """Estimate of the explicit-staggering limit from the units' exposed parameters.

    The velocity-form fluids feed back the radiation dashpot rho*c*v with a one-step lag; on a
    structure of mass per area m that is stable only for a = rho*c*dt/m < 2 (docs/coupling.md §3;
    the Taylor-plate amplification factor is |1 - a| for the lagged dashpot). Refuses (explicit,
    a >= 2, StabilityError) or warns (a >= 1), suggesting implicit coupling.
    """
    s, f = master.structure, master.fluid
    info = {"dashpot_number": None}
    if not (s.has("m_area") and f.has("rho") and f.has("c")):
        missing = [n for u, n in ((s, "m_area"), (f, "rho"), (f, "c")) if not u.has(n)]
        info["note"] = f"not estimated: the FMUs do not expose {', '.join(missing)}"
        return info
    m = float(np.min(s.get("m_area")))
    rc = float(f.get("rho")[0] * f.get("c")[0])
    a = rc * case.dt / m if m > 0 else float("inf")
    info.update(dashpot_number=a, m_area_min=m, impedance=rc, dt_limit=2 * m / rc if rc else None)
    if case.scheme == "explicit" and case.check_stability:
        if a >= 2:
            raise StabilityError(
                f"{case.path}: [coupling] dt: explicit staggering is unstable here: "
                f"rho*c*dt/m = {a:.3g} >= 2 (rho*c = {rc:.4g} Pa s/m, lightest structure "
                f"m = {m:.4g} kg/m2); use dt < {2 * m / rc:.3g} s, or coupling.scheme = \"implicit\" "
                "(or check_stability = false to run anyway)")
        if a >= 1:
            print(f"warning: {case.path}: explicit coupling near its stability limit "
                  f"(rho*c*dt/m = {a:.3g}, limit 2); consider coupling.scheme = \"implicit\"",
                  file=sys.stderr)
    return info
