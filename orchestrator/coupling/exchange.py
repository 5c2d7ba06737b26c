"""Data exchange between the units: the load map (fluid pressure -> structure loads) and the motion
map (structure motion -> the fluid's motion inputs), each with its preallocated buffers.

Per direction and step one FMI call per field, or one for all of a unit's fields with memory
channels (contract 1.3). Frames: global Cartesian; normals point out of the structure into the fluid,
a positive pressure pushes against them (docs/conventions.md).
"""
from __future__ import annotations

import math
import time

import numpy as np

from interface.contract import LOOK_AHEAD

from ..errors import UnitError


def has_look_ahead(fluid) -> bool:
    """The fluid offers the look-ahead of its pressure (contract 1.6: p_instant, p_instant_next)."""
    return all(fluid.has(name) for name in LOOK_AHEAD)


class LoadMap:
    """Fluid element pressure p_f (Pa) -> structure loads: the mapped pressure p_s (Pa, consistent,
    when the structure takes ``p``), or nodal forces f_s (N: conservative, or the consistent pressure
    times -A n when it does not). ``load_force`` (N) is the total load applied on the structure."""

    def __init__(self, structure, fluid, maps, loads, As, ns, timers):
        self.structure, self.fluid, self.maps, self.loads, self.timers = structure, fluid, maps, loads, timers
        self.use_pressure = loads == "consistent" and structure.has("p")
        self.p_s = np.zeros(structure.n)
        self.f_s = np.zeros((structure.n, 3))
        self._g_s = -(As[:, None] * ns)        # structure force per unit pressure, m2
        self.p_f = None
        #: the fluid offers the pressure's look-ahead (contract 1.6), read by :meth:`look_ahead`
        self.instant = has_look_ahead(fluid)
        self._predicted = None                # scratch: the loads of a predicted pressure

    @property
    def load_force(self) -> np.ndarray | None:
        """The total load (3,) N of the loads last mapped (None before the first), summed when
        asked (the recorder's force balance), not at every step."""
        if self.p_f is None:
            return None
        return self._g_s.T @ self.p_s if self.use_pressure else self.f_s.sum(axis=0)

    def current(self) -> np.ndarray:
        """The structure loads last mapped: p_s (n,) Pa or f_s (n, 3) N, whichever the structure takes."""
        return self.p_s if self.use_pressure else self.f_s

    def send(self, values=None) -> None:
        """Set the structure's load input to the current loads, or to ``values`` (shape of current)."""
        tic = time.perf_counter()
        self.structure.set("p" if self.use_pressure else "f", self.current() if values is None else values)
        self.timers.exchange += time.perf_counter() - tic

    def send_predicted(self, p_f) -> None:
        """Map a predicted fluid pressure p_f (Pa) and set the structure's load input to it; the
        current loads (``current``, ``load_force``) stay those of the pressure last read."""
        tic = time.perf_counter()
        if self._predicted is None:
            self._predicted = (np.zeros_like(self.p_s), np.zeros_like(self.f_s))
        p_s, f_s = self._predicted
        self._map(p_f, p_s, f_s)
        self.timers.mapping += time.perf_counter() - tic
        self.send(p_s if self.use_pressure else f_s)

    def look_ahead(self):
        """The fluid's current p_instant K and p_instant_next (Pa; its buffers, to be used before
        its next step), or (None, None) when it has no look-ahead. Read only by the schemes that
        extrapolate the loads."""
        if not self.instant:
            return None, None
        tic = time.perf_counter()
        K, K_next = (self.fluid.get(name) for name in LOOK_AHEAD)
        self.timers.exchange += time.perf_counter() - tic
        # (p_instant_next may be NaN: nothing known ahead); a finite sum has finite terms
        if not (math.isfinite(K.sum()) or np.all(np.isfinite(K))):
            raise UnitError(f"{self.fluid.label}: output {LOOK_AHEAD[0]} is not finite (NaN/inf), "
                            f"first at element {int(np.flatnonzero(~np.isfinite(K))[0])}")
        return K, K_next

    def transfer(self, *, send=True) -> None:
        """Read the fluid's pressure, map it, and (``send``) set the structure's load input."""
        tic = time.perf_counter()
        self.p_f = self.fluid.get("p")
        t1 = time.perf_counter()
        self._map(self.p_f, self.p_s, self.f_s)
        t2 = time.perf_counter()
        self.timers.exchange += t1 - tic
        self.timers.mapping += t2 - t1
        if send:
            self.send()

    def _map(self, p_f, p_s, f_s) -> None:
        """The loads of the fluid pressure p_f into p_s or f_s, whichever the structure takes."""
        if self.use_pressure:
            self.maps.pressure_to_structure(p_f, out=p_s)
        elif self.loads == "conservative":
            self.maps.forces_to_structure(p_f, out=f_s)
        else:  # consistent pressure applied as fixed-direction forces
            self.maps.pressure_to_structure(p_f, out=p_s)
            np.multiply(self._g_s, p_s[:, None], out=f_s)


class MotionMap:
    """Structure displacement u_s (m) and velocity v_s (m/s) at the structure points -> the fluid's
    motion inputs at its element centroids.

    Per motion quantity the fluid gets the normal component (``un``/``vn``, n = the elements' outward
    normals) or the vector (``u``/``v``), whichever it has; ``mode`` "auto" prefers the normal one (a
    third of the values), "normal"/"vector" insist. With ``fused`` and normal inputs the map goes
    straight to (un, vn) by one sparse product (the vector motion at the elements is never formed);
    the implicit scheme iterates on the vectors, so it builds the map unfused.

    Two motions are held: the *current* one (what the fluid has been sent) and the *new* one (just
    read from the structure); :meth:`accept` makes the new one current. ``send`` sends the current one,
    optionally modified by a predictor (the fluid then sees a motion other than the current one)."""

    def __init__(self, structure, fluid, maps, nf, mode, timers, *, fused=True):
        if mode not in ("auto", "normal", "vector"):
            raise ValueError(f"fluid_motion: expected 'auto', 'normal' or 'vector', got {mode!r}")
        self.structure, self.fluid, self.maps, self.nf, self.timers = structure, fluid, maps, nf, timers
        self.send_normal = {}
        for vec, nrm in (("u", "un"), ("v", "vn")):
            has_n, has_v = fluid.has(nrm), fluid.has(vec)
            if (mode == "normal" and not has_n) or (mode == "vector" and not has_v):
                want = f"{nrm}[j]" if mode == "normal" else f"{vec}[j,k]"
                raise UnitError(f"{fluid.label}: fluid_motion = {mode!r} needs the input {want}")
            if not (has_n or has_v):
                raise UnitError(f"{fluid.label}: the fluid has neither the motion input {vec}[j,k] nor {nrm}[j]")
            self.send_normal[vec] = has_n and mode != "vector"
        self.normal_inputs = all(self.send_normal.values())
        n = fluid.n
        self.u_f = np.zeros((n, 3))
        self.v_f = np.zeros((n, 3))
        self.u_f_new = np.zeros((n, 3))
        self.v_f_new = np.zeros((n, 3))
        self._un_f = np.zeros(n)
        self._vn_f = np.zeros(n)
        self.fused = self.normal_inputs and fused
        if self.fused:
            self._N_sf = maps.normal_motion_operator(nf)
            self._uvn_f = np.zeros((n, 2))
        self.u_s = self.v_s = None
        self._U_end = np.zeros_like(self.current()[0])   # scratch of send_end_state

    def read(self) -> None:
        """Read the structure's motion and map it to the elements (the new motion)."""
        tic = time.perf_counter()
        self.u_s, self.v_s = self.structure.get_many(("u", "v"))
        t1 = time.perf_counter()
        if self.fused:          # (un, vn) at the elements, into _uvn_f: one sparse product per
            # vector (scipy's product of a CSR matrix with a block of two vectors is several
            # times slower than two products with one, with the same sums in the same order)
            self._uvn_f[:, 0] = self._N_sf @ self.u_s.reshape(-1)
            self._uvn_f[:, 1] = self._N_sf @ self.v_s.reshape(-1)
        else:
            self.maps.motion(self.u_s, out=self.u_f_new)
            self.maps.motion(self.v_s, out=self.v_f_new)
        self.timers.exchange += t1 - tic
        self.timers.mapping += time.perf_counter() - t1

    def accept(self, *, send=True) -> None:
        """The new motion becomes the current one, and (``send``) the fluid gets it."""
        tic = time.perf_counter()
        if self.fused:
            self._un_f[...] = self._uvn_f[:, 0]
            self._vn_f[...] = self._uvn_f[:, 1]
            if send:
                self.fluid.set_many({"un": self._un_f, "vn": self._vn_f})
        else:
            self.u_f[...] = self.u_f_new
            self.v_f[...] = self.v_f_new
            if send:
                self.send()
        self.timers.exchange += time.perf_counter() - tic

    def current(self) -> tuple[np.ndarray, np.ndarray]:
        """The current motion (u, v) at the elements as the map holds it: normal components (m,) when
        fused, else vectors (m, 3); m, m/s."""
        return (self._un_f, self._vn_f) if self.fused else (self.u_f, self.v_f)

    def send(self, u=None, v=None) -> None:
        """Set the fluid's motion inputs from the current motion, or from (u, v) given in the shape of
        :meth:`current`: normal components un, vn where the fluid has them (the contract lets it take
        either form), else the vectors."""
        u = self.current()[0] if u is None else u
        v = self.current()[1] if v is None else v
        if self.fused:
            self.fluid.set_many({"un": u, "vn": v})
            return
        values = {}
        for vec, nrm, x, xn in (("u", "un", u, self._un_f), ("v", "vn", v, self._vn_f)):
            if self.send_normal[vec]:
                values[nrm] = np.einsum("jk,jk->j", x, self.nf, out=xn)
            else:
                values[vec] = x
        self.fluid.set_many(values)

    def send_end_state(self, dt: float) -> None:
        """Send the current motion (u1, v1), a state at the end of the step [t, t + dt] (s), in the form
        a fluid that holds its input over the step (velocity V, displacement U + (tau - t) V) needs
        to end the step there: V = v1, U = u1 - dt v1 (U = u(t) + O(dt^2); docs/coupling.md §4)."""
        u1, v1 = self.current()
        np.multiply(v1, -dt, out=self._U_end)
        self._U_end += u1
        self.send(self._U_end, v1)

    def normal_displacement(self, out=None) -> np.ndarray:
        """Normal displacement u.nc at the fluid elements (m) of the current motion."""
        if self.fused:
            return np.copyto(out, self._un_f) if out is not None else self._un_f.copy()
        return np.einsum("jk,jk->j", self.u_f, self.nf, out=out)

    # --- the implicit scheme's view: the current / new motion as one vector [u_f, v_f] -------------
    def vector(self) -> np.ndarray:
        """Current motion [u_f.ravel(), v_f.ravel()] (m, m/s); unfused maps only."""
        return np.concatenate([self.u_f.ravel(), self.v_f.ravel()])

    def new_vector(self) -> np.ndarray:
        """New motion [u_f_new.ravel(), v_f_new.ravel()]; unfused maps only."""
        return np.concatenate([self.u_f_new.ravel(), self.v_f_new.ravel()])

    def set_vector(self, X) -> None:
        """Make X = [u_f.ravel(), v_f.ravel()] the current motion (not sent)."""
        n = self.fluid.n
        self.u_f[...] = X[:3 * n].reshape(n, 3)
        self.v_f[...] = X[3 * n:].reshape(n, 3)
