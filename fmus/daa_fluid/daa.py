"""DAA fluid unit: scattered pressure on a closed wet surface by a doubly asymptotic approximation.

Conventions (docs/conventions.md, docs/daa.md §1): SI, global frame, normals n into the fluid,
pressure positive in compression, v_n = v.n > 0 when the wall moves into the fluid, force on the
structure f = -p A n.
u_s = v_n - u_i is the scattered normal velocity (u_i = u_inc.n, incident field alone), xi_s = int u_s dt
the scattered normal displacement (= u.n - int u_i dt for a structure starting from rest at u = 0).

Operators (bem.py): L_s = A^-1 S, S = 1/2 (A L + (A L)^T), L = H^-1 G; A-orthonormal eigenbasis
S Phi = A Phi Lam, so a physical vector w has modal coordinates w^ = Phi^T A w and w = Phi w^.
K = diag(kappa_i), the panel mean curvature (curvature.py).

Orders (matrix forms of docs/daa.md §2, with the velocity/"integrated" forms of docs/daa.md §4.1
that are actually integrated; none needs the structure's acceleration), one strategy class each in
orders.py:

* "pwa"  plane-wave approximation          p_s = rho c u_s.
* "vma"  virtual mass                      p_s = rho L_s du_s/dt (backward difference over the step:
         lagged acceleration, stable in a staggered coupling only below the structural mass).
* "daa1" L dp_s/dt + c p_s = rho c L du_s/dt (Geers 1971).
* "daa2" the seed paper's eq. 20: L p_s'' + c p_s' + c^2 L^-1 p_s = rho c (L u_s'' + c u_s').
* "cdaa2" curvature-corrected DAA2, exact for the sphere's n = 0 and n = 1:
         L p_s'' + c p_s' + c^2 N p_s = rho c (L u_s'' + c (I - L K) u_s'),  N = L^-1 - K, as an added
         mass rho L in series with a dashpot rho c parallel to a spring rho c^2 N+ (N projected onto
         its non-negative part: passive on every body).
* "daa2d" (called "daa2c" before 0.1) the curvature in the damping:
         L p_s'' + c(1 + L K) p_s' + c^2 L^-1 p_s = rho c (L u_s'' + c u_s'); exact only for n = 0.

Time integration over a communication step [t, t + dt] (``substeps`` equal sub-steps h): the input
(un, vn) names the state the wall ends the step in, x1 = un + dt vn, v1 = vn (the form of a held
motion; docs/coupling.md §3.2), and the wall's normal position follows the cubic from the last step's
end state (x0, v0) to (x1, v1), so that its mean velocity over the step is (x1 - x0)/dt to O(dt^2)
rather than the end velocity v1 (holding the given motion made the fluid's state first order in dt).
Over each sub-step the scattered input is modelled consistently with xi_s' = u_s: u_s constant at its
exact sub-step mean u_m = (xi_s(end) - xi_s(start))/h (the wall position on the cubic, the incident
displacement sampled exactly at the sub-step ends) and xi_s linear between its exact end values
(second order like the midpoint rule, and an incident jump inside a sub-step keeps its timing:
docs/verification.md §3, docs/daa.md §4.6). The path from the last end state lowers the unpredicted
staggered limit of the breathing mode (kappa lam ~ 1) from a = rho c dt / m = 2 to 1.6 (daa2; the
master's guardrail uses it), while the predictor's limit 2/3 is unchanged (docs/coupling.md §3.2). Modal equations
are integrated exactly for this input (exponential integrator, no step limit); cdaa2's coupled
modes by the exact 2N x 2N exponential of its deviation system (orders.CDAA2). For daa2d the
non-commuting curvature damping c K (chi' - rho c^2 K u_s) (diagonal in physical space) is split off
symmetrically (Strang: half step of it with chi held, exactly; the modal part exactly; half step again).
Both parts are non-expansive in the chi-energy norm when K >= 0 (convex body), so the scheme is stable
for any step; panels with kappa < 0 make B locally expansive (exp(c |kappa| h / 2)) and are not covered.
The output at t + dt uses the exact end value of xi_s and, for the incident field in p_inc and in
u_s, its mean over [t + dt/2, t + 3 dt/2] (increments of its exact time integrals divided by dt):
second order at t + dt where the field is smooth, and a structure that takes its load linearly over
each step between the outputs receives the incident impulse up to t_n to O(dt^2) wherever the front's
arrival falls (end samples gave each panel an impulse error up to P0 dt/2 that does not cancel over
the body, and the mean over the step just taken delayed the load by dt/2: docs/daa.md §4.6).

Cost per sub-step in dense N x N mat-vecs: daa1/daa2 two (the midpoint projection, the output), daa2d
four (two midpoint projections, the cached B-flow matrix Q, the output), cdaa2 eight (two projections,
the 2N x 2N flow, two output fields), vma two, pwa none, whether or not the structure input changed. Precision: the projections and the output are updated incrementally
with single-precision mat-vecs of the changes (exact double ones every 50 steps) and Q is applied as
I - D with the small D in single precision, so each costs half a double mat-vec (memory traffic); the
error is ~1e-7 of the per-step changes (docs/daa.md §4.5). On a
body where most panels share one curvature D is applied as d0 I plus the rows of the other panels
(``DAA2D._apply_B``), which is cheaper still.

The orders (orders.py) work in the fluid's ``basis`` (modal.ModalBasis: the operator's eigenpairs, the
incremental projections, the per-step coefficients) on the state dict they are handed.
"""
from __future__ import annotations

import copy
import math
import warnings

import numpy as np

from ..geometry import validate
from ..geometry.checks import check_closed_oriented
from .bem import added_mass_operator, cached_added_mass_operator
from .curvature import mean_curvature
from ..wave.incident import IncidentWave
from .modal import ModalBasis
from .orders import ORDERS, RENAMED, hkey, order_class

__all__ = ["DAAFluid", "ORDERS", "RENAMED"]


class DAAFluid:
    """DAA boundary-element fluid on a closed wet surface (module docstring for the equations).

    Attributes after ``initialize``/``step`` (values at the current time ``t``): ``p`` total pressure
    (m,) Pa (incident + scattered, floored at cavitation if enabled), ``p_inc``, ``p_sca`` (m,) Pa,
    ``cavitating`` (m,) bool, ``work`` J (cumulative work of the fluid pressure on the structure,
    -sum_steps sum_j A_j (p_j(t) + p_j(t + dt))/2 [x_j(t + dt) - x_j(t)]: the outputs' trapezoidal
    mean over the step, the load a structure taking it linearly receives, times the increment of the
    wall's normal position x1 = u_n + dt v_n the inputs end in, from one step end to the next;
    docs/coupling.md §3.2).
    Geometry (after ``assemble``): ``centroids`` (m,3), ``normals`` (m,3), ``areas`` (m,), ``curvature``
    (m,) 1/m, ``depth`` (m,) m, ``basis`` the modal.ModalBasis of the operator (None for pwa).
    ``order`` the order's name, ``_order`` its strategy (orders.py). Cost per sub-step in dense N x N mat-vecs: daa1/daa2 two, daa2d four, cdaa2 eight,
    vma two, pwa none (module docstring).
    """

    def __init__(self, mesh, *, rho, c, order="daa2", wave: IncidentWave, substeps=1,
                 p_atm=None, depth=None, gravity=9.81, p_vapour=None, free_surface=None,
                 operator_cache=None):
        """Cheap: validates and stores inputs; the BEM work happens in ``assemble()``.

        rho [kg/m3], c [m/s]: must equal the wave's. Cavitation floor (off when p_vapour is None):
        p + p_atm + rho g d >= p_vapour on the total gauge pressure, with d the element depth below the
        free surface: ``depth`` (scalar or (m,) array, m) if given, else from ``free_surface`` =
        (point, upward unit normal), else 0. p_atm defaults to 101325 Pa when the floor is on. The floor
        clips the output pressure only (the DAA state is not fed back: no cavitation closure/reload).
        ``operator_cache``: a folder where the BEM operator of this mesh is kept and reused
        (``bem.cached_added_mass_operator``), or None (always assembled)."""
        self.mesh = mesh
        self.operator_cache = operator_cache
        self._bem = None
        self.rho = validate.positive("rho", rho, unit="kg/m3")
        self.c = validate.positive("c", c, unit="m/s")
        if order in RENAMED:
            raise ValueError(f"order: {order!r} was renamed {RENAMED[order]!r} (docs/daa.md §2.5): "
                             f"give order = {RENAMED[order]!r}")
        if order not in ORDERS:
            raise ValueError(f"order: expected one of {ORDERS}, got {order!r}")
        self.order = order
        self._order = order_class(self.order)(self)
        if not isinstance(wave, IncidentWave):
            raise ValueError("wave: expected an IncidentWave")
        if not (math.isclose(wave.rho, self.rho, rel_tol=1e-12) and math.isclose(wave.c, self.c, rel_tol=1e-12)):
            raise ValueError(f"wave: its rho, c ({wave.rho}, {wave.c}) must equal the fluid's ({self.rho}, {self.c})")
        self.wave = wave
        self.substeps = validate.count("substeps", substeps, 1)
        self.p_vapour = None if p_vapour is None else float(p_vapour)
        self.p_atm = 101325.0 if p_atm is None else float(p_atm)
        self.gravity = float(gravity)
        self._depth_in = depth
        if free_surface is not None:
            try:
                xa, nu = free_surface
                xa = np.asarray(xa, float).reshape(3)
                nu = np.asarray(nu, float).reshape(3)
            except (TypeError, ValueError):
                raise ValueError("free_surface: expected (point, upward normal) or None") from None
            if not np.linalg.norm(nu) > 0:
                raise ValueError("free_surface: the upward normal must be non-zero")
            free_surface = (xa, nu / np.linalg.norm(nu))
        self.free_surface = free_surface
        self._assembled = False
        self._state = None

    # ------------------------------------------------------------------ set-up
    def assemble(self, operator=None):
        """Geometry checks, BEM operator and eigen-decomposition (idempotent).

        ``operator``: optionally a ``bem.BEMResult`` already computed for this mesh (shared, not copied).
        Raises ValueError (MeshError) for an open, non-manifold or inward-oriented mesh."""
        if self._assembled:
            return self
        mesh = self.mesh
        check_closed_oriented(mesh)
        self.centroids = mesh.cell_centroids()
        self.normals = mesh.cell_normals()
        self.areas = mesh.cell_areas()
        self.curvature = mean_curvature(mesh)
        m = mesh.n_cells
        if operator is not None:
            if operator.Phi.shape[0] != m:     # dense (N modes) or reduced (fast.py: K <= N modes)
                raise ValueError(f"operator: expected an operator for {m} panels, got {operator.Phi.shape[0]}")
            self._bem = operator
        elif self._order.needs_operator and self.operator_cache is not None:
            self._bem = cached_added_mass_operator(mesh, self.operator_cache)
        elif self._order.needs_operator:
            self._bem = added_mass_operator(mesh)
        self.basis = None if self._bem is None else ModalBasis(self._bem, self.areas)
        d = self._depth_in
        if d is not None:
            d = np.broadcast_to(np.asarray(d, float), (m,)).copy()
        elif self.free_surface is not None:
            xa, nu = self.free_surface
            d = (xa - self.centroids) @ nu
        else:
            d = np.zeros(m)
        self.depth = d
        self._sampler = None
        self._order.setup(self.basis)
        reduced = getattr(self._bem, "lam_c", None) is not None or getattr(self._bem, "local", None) is not None
        if reduced and not self._order.integrates_complement:
            warnings.warn(f"order {self.order!r} keeps the reduced operator's complement at the plane-wave "
                          "limit (only daa1, daa2 integrate it; docs/bem.md §8)", stacklevel=2)
        self._assembled = True
        return self

    def _operator(self):
        """The assembled boundary-element operator (bem.BEMResult or reduction.ReducedOperator), assembled
        here for an order that needs none to step (pwa)."""
        self.assemble()
        if self._bem is None:
            self._bem = added_mass_operator(self.mesh)
        return self._bem

    @property
    def time(self):
        """Time of the last completed step [s] (None before ``initialize``)."""
        return None if self._state is None else self._state["t"]

    @property
    def added_mass_matrix(self):
        """M_f = rho S (N, N) kg, symmetric positive definite (a copy)."""
        return self.rho * self._operator().S

    def rigid_added_mass(self):
        """``bem.rigid_added_mass`` of this fluid's operator: the 6 x 6 rigid-body added mass
        (kg, kg m, kg m2; rotations about the wet surface's area centroid) and that origin (3,)."""
        from .bem import rigid_added_mass
        return rigid_added_mass(self._operator(), self.centroids, self.normals, self.areas, self.rho)

    @property
    def operator_modes(self):
        """Modes of the added-mass operator integrated one by one: N for the dense operator, the K
        kept by a reduced one (fast.py; the rest by its local inverse, at lam_c or at the plane-wave limit)."""
        return int(self._operator().lam.size)

    @property
    def eigenvalues(self):
        """Eigenvalues of the A-weighted symmetric L_s [m], ascending (a copy)."""
        return self._operator().lam.copy()

    # ------------------------------------------------------------------ stepping
    def initialize(self, t0=0.0):
        """Fluid at rest at t0 (state zero); outputs at t0 for a structure at rest (u = v = 0)."""
        self.assemble()
        m = self.mesh.n_cells
        p_inc, ui, xi_i = self.sampler(float(t0))
        st = {"t": float(t0), "work": 0.0, "proj": {},
              "us_end": -ui, "xi_end": -xi_i,                   # scattered input at the last step end
              "xii_end": xi_i,                                  # incident displacement at the step end
              "x_end": np.zeros(m), "v_end": np.zeros(m)}      # wall motion u.n, v.n at the last step end
        self._order.init_state(st, m)
        self._state = st
        p_sca = self._order.scattered(st, st["us_end"], st["xi_end"], np.zeros(m))
        self._set_outputs(p_inc, p_sca)
        self.p_instant = self._instant(p_inc, ui)
        self.p_instant_next = np.full(m, np.nan)              # no step length yet: nothing ahead
        return self

    def step(self, t, dt, u, v):
        """Advance from t to t + dt with element-centroid displacement u and velocity v (m, 3) in the
        held form: the wall ends the step at u + dt v with velocity v, on the cubic from the last
        step's end state; per sub-step u_s with its sub-step mean and xi_s linear with slope u_s
        through its midpoint value (module docstring). Afterwards
        ``p``, ``p_inc``, ``p_sca``, ``cavitating``, ``work`` hold their values at t + dt (the incident
        parts as means centred on t + dt, module docstring)."""
        if self._state is None:
            raise ValueError("step: call initialize() first")
        m = self.mesh.n_cells
        u = validate.field("u", u, (m, 3), "element-centroid values")
        v = validate.field("v", v, (m, 3), "element-centroid values")
        n = self.normals
        return self.step_normal(t, dt, np.einsum("id,id->i", u, n), np.einsum("id,id->i", v, n))

    def step_normal(self, t, dt, un, vn):
        """``step`` with the normal components un = u.n (m,) m and vn = v.n (m,) m/s of the motion."""
        if self._state is None:
            raise ValueError("step: call initialize() first")
        st = self._state
        m = self.mesh.n_cells
        un = validate.field("un", un, (m,), "element-centroid normal components")
        vn = validate.field("vn", vn, (m,), "element-centroid normal components")
        dt = validate.positive("dt", dt, unit="s")
        t = float(t)
        if not math.isclose(t, st["t"], rel_tol=1e-9, abs_tol=1e-12 * max(dt, 1e-30)):
            raise ValueError(f"t: the fluid is at t = {st['t']!r} s, got {t!r}")
        k = self.substeps
        h = hkey(dt / k)                                       # sub-step, rounded to 12 digits
        order = self._order
        # the wall's normal path over the step: the cubic from the last step's end state (x0, v0) to
        # the one the input ends in, x1 = un + dt vn, v1 = vn (module docstring)
        x0, v0 = st["x_end"], st["v_end"]
        x1 = un + dt * vn
        if order.integrates:
            um = np.empty((k, m))                               # u_s: its sub-step mean; xi_s: midpoint
            xim = np.empty((k, m))
            xi0 = x0 - st["xii_end"]                            # xi_s at t (incident part kept from t)
            for j in range(k):                                  # k analytic incident samples, O(m) each
                s = (j + 1) / k
                xi_i = self.sampler.displacement(t + s * dt)  # the last one is the step end's
                xs = x1 if j == k - 1 else _hermite(s, dt, x0, v0, x1, vn)
                xi1 = xs - xi_i
                um[j] = (xi1 - xi0) / (dt / k)                  # exact mean of u_s over the sub-step
                xim[j] = 0.5 * (xi0 + xi1)
                xi0 = xi1
            order.advance(st, um, xim, h)
        else:
            xi_i = self.sampler.displacement(t + dt)
        # output: the incident field's mean over the step centred on its end, [t + dt/2, t + 3 dt/2]
        # (exact increments of its time integrals): second order at t + dt where it is smooth, and a
        # structure that takes its load linearly over the step between these values receives the
        # incident impulse to O(dt^2) whatever the arrival falls in the step (docs/daa.md §4.6)
        t_lo, t_hi = t + 0.5 * dt, t + 1.5 * dt
        last = st.get("centred")         # the last step's upper end is this one's lower (equal steps)
        if last is not None and abs(last[0] - t_lo) <= 1e-9 * dt:
            imp_lo, xii_lo = last[1:]
        else:
            imp_lo, xii_lo = self.sampler.integrals(t_lo)
        ahead = st.get("ahead")          # the last step's look-ahead integrals at this one's upper end
        if ahead is not None and abs(ahead[0] - t_hi) <= 1e-9 * dt:
            imp_hi, xii_hi = ahead[1:]
        else:
            imp_hi, xii_hi = self.sampler.integrals(t_hi)
        t_ahead = t + 2.5 * dt                      # the next step's upper end, for the same dt
        imp_ahead, xii_ahead = self.sampler.integrals(t_ahead)
        st["centred"] = (t_hi, imp_hi, xii_hi)
        st["ahead"] = (t_ahead, imp_ahead, xii_ahead)
        pinc_end = (imp_hi - imp_lo) / dt
        ui_end = (xii_hi - xii_lo) / dt
        us_end = vn - ui_end
        st["xii_end"] = xi_i
        xi_end = x1 - xi_i
        p_start = self.p
        dudt = (us_end - st["us_end"]) / dt if order.needs_rate else None   # backward difference
        p_sca = order.scattered(st, us_end, xi_end, dudt)
        st["us_end"], st["xi_end"] = us_end, xi_end
        st["t"] = t + dt
        self._set_outputs(pinc_end, p_sca)
        self.p_instant = self._instant(pinc_end, ui_end)
        self.p_instant_next = self._instant((imp_ahead - imp_hi) / dt, (xii_ahead - xii_hi) / dt)
        # work: the pressure's trapezoidal mean over the step on the wall's displacement over it
        st["work"] -= float(np.dot(self.areas * 0.5 * (p_start + self.p), x1 - x0))
        st["x_end"], st["v_end"] = x1, vn.copy()
        self.work = st["work"]
        return self

    # ------------------------------------------------------------------ internals
    @property
    def sampler(self):
        """The incident wave's sampler at the centroids along the normals (IncidentWave.normal_sampler,
        built once): ``sampler(tau)`` (p, u_i.n, xi_i.n), ``.displacement``, ``.integrals``."""
        if self._sampler is None:
            self._sampler = self.wave.normal_sampler(self.centroids, self.normals)
        return self._sampler

    def _instant(self, p_inc, u_inc):
        """The terms of the output pressure (Pa) that follow the incident field at the output time
        alone, from the incident values it uses (``p_inc`` Pa, ``u_inc`` = u_i.n m/s, (m,)):
        p_inc - rho c u_i, the dashpot's share of u_s = v.n - u_i (p_inc alone for vma). They carry
        every jump a front puts into p: what is left is continuous in time (docs/coupling.md §3.3).
        ``p_instant`` is this at the output time, ``p_instant_next`` at the end of a next step of
        the same length (NaN before the first step)."""
        return p_inc - self.rho * self.c * u_inc if self._order.dashpot else np.array(p_inc, float)

    def _set_outputs(self, p_inc, p_sca):
        self.p_inc = np.asarray(p_inc, float).copy()
        self.p_sca = p_sca
        p = p_inc + p_sca
        if self.p_vapour is not None:
            floor = self.p_vapour - self.p_atm - self.rho * self.gravity * self.depth
            self.cavitating = p < floor
            p = np.maximum(p, floor)
        else:
            self.cavitating = np.zeros(p.shape, bool)
        self.p = p
        self.work = self._state["work"]

    # ------------------------------------------------------------------ state
    def get_state(self) -> dict:
        """Deep copy of every evolving array/scalar (state and outputs)."""
        if self._state is None:
            raise ValueError("get_state: call initialize() first")
        out = {"state": copy.deepcopy(self._state)}
        for name in _OUTPUTS + _LOOK_AHEAD:
            out[name] = getattr(self, name).copy()
        return out

    def set_state(self, state):
        """Restore a dict from ``get_state`` (copied, so later steps do not alter it)."""
        try:
            st = copy.deepcopy(state["state"])
            outs = {name: np.array(state[name], copy=True) for name in _OUTPUTS}
            m = outs["p"].shape[0]
            # a state saved before the look-ahead outputs existed has none: NaN, nothing known ahead
            outs.update({name: np.array(state.get(name, np.full(m, np.nan)), copy=True)
                         for name in _LOOK_AHEAD})
        except (KeyError, TypeError, IndexError):
            raise ValueError("state: expected a dict returned by get_state()") from None
        self._state = st
        for name, val in outs.items():
            setattr(self, name, val)
        self.work = st["work"]


#: the evolving outputs a state carries, and its look-ahead outputs (absent from older states)
_OUTPUTS = ("p", "p_inc", "p_sca", "cavitating")
_LOOK_AHEAD = ("p_instant", "p_instant_next")


def _hermite(s, dt, x0, v0, x1, v1):
    """The cubic through x0 with slope v0 at s = 0 and x1 with slope v1 at s = 1 (time s dt), at s."""
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * x0 + (s3 - 2 * s2 + s) * dt * v0
            + (3 * s2 - 2 * s3) * x1 + (s3 - s2) * dt * v1)

