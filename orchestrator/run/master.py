"""The co-simulation master: owns the two units and the maps between them, and advances them by a
coupling scheme (:mod:`orchestrator.coupling`: explicit serial staggering in either order, or
implicit coupling with rollback).

Exchanges use preallocated buffers (:mod:`orchestrator.coupling.exchange`): one FMI call per field
and direction per step, or one for all of a unit's fields with memory channels (contract 1.3).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..coupling.exchange import LoadMap, MotionMap
from ..coupling.explicit import SerialExplicit
from ..coupling.scheme import CouplingScheme
from ..coupling.mapping import InterfaceMaps
from ..errors import UnitError, UnitInputError
from ..fmu.unit import Unit


@dataclass
class Timers:
    """Wall time (s) per phase."""

    fluid: float = 0.0
    structure: float = 0.0
    mapping: float = 0.0
    exchange: float = 0.0
    output: float = 0.0
    setup: float = 0.0
    iterations: float = 0.0   # whole implicit steps (includes their fluid/structure/exchange time)
    parallel: float = 0.0     # the units' concurrent doSteps (parallel scheme)

    def as_dict(self):
        return dict(self.__dict__)


def _numbers(obj) -> dict:
    """Copies of an object's numpy-array and number attributes (not bools)."""
    return {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in vars(obj).items()
            if isinstance(v, (np.ndarray, int, float)) and not isinstance(v, bool)}


def _restore(obj, state: dict, what: str) -> None:
    """Put :func:`_numbers` back: arrays copied into the existing ones (some are exchange buffers);
    a value the object now derives (a property, e.g. from an earlier version's state) is skipped."""
    for k, v in state.items():
        if isinstance(getattr(type(obj), k, None), property):
            continue
        cur = getattr(obj, k, None)
        if isinstance(v, np.ndarray) and isinstance(cur, np.ndarray):
            if cur.shape != v.shape:
                raise ValueError(f"{what} state {k}: expected shape {cur.shape}, got {v.shape}")
            np.copyto(cur, v)
        else:
            setattr(obj, k, v)


class Master:
    """Couples ``structure`` and ``fluid`` (instances of :class:`Unit`, not yet instantiated)."""

    def __init__(self, structure: Unit, fluid: Unit, *, scheme: CouplingScheme | None = None,
                 loads="consistent", support=1.5, normal_cos_min=0.5, fluid_motion="auto"):
        """``scheme``: the coupling scheme (``orchestrator.coupling.scheme.make_scheme``; None:
        explicit fluid first with the linear predictor). ``fluid_motion``: how the motion is sent to
        the fluid: "normal" (un, vn), "vector" (u, v) or "auto" (normal components when the fluid
        has them)."""
        if fluid_motion not in ("auto", "normal", "vector"):
            raise ValueError(f"fluid_motion: expected 'auto', 'normal' or 'vector', got {fluid_motion!r}")
        self.fluid_motion = fluid_motion
        self.structure, self.fluid = structure, fluid
        self.scheme = SerialExplicit() if scheme is None else scheme
        self.scheme.check(self)
        self.loads = loads
        self.support, self.normal_cos_min = support, normal_cos_min
        if loads == "conservative" and not structure.has("f"):
            raise UnitError(f"{structure.label}: conservative loads need the force input 'f[i,k]', "
                            "which this FMU does not have (use loads = \"consistent\")")
        self.timers = Timers()
        self.work_interface = 0.0
        #: a run's orchestrator.monitor.DivergenceMonitor (its state is part of get_state)
        self.monitor = None

    # --- setup -------------------------------------------------------------------------------------
    def setup(self, params_s: dict, params_f: dict, t0: float = 0.0) -> None:
        tic = time.perf_counter()
        s, f = self.structure, self.fluid
        s.instantiate(params_s, t0)
        f.instantiate(params_f, t0)
        self.xs, self.ns, self.As = s.get("x0").copy(), s.get("n0").copy(), s.get("area").copy()
        self.xf, self.nf, self.Af = f.get("xc").copy(), f.get("nc").copy(), f.get("area").copy()
        try:
            self.maps = InterfaceMaps(self.xs, self.ns, self.As, self.xf, self.nf, self.Af,
                                      support=self.support, normal_cos_min=self.normal_cos_min,
                                      loads=self.loads)
        except ValueError as exc:
            # the meshes and [coupling] support / normal_cos_min come from the case: bad input
            raise UnitInputError(f"interface mapping between {s.label} and {f.label} failed: {exc} "
                                 "(check [coupling] support and normal_cos_min, and the meshes)") from exc
        self._g_f = -(self.Af[:, None] * self.nf)   # fluid element force per unit pressure, m2
        self.load_map = LoadMap(s, f, self.maps, self.loads, self.As, self.ns, self.timers)
        # explicit coupling with a fluid that takes un and vn maps straight to the normal components
        self.motion_map = MotionMap(s, f, self.maps, self.nf, self.fluid_motion, self.timers,
                                    fused=not self.scheme.vector_motion)
        self._un_old = np.zeros(f.n)        # step-start copies (interface work)
        self._p_old = np.zeros(f.n)
        self.motion_map.send()
        f.initialize()
        self.load_map.transfer()
        s.initialize()
        self.motion_map.read()
        self.motion_map.accept()
        #: the fluid pressure behind the load the structure took at the end of its last step (Pa)
        self._p_loaded = self.p_f.copy()
        self.t = t0
        for unit, arrays in ((f, (self.p_f,)), (s, (self.u_s, self.v_s))):
            if not all(np.all(np.isfinite(a)) for a in arrays):
                raise UnitError(f"{unit.label}: non-finite initial outputs (NaN/inf) at t = {t0:.9g} s")
        self.timers.setup += time.perf_counter() - tic

    # --- what the maps last moved ----------------------------------------------------------------------
    @property
    def p_f(self) -> np.ndarray:
        """Fluid element pressure (Pa) last read."""
        return self.load_map.p_f

    @property
    def u_s(self) -> np.ndarray:
        """Structure displacement (m) last read."""
        return self.motion_map.u_s

    @property
    def v_s(self) -> np.ndarray:
        """Structure velocity (m/s) last read."""
        return self.motion_map.v_s

    @property
    def normal_inputs(self) -> bool:
        """The fluid takes the motion as normal components (un, vn)."""
        return self.motion_map.normal_inputs

    # --- one communication step ------------------------------------------------------------------------
    def step(self, dt: float) -> None:
        t = self.t
        un_old, p_old = self._un_old, self._p_old
        self.motion_map.normal_displacement(out=un_old)
        np.copyto(p_old, self.p_f)
        report = self.scheme.step(self, dt)
        if not report.converged:
            raise UnitError(f"{self.scheme.name} coupling did not converge in {report.iterations} "
                            f"iterations at t = {t:.9g} s (motion residual {report.residual:.2e}); "
                            "raise coupling.implicit.max_iterations or reduce dt")
        # work of the fluid pressure on the interface, fluid side: the load the structure took over
        # the step, linear from the one of the last step's end to the new one (at t + dt when the
        # fluid steps first, at t otherwise, or the predicted one), by the trapezoidal rule, times the
        # displacement increment of the fluid elements (docs/coupling.md §1)
        p_new = self.scheme.loaded_pressure(self.p_f, p_old)
        p_mean = 0.5 * (self._p_loaded + p_new)
        self.work_interface -= float(np.dot(p_mean * self.Af, self.motion_map.normal_displacement() - un_old))
        np.copyto(self._p_loaded, p_new)
        self.t = t + dt

    def force_balance(self) -> tuple[np.ndarray, np.ndarray]:
        """(total force from the fluid side, total load applied on the structure side), N."""
        return self._g_f.T @ self.p_f, self.load_map.load_force

    # --- checkpoint ---------------------------------------------------------------------------------
    def get_state(self) -> dict:
        """Copies of everything of the master that evolves, for a checkpoint (not the units' states):
        every numpy array and number attribute of the master and its maps — time t (s), interface
        work (J), the exchange buffers and the previous motion/loads that the next step reads — and
        the coupling scheme's memory. Constant attributes (geometry) come along; restoring them is a
        no-op."""
        state = _numbers(self)
        state["load_map"] = _numbers(self.load_map)
        state["motion_map"] = _numbers(self.motion_map)
        state["scheme"] = self.scheme.get_state()
        if self.monitor is not None:
            state["monitor"] = self.monitor.get_state()
        # the units' exchange buffers: what the master last read or sent (e.g. a probe reads them)
        state["unit_fields"] = {u.name: {k: v.copy() for k, v in u.fields.items()}
                                for u in (self.structure, self.fluid)}
        return state

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state` after :meth:`setup` of the same case."""
        state = dict(state)
        for k, obj in (("load_map", self.load_map), ("motion_map", self.motion_map)):
            if k not in state:
                raise ValueError(f"master state: no {k} (a checkpoint of another version)")
            _restore(obj, state.pop(k), k)
        if "scheme" in state:
            self.scheme.set_state(state.pop("scheme"))
        if "monitor" in state:
            self.monitor.set_state(state.pop("monitor"))
        fields = state.pop("unit_fields")
        for u in (self.structure, self.fluid):
            for name, x in fields[u.name].items():
                np.copyto(u.fields[name], x)
        _restore(self, state, "master")
        self.structure.time = self.fluid.time = self.t

    def close(self) -> None:
        self.structure.close()
        self.fluid.close()
