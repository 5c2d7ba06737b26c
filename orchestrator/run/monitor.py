"""Divergence detection: a run that blows up stops at its first bad communication step.

After every step the master checks what it read from the units:

* every output it reads (pressure, displacement, velocity, and the energies and work each unit
  reports) must be finite;
* the structure's mechanical energy E_kin + E_int + E_plastic must stay below ``energy_factor``
  times the energy the incident wave has carried onto the wetted surface,
  W_inc(t) = sum_j A_j int_0^t p_inc,j^2 dt / (rho c)   (J),
  when the fluid exposes ``p_inc``, ``rho`` and ``c``. For a plane wave on a wall the bound holds
  exactly with factor 1: the work per unit area is p v = (2 p_inc - rho c v) v <= p_inc^2 / (rho c)
  (docs/coupling.md §5). Curvature, added mass and the wall's own motion move real
  cases below it (the default capped-cylinder case peaks at E = 0.34 W_inc early on, 0.02 W_inc at
  the end); the default factor 10 leaves room for
  bodies that gather energy beyond their own area, while an unstable coupling, whose energy grows
  geometrically, crosses it within a few steps of leaving the physical range.
  Without those outputs the bound is ``energy_factor`` times the largest interface work the master
  has accounted (catches energy created inside the structure, not by the coupling).

A failed check raises :class:`DivergenceError` naming the step, the time, the unit and the quantity.
"""
from __future__ import annotations

import math

import numpy as np

from fmus.geometry import validate

from ..errors import UnitError

ENERGY_S = ("E_kin", "E_int", "E_plastic", "W_ext")
ENERGY_F = ("W_fluid",)
STORED = ("E_kin", "E_int", "E_plastic")


class DivergenceError(UnitError):
    """The coupled run diverged; the message names the step, the time and the quantity."""


class DivergenceMonitor:
    """Per-step checks of a :class:`~orchestrator.master.Master` (module docstring).

    ``energies`` holds the units' scalar energy outputs read by the last :meth:`check`
    (``"structure/E_kin"``, ``"fluid/W_fluid"``, ...), for the recorder to reuse."""

    def __init__(self, master, *, energy_factor: float = 10.0):
        s, f = master.structure, master.fluid
        self.factor = validate.positive("energy_factor", energy_factor)
        self.scalars = [(s, "structure", e) for e in ENERGY_S if s.has(e)] + \
                       [(f, "fluid", e) for e in ENERGY_F if f.has(e)]
        #: per unit, its side and the names of its scalars (read in one call per unit)
        self._groups = [(u, side, tuple(e for uu, _, e in self.scalars if uu is u))
                        for u, side in ((s, "structure"), (f, "fluid"))
                        if any(uu is u for uu, _, _ in self.scalars)]
        self.stored = [f"structure/{e}" for e in STORED if s.has(e)]
        self.impedance = None
        if f.has("p_inc") and f.has("rho") and f.has("c"):
            rc = float(f.get("rho")[0] * f.get("c")[0])
            if rc > 0 and math.isfinite(rc):
                self.impedance = rc
        self.W_inc = 0.0          # J, incident energy onto the wetted surface so far
        self.work_max = 0.0       # J, largest |interface work| so far
        self._q_prev = None       # sum_j A_j p_inc,j^2 at the step start
        self.max_ratio = 0.0      # largest E / bound so far (the margin of the energy check)
        self.energies: dict[str, float] = {}
        self.read()
        if self.impedance is not None:
            self._q_prev = self._incident_power(master)

    def _incident_power(self, master) -> float:
        p = master.fluid.get("p_inc")
        return float(np.dot(master.Af, p * p))

    def get_state(self) -> dict:
        """What the check accumulates over the run, for a checkpoint."""
        return {"W_inc": self.W_inc, "work_max": self.work_max, "q_prev": self._q_prev,
                "max_ratio": self.max_ratio}

    def set_state(self, state: dict) -> None:
        self.W_inc, self.work_max = state["W_inc"], state["work_max"]
        self._q_prev, self.max_ratio = state["q_prev"], state["max_ratio"]

    def summary(self) -> dict:
        """The check's figures for summary.json: bound kind, W_inc (J), largest E / bound."""
        return {"bound": "incident energy" if self.impedance is not None else "interface work",
                "W_inc": self.W_inc if self.impedance is not None else None,
                "max_energy_ratio": self.max_ratio, "factor": self.factor}

    def read(self) -> dict[str, float]:
        """Read the units' scalar energies into ``energies`` (J)."""
        energies = {}
        for unit, side, names in self._groups:
            for e, value in zip(names, unit.get_reals(names)):
                energies[f"{side}/{e}"] = float(value[0])
        self.energies = energies            # in the order of ``scalars``
        return self.energies

    def check(self, master, step: int, dt: float) -> None:
        """Raise DivergenceError if the state after communication step ``step`` is bad."""
        # the fast test first: a finite sum has finite terms (NaN and inf propagate); an
        # overflowing one is looked at value by value
        if not all(math.isfinite(a.sum()) for a in (master.p_f, master.u_s, master.v_s)):
            self._check_fields(master, step)
        energies = self.read()
        if not (all(map(math.isfinite, energies.values())) and math.isfinite(master.work_interface)):
            for key, value in energies.items():
                if not math.isfinite(value):
                    unit = master.structure if key.startswith("structure/") else master.fluid
                    raise DivergenceError(f"{unit.label}: output {key.split('/')[1]} is not finite "
                                          f"({value}) {_where(master, step)}")
            raise DivergenceError(f"the interface work is not finite {_where(master, step)}")
        self.work_max = max(self.work_max, abs(master.work_interface))
        if self.impedance is not None:
            q = self._incident_power(master)
            self.W_inc += 0.5 * dt * (self._q_prev + q) / self.impedance
            self._q_prev = q
        if not self.stored:
            return
        stored = sum(energies[k] for k in self.stored)
        if self.impedance is not None:
            bound, what = self.W_inc, "the incident energy that has reached the wetted surface"
        else:
            bound, what = self.work_max, "the largest interface work so far"
        if bound > 0.0:
            self.max_ratio = max(self.max_ratio, stored / bound)
        if stored > self.factor * bound and stored > 0.0:
            raise DivergenceError(
                f"{master.structure.label}: diverged {_where(master, step)}: its energy E_kin + "
                f"E_int + E_plastic = {stored:.4g} J exceeds {self.factor:g} x {what} ({bound:.4g} J); "
                "the coupling is probably beyond its stability limit (reduce [coupling] dt or use "
                "scheme = \"implicit\")")

    def _check_fields(self, master, step: int) -> None:
        """DivergenceError naming the first non-finite output field, blaming the unit that stepped
        first if its outputs are bad (its inputs were finite)."""
        first, second = ((master.fluid, master.structure) if master.scheme.fluid_first
                         else (master.structure, master.fluid))
        fields = {master.fluid: (("p", master.p_f),), master.structure: (("u", master.u_s), ("v", master.v_s))}
        for unit in (first, second):
            for name, a in fields[unit]:
                if not np.all(np.isfinite(a)):
                    k = int(np.flatnonzero(~np.isfinite(a.reshape(len(a), -1)).any(axis=1))[0])
                    raise DivergenceError(f"{unit.label}: output {name} is not finite (NaN/inf) "
                                          f"{_where(master, step)}, first at point/element {k}")


def _where(master, step: int) -> str:
    return f"at step {step} (t = {master.t:.9g} s)"
