"""The co-simulation master: staggered coupling of a structure and a fluid unit (paper Table 1).

One communication step [t, t+dt], ``order="fluid_first"`` (the paper's):
    (c) fluid.doStep      with the structure motion at t mapped to the fluid elements -> p(t+dt)
    (d) map the pressure to structure loads (MLS, consistent or conservative)
    (e,f) structure.doStep with the loads at t+dt                                    -> motion(t+dt)
    (g) map the motion to the fluid element centroids (used by the next step)
``order="structure_first"``: the structure steps first with the loads at t, then the fluid with the
motion at t+dt.

Exchanges use preallocated buffers: one FMI call per field and direction per step, or one for all
of a unit's fields with memory channels (contract 1.3). Stability limit: docs/coupling.md §3.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .fmu import Unit, UnitError, UnitInputError
from .mapping import InterfaceMaps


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

    def as_dict(self):
        return dict(self.__dict__)


class Master:
    """Couples ``structure`` and ``fluid`` (instances of :class:`Unit`, not yet instantiated)."""

    def __init__(self, structure: Unit, fluid: Unit, *, loads="consistent", support=1.5,
                 normal_cos_min=0.5, order="fluid_first", implicit=None, fluid_motion="auto"):
        """``implicit``: an :class:`orchestrator.implicit.ImplicitCoupling`, or None (explicit).
        ``fluid_motion``: how the motion is sent to the fluid: "normal" (un, vn), "vector" (u, v) or
        "auto" (normal components when the fluid has them: a third of the values per exchange)."""
        if fluid_motion not in ("auto", "normal", "vector"):
            raise ValueError(f"fluid_motion: expected 'auto', 'normal' or 'vector', got {fluid_motion!r}")
        self.fluid_motion = fluid_motion
        self.s, self.f = structure, fluid
        self.implicit = implicit
        if implicit is not None:
            implicit.check(self)
        self.loads, self.order = loads, order
        self.support, self.normal_cos_min = support, normal_cos_min
        if loads == "conservative" and not structure.has("f"):
            raise UnitError(f"{structure.label}: conservative loads need the force input 'f[i,k]', "
                            "which this FMU does not have (use loads = \"consistent\")")
        self.use_pressure = loads == "consistent" and structure.has("p")
        self.timers = Timers()
        self.work_interface = 0.0
        #: a run's orchestrator.monitor.DivergenceMonitor (its state is part of get_state)
        self.monitor = None

    # --- setup -------------------------------------------------------------------------------------
    def setup(self, params_s: dict, params_f: dict, t0: float = 0.0) -> None:
        tic = time.perf_counter()
        s, f = self.s, self.f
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
        self.u_f = np.zeros((f.n, 3))
        self.v_f = np.zeros((f.n, 3))
        self.u_f_new = np.zeros((f.n, 3))
        self.v_f_new = np.zeros((f.n, 3))
        self._p_old = np.zeros(f.n)          # step-start copy (interface work)
        self.p_s = np.zeros(s.n)
        self.f_s = np.zeros((s.n, 3))
        self._g_s = -(self.As[:, None] * self.ns)   # structure force per unit pressure
        self._g_f = -(self.Af[:, None] * self.nf)   # fluid element force per unit pressure
        # per motion quantity: the normal component (un / vn) or the vector (u / v), whichever the
        # fluid has; "auto" prefers the normal component (a third of the values)
        mode = self.fluid_motion
        self._send_normal = {}
        for vec, nrm in (("u", "un"), ("v", "vn")):
            has_n, has_v = f.has(nrm), f.has(vec)
            if (mode == "normal" and not has_n) or (mode == "vector" and not has_v):
                want = f"{nrm}[j]" if mode == "normal" else f"{vec}[j,k]"
                raise UnitError(f"{f.label}: fluid_motion = {mode!r} needs the input {want}")
            if not (has_n or has_v):
                raise UnitError(f"{f.label}: the fluid has neither the motion input {vec}[j,k] nor {nrm}[j]")
            self._send_normal[vec] = has_n and mode != "vector"
        self.normal_inputs = all(self._send_normal.values())
        self._un_f = np.zeros(f.n)
        self._vn_f = np.zeros(f.n)
        # explicit coupling with a fluid that takes un and vn: map straight to the normal components,
        # both at once (one sparse product; the vector motion at the elements is never formed)
        self._fused = self.normal_inputs and self.implicit is None
        if self._fused:
            self._N_sf = self.maps.normal_motion_operator(self.nf)
            self._uv_s = np.zeros((3 * s.n, 2))
            self._uvn_f = np.zeros((f.n, 2))
        self._un_old = np.zeros(f.n)
        self.send_motion()
        f.initialize()
        self._loads_to_structure()
        s.initialize()
        self._motion_to_fluid()
        self.t = t0
        for unit, arrays in ((f, (self.p_f,)), (s, (self.u_s, self.v_s))):
            if not all(np.all(np.isfinite(a)) for a in arrays):
                raise UnitError(f"{unit.label}: non-finite initial outputs (NaN/inf) at t = {t0:.9g} s")
        self.timers.setup += time.perf_counter() - tic

    # --- exchange helpers ------------------------------------------------------------------------------
    def _loads_to_structure(self) -> None:
        tic = time.perf_counter()
        self.p_f = self.f.get("p")
        t1 = time.perf_counter()
        if self.use_pressure:
            self.maps.pressure_to_structure(self.p_f, out=self.p_s)
            self.load_force = self._g_s.T @ self.p_s
        elif self.loads == "conservative":
            self.maps.forces_to_structure(self.p_f, out=self.f_s)
            self.load_force = self.f_s.sum(axis=0)
        else:  # consistent pressure applied as fixed-direction forces
            self.maps.pressure_to_structure(self.p_f, out=self.p_s)
            np.multiply(self._g_s, self.p_s[:, None], out=self.f_s)
            self.load_force = self.f_s.sum(axis=0)
        t2 = time.perf_counter()
        if self.use_pressure:
            self.s.set("p", self.p_s)
        else:
            self.s.set("f", self.f_s)
        t3 = time.perf_counter()
        self.timers.exchange += (t1 - tic) + (t3 - t2)
        self.timers.mapping += t2 - t1

    def _motion_from_structure(self) -> None:
        """Read the structure motion and map it to the fluid elements (into u_f_new, v_f_new)."""
        tic = time.perf_counter()
        self.u_s, self.v_s = self.s.get_many(("u", "v"))
        t1 = time.perf_counter()
        if self._fused:          # (un, vn) at the elements, into _uvn_f
            self._uv_s[:, 0] = self.u_s.reshape(-1)
            self._uv_s[:, 1] = self.v_s.reshape(-1)
            self._uvn_f[...] = self._N_sf @ self._uv_s
        else:
            self.maps.motion(self.u_s, out=self.u_f_new)
            self.maps.motion(self.v_s, out=self.v_f_new)
        self.timers.exchange += t1 - tic
        self.timers.mapping += time.perf_counter() - t1

    def send_motion(self) -> None:
        """Set the fluid's motion inputs from u_f, v_f: their normal components un, vn when the fluid
        has them (the contract lets it take either form), else the vectors."""
        values = {}
        for vec, nrm, x, xn in (("u", "un", self.u_f, self._un_f), ("v", "vn", self.v_f, self._vn_f)):
            if self._send_normal[vec]:
                values[nrm] = np.einsum("jk,jk->j", x, self.nf, out=xn)
            else:
                values[vec] = x
        self.f.set_many(values)

    def _motion_to_fluid(self) -> None:
        self._motion_from_structure()
        tic = time.perf_counter()
        if self._fused:
            self._un_f[...] = self._uvn_f[:, 0]
            self._vn_f[...] = self._uvn_f[:, 1]
            self.f.set_many({"un": self._un_f, "vn": self._vn_f})
        else:
            self.u_f[...] = self.u_f_new
            self.v_f[...] = self.v_f_new
            self.send_motion()
        self.timers.exchange += time.perf_counter() - tic

    def normal_displacement(self, out=None) -> np.ndarray:
        """Normal displacement u.nc at the fluid elements (m) as last sent to the fluid."""
        if self._fused:
            return np.copyto(out, self._un_f) if out is not None else self._un_f.copy()
        return np.einsum("jk,jk->j", self.u_f, self.nf, out=out)

    # --- one communication step ------------------------------------------------------------------------
    def step(self, dt: float) -> None:
        t = self.t
        un_old, p_old = self._un_old, self._p_old
        self.normal_displacement(out=un_old)
        np.copyto(p_old, self.p_f)
        if self.implicit is not None:
            tic = time.perf_counter()
            self.implicit.step(self, dt)
            self.u_f[...] = self.u_f_new
            self.v_f[...] = self.v_f_new
            self.timers.iterations += time.perf_counter() - tic
        elif self.order == "fluid_first":
            tic = time.perf_counter()
            self.f.do_step(t, dt)
            self.timers.fluid += time.perf_counter() - tic
            self._loads_to_structure()
            tic = time.perf_counter()
            self.s.do_step(t, dt)
            self.timers.structure += time.perf_counter() - tic
            self._motion_to_fluid()
        else:
            tic = time.perf_counter()
            self.s.do_step(t, dt)
            self.timers.structure += time.perf_counter() - tic
            self._motion_to_fluid()
            tic = time.perf_counter()
            self.f.do_step(t, dt)
            self.timers.fluid += time.perf_counter() - tic
            self._loads_to_structure()
        # work of the fluid pressure on the interface, fluid side: the pressure the structure held
        # over the step (at t+dt when the fluid steps first, at t otherwise) times the displacement
        # increment of the fluid elements — exact for a unit that holds its load over the step
        p_held = self.p_f if (self.order == "fluid_first" or self.implicit is not None) else p_old
        self.work_interface -= float(np.dot(p_held * self.Af, self.normal_displacement() - un_old))
        self.t = t + dt

    def force_balance(self) -> tuple[np.ndarray, np.ndarray]:
        """(total force from the fluid side, total load applied on the structure side), N."""
        return self._g_f.T @ self.p_f, self.load_force

    # --- checkpoint ---------------------------------------------------------------------------------
    def get_state(self) -> dict:
        """Copies of everything of the master that evolves, for a checkpoint (not the units' states):
        every numpy array and number attribute — time t (s), interface work (J), the mapping buffers
        and the previous motion/loads that the next step reads — and the implicit coupling's
        accelerator state. Constant attributes (geometry) come along; restoring them is a no-op."""
        state = {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in vars(self).items()
                 if isinstance(v, (np.ndarray, int, float)) and not isinstance(v, bool)}
        if self.implicit is not None:
            state["implicit"] = self.implicit.get_state()
        if self.monitor is not None:
            state["monitor"] = self.monitor.get_state()
        # the units' exchange buffers: what the master last read or sent (e.g. a probe reads them)
        state["unit_fields"] = {u.name: {k: v.copy() for k, v in u.fields.items()} for u in (self.s, self.f)}
        return state

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state` after :meth:`setup` of the same case; arrays are copied into
        the existing ones (some are the units' exchange buffers)."""
        for k, v in state.items():
            if k == "implicit":
                self.implicit.set_state(v)
                continue
            if k == "monitor":
                self.monitor.set_state(v)
                continue
            if k == "unit_fields":
                for u in (self.s, self.f):
                    for name, x in v[u.name].items():
                        np.copyto(u.fields[name], x)
                continue
            cur = getattr(self, k, None)
            if isinstance(v, np.ndarray) and isinstance(cur, np.ndarray):
                if cur.shape != v.shape:
                    raise ValueError(f"master state {k}: expected shape {cur.shape}, got {v.shape}")
                np.copyto(cur, v)
            else:
                setattr(self, k, v)
        self.s.time = self.f.time = self.t

    def close(self) -> None:
        self.s.close()
        self.f.close()
