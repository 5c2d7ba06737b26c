"""SPH shell solver: one particle layer on the mid-surface, Mindlin–Reissner directors, MLS in the
tangent plane, total Lagrangian stress points, explicit central differences (velocity-Verlet form).

Units SI; global Cartesian frame; unit directors/normals point from the structure into the fluid
(right-hand rule of the mesh cells); pressure positive in compression acts as the follower force
f = -p A n on the current configuration.  Strains: Green–Lagrange membrane [e11, e22, 2e12],
bending [k11, k22, 2k12] and transverse shear [2e13, 2e23] in the reference tangent frame of each
stress point, the discrete reference values subtracted (a curved shell starts at exactly zero).
Theory: docs/shell.md.
"""
import copy
import math

import numpy as np
import scipy.sparse as sp

try:
    from . import kernels
except ModuleNotFoundError as _exc:     # no numba: the same arithmetic with numpy/scipy
    if not (_exc.name or "").startswith("numba"):
        raise
    from . import kernels_numpy as kernels
from ..geometry import validate
from ..geometry.mesh import SurfaceMesh
from ..meshless import tangent_frames
from .discretization import LAYOUTS
from .dispersion import (highest_frequency, lowest_bending_wavelength,  # noqa: F401
                         mindlin_flexural_frequency, rotary_frequency_shift)
from .discretization import stress_points as make_stress_points
from .hourglass import Hourglass
from .material import Material, ShellSection
from .sections import AUTO_J, LayeredSection, SectionLayout, j2_tables, particle_masses  # noqa: F401
from .mls import mls_operators
from .rotation import quaternion_matrices
from .supports import build_projectors

#: "numba" (compiled parallel kernels) or "numpy" (kernels_numpy.py, where numba is missing)
KERNELS = kernels.BACKEND


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def _csr32(A):
    """(indptr, indices, data) of a sparse matrix in CSR, int32 indices sorted per row (the
    operator form of the kernels)."""
    A = sp.csr_matrix(A, copy=True)
    A.sort_indices()
    return (A.indptr.astype(np.int32), A.indices.astype(np.int32),
            np.ascontiguousarray(A.data, dtype=float))


def _stencils(G1, G2, N):
    """The kernels' stencils of the MLS operators G1, G2, N (ns, n) (kernels.py): (indptr, cols, C)
    over the union of their patterns, columns ascending per stress point, C (nnz, 3) the three
    coefficients (0 where an operator lacks the entry); and its transpose (indptr, rows, C) per
    particle, stress points ascending. int32 indices."""
    G1, G2, N = (sp.csr_matrix(M) for M in (G1, G2, N))
    U = (abs(G1) + abs(G2) + abs(N)).tocsr()
    U.eliminate_zeros()
    U.sort_indices()
    ns, n = U.shape
    rows = np.repeat(np.arange(ns), np.diff(U.indptr))
    cols = U.indices
    C = np.column_stack([np.asarray(M[rows, cols], dtype=float).ravel() for M in (G1, G2, N)])
    order = np.lexsort((rows, cols))
    indptr_t = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=n))])
    return ((U.indptr.astype(np.int32), cols.astype(np.int32), np.ascontiguousarray(C)),
            (indptr_t.astype(np.int32), rows[order].astype(np.int32), np.ascontiguousarray(C[order])))


def _dot3(a, b):
    """sum_c a[:, c] * b[:, c] over the 3 components of axis 1, summed in index order (as
    ``np.sum(a * b, axis=1)``, without its strided reduction)."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _c(a):
    """a as a C-contiguous, writeable float64 array (copied only when it is not one)."""
    a = np.asarray(a, dtype=float)
    return a if a.flags.c_contiguous and a.flags.writeable else np.array(a, order="C")


def _mesh_arrays(mesh):
    """(points (n, 3) m, cells (m, 4) node indices) of ``mesh``, checked (ValueError)."""
    X = np.array(getattr(mesh, "points", None), dtype=float)
    cells = np.array(getattr(mesh, "cells", None), dtype=np.int64)
    if X.ndim != 2 or X.shape[1] != 3 or len(X) < 3:
        raise ValueError(f"mesh.points: expected shape (n>=3, 3), got {X.shape}")
    if cells.ndim != 2 or cells.shape[1] != 4 or cells.min() < 0 or cells.max() >= len(X):
        raise ValueError("mesh.cells: expected (m, 4) node indices into mesh.points")
    return X, cells


def _check_options(stress_points, support, safety, hourglass, shear_stabilization, damping):
    """ValueError naming the first of SPHShell's scalar options out of its range."""
    if stress_points not in LAYOUTS:
        raise ValueError(f"stress_points: expected one of {LAYOUTS}, got {stress_points!r}")
    for name, val, lo in (("support", support, 1.0), ("safety", safety, 0.0)):
        if not (np.isfinite(val) and val > lo):
            raise ValueError(f"{name}: expected a finite number > {lo}, got {val!r}")
    if not safety <= 1.0:
        raise ValueError(f"safety: expected a value in (0, 1], got {safety!r}")
    validate.non_negative("hourglass", hourglass)
    validate.non_negative("shear_stabilization", shear_stabilization)
    validate.non_negative("damping", damping, unit="1/s")


class SPHShell:
    """Explicit SPH shell (see module docstring).

    mesh: object with `points` (n,3) m and `cells` (m,4) (triangles repeat their last node);
    section: ShellSection (material.rho kg/m³, thickness m, resultants(), elastic_moduli());
    support: MLS support radius / local spacing; stress_points: "two_per_cell" | "cell_centre";
    hourglass: dimensionless hourglass penalty (for "cell_centre"); rotary_scaling: "auto" or a
    factor >= 1 on the rotary inertia rho t³ A/12; damping: mass-proportional damping c (1/s);
    supports: iterable of supports.Support; safety: fraction of the stable step used;
    shear_stabilization: alpha >= 0 of the transverse-shear stiffness reduction
    S -> S t²/(t² + alpha h²) per stress point (h its local spacing; Pitkäranta / Lyly–Stenberg
    stabilized Reissner–Mindlin) against shear locking of thin shells (t/h << 1); 0 = off;
    regions: sections.SectionLayout (regions of their own section, non-structural mass and
    smeared stiffeners; its row 0 is ``section``) or None (uniform); masses: iterable of
    sections.PointMass (equipment lumped over particles).
    """

    def __init__(self, mesh, section, *, support=2.0, stress_points="two_per_cell", hourglass=0.0,
                 rotary_scaling="auto", damping=0.0, supports=(), safety=0.8,
                 shear_stabilization=0.0, regions=None, masses=()):
        X, cells = _mesh_arrays(mesh)
        _check_options(stress_points, support, safety, hourglass, shear_stabilization, damping)
        self.section = section
        self.rho = float(section.material.rho)
        self.thickness = float(section.thickness)
        #: regions of their own section (sections.SectionLayout; row 0 = ``section``)
        self.sections = SectionLayout.uniform(section, len(cells)) if regions is None else regions
        if self.sections.cell_region.shape != (len(cells),):
            raise ValueError(f"regions: expected a region row per cell ({len(cells)}), got "
                             f"{self.sections.cell_region.shape}")
        self.uniform = self.sections.is_uniform
        self.X = X
        self.cells = cells
        self.n = len(X)
        self.layout = stress_points
        self.support_factor = float(support)
        self.hourglass = float(hourglass)
        self.damping = float(damping)
        self.safety = float(safety)
        geo = mesh if isinstance(mesh, SurfaceMesh) else SurfaceMesh(X, cells)
        self._particles(geo)
        spts, ops = self._stress_operators(geo, stress_points, float(shear_stabilization))
        self._section_laws(section, spts, ops)
        # reference: the raw strains at X, D (computed against a zero reference), subtracted by
        # the kernels so that the strains are exactly zero there
        self._ref = np.zeros((self.n_stress, 8))
        self._ref = self._strain_array(X, self.D)
        self.spacing = float(np.mean(spts["spacing"]))
        #: particle mass (kg), rotary inertia (kg m²), thickness (m), mass per area (kg/m²),
        #: equipment mass and the rotary-scaling report (sections.particle_masses)
        vars(self).update(particle_masses(self.sections, geo, self.area0, self._scatter, rho=self.rho,
                                          thickness=self.thickness, spacing=self.spacing,
                                          rotary_scaling=rotary_scaling, masses=masses))
        self._supports(supports)
        #: hourglass control (hourglass.Hourglass) or None
        self._H = self._build_hourglass(ops) if self.hourglass > 0.0 else None
        self.stable_dt = self._compute_stable_dt()
        self.last_substeps = 0
        self.initialize()

    # ------------------------------------------------------------------ set-up helpers
    def _particles(self, geo):
        """Particles: directors and areas are the mesh's published node normals and areas (m2);
        the cell-to-node scatter of the follower loads."""
        self.D = geo.node_normals()
        self.t1, self.t2 = tangent_frames(self.D)
        self.area0 = geo.node_areas()
        self._scatter = geo.node_scatter()
        self._scatter32 = _csr32(self._scatter)
        self._cells = np.ascontiguousarray(self.cells, dtype=np.int64)
        self._cell_an = np.empty((len(self.cells), 3))        # work array of follower_forces

    def _stress_operators(self, geo, layout, a_s):
        """Stress points of ``layout`` and their constant MLS operators (value N, gradients G1, G2 in
        the reference tangent frame, 1/m), the kernels' CSR forms and work arrays, and the
        transverse-shear stabilization a_s; returns (stress points, MLS operators)."""
        spts = make_stress_points(geo, layout)
        ops = mls_operators(self.X, spts["x"], spts["normal"], self.support_factor * spts["spacing"])
        self.n_stress = ns = len(spts["x"])
        self.stress_x = spts["x"]
        self.stress_normal = spts["normal"]
        self.stress_weight = _c(spts["weight"])
        self.stress_spacing = spts["spacing"]
        self.shear_stabilization = a_s
        #: region row (into self.sections.regions) of each stress point
        self.stress_region = self.sections.cell_region[spts["cell"]]
        t = self.thickness if self.uniform else self._region_values("thickness")
        #: transverse-shear stiffness factor per stress point (1 without stabilization)
        self.shear_scale = t**2 / (t**2 + a_s * self.stress_spacing**2)
        self._wq = _c(self.stress_weight * self.shear_scale)
        self.stress_radius = ops["radius"]
        self.Nop = ops["N"]
        self.G1, self.G2 = ops["G1"], ops["G2"]
        self.Gop = sp.vstack([ops["G1"], ops["G2"]]).tocsr()
        self.GopT = self.Gop.T.tocsr()
        self.NopT = self.Nop.T.tocsr()
        # hot-path operators of the kernels (the stencils and their transposes) and their work
        # arrays: conjugate forces F (2 ns, 6), Fs (ns, 3)
        self._stencil, self._stencil_t = _stencils(ops["G1"], ops["G2"], ops["N"])
        self._F, self._Fs = np.empty((2 * ns, 6)), np.empty((ns, 3))
        self._mls = ops
        return spts, ops

    def _supports(self, supports):
        """The supports' velocity projectors (supports.build_projectors) and each particle's row in
        them (-1 if unsupported)."""
        self._bc_nodes, self._Pv, self._Pw = build_projectors(tuple(supports), self.X)
        self._Pv, self._Pw = _c(self._Pv), _c(self._Pw)
        #: per particle: its row in _Pv/_Pw, -1 if unsupported
        self._bc_slot = np.full(self.n, -1, dtype=np.int64)
        self._bc_slot[self._bc_nodes] = np.arange(len(self._bc_nodes))

    def _region_values(self, what):
        """A section quantity per stress point (ns,): "thickness" (m) or "youngs" (the plane-stress
        modulus E/(1 - nu²) of the plating, Pa)."""
        v = [r.section.thickness if what == "thickness" else
             r.section.elastic_moduli()[0][0, 0] / r.section.thickness for r in self.sections.regions]
        return np.array(v, dtype=float)[self.stress_region]

    def _section_laws(self, section, spts, ops):
        """The stress points' section laws: the elastic tables (kernel moduli), the J2 kernel's
        tables, or the section's own resultants (a law of another type, or J2 without numba)."""
        lay, own = self.sections, type(section).resultants is ShellSection.resultants
        AD, S, row, bars = lay.moduli(self.stress_region, spts["normal"], ops["e1"], ops["e2"])
        #: elastic fast path: closed-form section moduli, no history (ShellSection's own
        #: resultants of elastic materials)
        self._elastic = own and getattr(section, "material", None) is not None and lay.is_elastic
        self._moduli = (AD, S, row, np.ascontiguousarray(self.stress_region, dtype=np.int64))
        self._point_moduli = None           # the linearised operator's (AD, S) per stress point
        # elastoplastic fast path: ShellSection's own J2 resultants as a kernel
        self._j2 = None
        if (not self._elastic and kernels.BACKEND == "numba" and own
                and all(isinstance(r.section.material, Material) for r in lay.regions)):
            self._j2 = j2_tables(lay) + (bars, row)
        #: the section law of the stress points (the regions' sections where there are several)
        self._law = section if self.uniform else LayeredSection(lay, self.stress_region, bars, row)

    def _build_hourglass(self, ops):
        """The hourglass penalty (hourglass.Hourglass) of this shell's sections."""
        rows = ops["rows"]
        E, t, h = self._youngs(), self.thickness, self.stress_spacing[rows]
        if not self.uniform:
            E, t = self._region_values("youngs")[rows], self._region_values("thickness")[rows]
        return Hourglass(ops, self.Nop, self.G1, self.G2, self.stress_weight, E, t, h,
                         self.stress_normal, self.hourglass)

    def _youngs(self):
        A, Dm, S = self.section.elastic_moduli()
        return float(np.asarray(A)[0, 0]) / self.thickness

    def _hourglass_forces(self, du, dd):
        """Linear hourglass forces on displacements du (n,3[,k]) and director changes dd."""
        return self._H.forces(du, dd)

    def _gather(self, x, d):
        """Stress-point kinematics: gx1, gx2 (mid-surface tangents), dd1, dd2 (director
        derivatives), ds (interpolated director), each (ns, 3)."""
        ns = self.n_stress
        top = self.Gop @ np.hstack([x, d])
        return top[:ns, :3], top[ns:, :3], top[:ns, 3:], top[ns:, 3:], self.Nop @ d

    def _strain_array(self, x, d):
        """Strains E (ns, 8) [membrane, bending 1/m, shear] at x, d (kernels.stress_points with E
        kept and no forces)."""
        E = np.empty((self.n_stress, 8))
        self._stress_points(x, d, E, np.empty((0, 8)), np.empty((0, 6)), np.empty((0, 3)))
        return E

    @property
    def _kernels(self):
        """The time-loop kernels for this shell's size (kernels.kernels_for: serial below
        kernels.PARALLEL_MIN_PARTICLES, parallel from there on)."""
        return kernels.kernels_for(self.n)

    def _stress_points(self, x, d, E, R, F, Fs):
        """kernels.stress_points with this shell's operators, reference, moduli and weights."""
        xd = np.hstack([_c(x), _c(d)])
        return self._kernels.stress_points(self._stencil, xd, self._ref, E, self._moduli, R,
                                     self.stress_weight, self._wq, F, Fs)

    def strains(self, x=None, d=None):
        """Membrane (ns,3), bending (ns,3) 1/m, shear (ns,2) strains at the stress points (the
        arithmetic of ``internal_forces``)."""
        E = self._strain_array(self.x if x is None else x, self.d if d is None else d)
        return np.ascontiguousarray(E[:, :3]), np.ascontiguousarray(E[:, 3:6]), np.ascontiguousarray(E[:, 6:])

    def internal_forces(self, x, d, state):
        """(f_int (n,3) N, m_int (n,3) N·m, new_state, dissipation (ns,) J/m²) at x, d.

        f_int/m_int are the exact transpose of the strain operator: the internal power is
        sum(f_int·v + m_int·omega) for x' = v, d' = omega × d (kernels: stress-point forces,
        then their transposed scatter to the particles)."""
        x, d = _c(x), _c(d)
        F, Fs, none = self._F, self._Fs, np.empty((0, 8))
        if self._elastic:
            if not self._stress_points(x, d, none, none, F, Fs):
                self._law.resultants(*self.strains(x, d), state)   # raises the section's error
            new_state, dissip = state, np.zeros(self.n_stress)
        elif self._j2 is not None:
            R, new_state, dissip = self._j2_resultants(x, d, state)
            self._stress_points(x, d, none, R, F, Fs)
        else:
            Nr, Mr, Qr, new_state, dissip = self._law.resultants(*self.strains(x, d), state)
            self._stress_points(x, d, none, np.hstack([Nr, Mr, Qr]), F, Fs)
            dissip = np.asarray(dissip, dtype=float)
        fh = gh = np.empty((0, 3))
        if self._H is not None:
            fh, gh = (_c(a) for a in self._hourglass_forces(x - self.X, d - self.D))
        f, m = np.empty((self.n, 3)), np.empty((self.n, 3))
        self._kernels.particle_forces(self._stencil_t, F, Fs, d, fh, gh, f, m)
        return f, m, new_state, dissip

    def _j2_resultants(self, x, d, state):
        """(R (ns, 8) resultants, new state, dissipation (ns,) J/m²) of the J2 section at x, d:
        kernels.j2_resultants, the arithmetic of ShellSection.resultants (which raises its
        errors for bad strains or states)."""
        ns, L = self.n_stress, self.section.n_layers
        E = np.empty((ns, 8))
        ok = self._stress_points(x, d, E, np.empty((0, 8)), np.empty((0, 6)), np.empty((0, 3)))
        eps_p0, alpha0 = (state.get(k) if isinstance(state, dict) else None for k in ("eps_p", "alpha"))
        if not ok or np.shape(eps_p0) != (ns, L, 3) or np.shape(alpha0) != (ns, L):
            self._law.resultants(E[:, :3], E[:, 3:6], E[:, 6:], state)      # raises
        z, w, mat, consts, ta, ts, slopes, nt, S, bars, row = self._j2
        R, eps_p, alpha, dissip = np.empty((ns, 8)), np.empty((ns, L, 3)), np.empty((ns, L)), np.empty(ns)
        failed = self._kernels.j2_resultants(E, self._moduli[3], z, w, _c(eps_p0), _c(alpha0), mat,
                                             consts, ta, ts, slopes, nt, S, bars, row, R, eps_p,
                                             alpha, dissip)
        if failed:
            raise RuntimeError(f"plane-stress return mapping did not converge for {failed} stress points")
        return R, {"eps_p": eps_p, "alpha": alpha}, dissip

    # ------------------------------------------------------------------ linearised operator
    def linear_forces(self, du, dphi):
        """Linearised internal forces at the stress-free reference state.

        du (n,3,k) displacements, dphi (n,2,k) director increments along the particle tangents
        t1, t2 (delta d = dphi1 t1 + dphi2 t2). Returns (fu (n,3,k) N, fphi (n,2,k) N·m)."""
        k = du.shape[2]
        n, ns = self.n, self.n_stress
        dd = self.t1[:, :, None] * dphi[:, 0:1, :] + self.t2[:, :, None] * dphi[:, 1:2, :]
        top = (self.Gop @ np.hstack([du.reshape(n, 3 * k), dd.reshape(n, 3 * k)])).reshape(2 * ns, 2, 3, k)
        dgx1, dgx2 = top[:ns, 0], top[ns:, 0]
        ddd1, ddd2 = top[:ns, 1], top[ns:, 1]
        dds = (self.Nop @ dd.reshape(n, 3 * k)).reshape(ns, 3, k)
        GX1, GX2, DD1, DD2, DS = self._reference_kinematics()
        dt = _dot3
        de = np.stack([dt(GX1, dgx1), dt(GX2, dgx2), dt(GX1, dgx2) + dt(GX2, dgx1)], axis=1)
        dkap = np.stack([dt(DD1, dgx1) + dt(GX1, ddd1), dt(DD2, dgx2) + dt(GX2, ddd2),
                         dt(DD2, dgx1) + dt(GX1, ddd2) + dt(DD1, dgx2) + dt(GX2, ddd1)], axis=1)
        dgam = np.stack([dt(DS, dgx1) + dt(GX1, dds), dt(DS, dgx2) + dt(GX2, dds)], axis=1)
        dN, dM, dQ = self._linear_resultants(de, dkap, dgam)
        w = self.stress_weight[:, None]
        (N1, N2, N12), (M1, M2, M12), (Q1, Q2) = (list(a.transpose(1, 0, 2)) for a in (dN, dM, dQ))
        # the stress-point forces [F1 | Fd1] (rows :ns) and [F2 | Fd2] (rows ns:) and Fs, one
        # component at a time (loops over the stress points, not over 3-vectors)
        stack, Fs = np.empty((2 * ns, 6, k)), np.empty((ns, 3, k))
        for i in range(3):
            g1, g2, d1, d2, ds = GX1[:, i], GX2[:, i], DD1[:, i], DD2[:, i], DS[:, i]
            stack[:ns, i] = w * (N1 * g1 + N12 * g2 + M1 * d1 + M12 * d2 + Q1 * ds)
            stack[ns:, i] = w * (N2 * g2 + N12 * g1 + M2 * d2 + M12 * d1 + Q2 * ds)
            stack[:ns, 3 + i] = w * (M1 * g1 + M12 * g2)
            stack[ns:, 3 + i] = w * (M2 * g2 + M12 * g1)
            Fs[:, i] = w * (Q1 * g1 + Q2 * g2)
        out = (self.GopT @ stack.reshape(2 * ns, 6 * k)).reshape(n, 6, k)
        fu = out[:, :3]
        g = out[:, 3:] + (self.NopT @ Fs.reshape(ns, 3 * k)).reshape(n, 3, k)
        if self._H is not None:
            fh, gh = self._hourglass_forces(du, dd)
            fu = fu + fh
            g = g + gh
        fphi = np.stack([_dot3(self.t1[:, :, None], g), _dot3(self.t2[:, :, None], g)], axis=1)
        return fu, fphi

    def _reference_kinematics(self):
        """``_gather`` at the reference state X, D, each (ns, 3, 1): constant, built once."""
        ref = getattr(self, "_ref_kinematics", None)
        if ref is None:
            ref = self._ref_kinematics = tuple(a[:, :, None] for a in self._gather(self.X, self.D))
        return ref

    def _linear_resultants(self, de, dkap, dgam):
        """Elastic resultant increments (ns, 3|3|2, k) of strain increments (ns, 3|3|2, k)."""
        if self.uniform:
            A, Dm, S = (np.asarray(a, dtype=float) for a in self.section.elastic_moduli())
            return (np.einsum("ij,sjk->sik", A, de), np.einsum("ij,sjk->sik", Dm, dkap),
                    np.einsum("ij,sjk->sik", S, dgam) * self.shear_scale[:, None, None])
        if self._point_moduli is None:                         # per stress point, built once
            AD, S, row, reg = self._moduli
            self._point_moduli = (AD[row], S[reg] * self.shear_scale[:, None, None])
        AD, S = self._point_moduli
        dN, dM = AD[:, 0] @ de, AD[:, 1] @ dkap
        if AD.shape[1] == 3:
            dN += AD[:, 2] @ dkap
            dM += AD[:, 2] @ de
        return dN, dM, S @ dgam

    def linear_stiffness(self):
        """Dense linearised stiffness K (5n, 5n) and lumped mass diagonal (5n,) at the reference.

        DOF order: [u_x, u_y, u_z, phi_1, phi_2] per particle. For small models (tests) only."""
        n = self.n
        eye = np.eye(5 * n).reshape(n, 5, 5 * n)
        fu, fphi = self.linear_forces(np.ascontiguousarray(eye[:, :3]), np.ascontiguousarray(eye[:, 3:]))
        K = np.concatenate([fu, fphi], axis=1).reshape(5 * n, 5 * n)
        return 0.5 * (K + K.T), self._mass_diag()

    def _mass_diag(self):
        return np.column_stack([self.mass, self.mass, self.mass, self.inertia, self.inertia]).reshape(-1)

    def _compute_stable_dt(self):
        """2 / omega_max of the linearised free system (dispersion.highest_frequency)."""
        self.omega_max = highest_frequency(self.linear_forces, self._mass_diag())
        return 2.0 / self.omega_max

    # ------------------------------------------------------------------ state
    def initialize(self, t0=0.0):
        """Reset to the undeformed state at rest at time t0 (s)."""
        n = self.n
        self.t = float(t0)
        self.x = self.X.copy()
        self.v = np.zeros((n, 3))
        self.d = self.D.copy()
        self.omega = np.zeros((n, 3))
        self.q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        self.section_state = self._law.new_state(self.n_stress)
        self.f_int = np.zeros((n, 3))
        self.m_int = np.zeros((n, 3))
        self.f_ext = np.zeros((n, 3))
        self.m_ext = np.zeros((n, 3))
        self._W = dict(internal=0.0, plastic=0.0, external=0.0, damping=0.0)
        self.p_load = np.zeros(n)            # the loads at the end of the last step (the ramp's start)
        self.f_load = np.zeros((n, 3))

    @property
    def u(self):
        """Particle displacements (n, 3), m."""
        return self.x - self.X

    @property
    def rotation(self):
        """Total rotation matrices (n, 3, 3) of the particles' frames (d = rotation @ D)."""
        return quaternion_matrices(self.q)

    @property
    def director(self):
        """Current unit directors (n, 3)."""
        return self.d

    @property
    def energy(self):
        """kinetic, internal (strain energy + plastic dissipation), plastic, external, damping; J."""
        ke = 0.5 * float(np.sum(self.mass * _dot3(self.v, self.v))
                         + np.sum(self.inertia * _dot3(self.omega, self.omega)))
        return dict(kinetic=ke, **self._W)

    def get_state(self):
        """Deep copy of every evolving quantity (for rollback)."""
        return dict(t=self.t, x=self.x.copy(), v=self.v.copy(), d=self.d.copy(),
                    omega=self.omega.copy(), q=self.q.copy(),
                    section_state=copy.deepcopy(self.section_state), f_int=self.f_int.copy(),
                    m_int=self.m_int.copy(), f_ext=self.f_ext.copy(), m_ext=self.m_ext.copy(), W=dict(self._W),
                    p_load=self.p_load.copy(), f_load=self.f_load.copy())

    def set_state(self, state):
        """Restore a state from get_state() (copied; bit-identical continuation)."""
        self.t = float(state["t"])
        for key in ("x", "v", "d", "omega", "q", "f_int", "m_int", "f_ext", "m_ext", "p_load", "f_load"):
            val = np.array(state[key], dtype=float, copy=True)
            if val.shape != getattr(self, key).shape:
                raise ValueError(f"state[{key!r}]: expected shape {getattr(self, key).shape}, got {val.shape}")
            setattr(self, key, val)
        self.section_state = copy.deepcopy(state["section_state"])
        self._W = dict(state["W"])

    # ------------------------------------------------------------------ loads and supports
    def pressure_forces(self, pressure, x=None):
        """Follower pressure forces (n,3) N: f_a = -p_a (A n)_a with (A n)_a the share of the
        current area vectors (into the fluid) of the adjacent cells (``kernels.follower_forces``)."""
        x = _c(self.x if x is None else x)
        f = np.empty((self.n, 3))
        self._kernels.follower_forces(x, self._cells, self._scatter32, _c(pressure), self._cell_an, f)
        return f

    def current_normals(self):
        """Unit node normals (n,3) of the current configuration (into the fluid)."""
        an = -self.pressure_forces(np.ones(self.n))
        return an / np.linalg.norm(an, axis=1)[:, None]

    def _external(self, pressure, forces):
        f = np.zeros((self.n, 3)) if forces is None else forces.copy()
        if pressure is not None:
            f += self.pressure_forces(pressure)
        return f

    def set_initial_loads(self, pressure=None, forces=None):
        """Loads at the initial time (pressure (n,) Pa, forces (n,3) N): the start of the first step's
        ramp (``step``)."""
        self.p_load = np.zeros(self.n) if pressure is None else np.array(pressure, dtype=float)
        self.f_load = np.zeros((self.n, 3)) if forces is None else np.array(forces, dtype=float)
        self.f_ext = self._external(pressure, forces)

    def _constrain(self, v, w):
        """In place: w ⟂ d, then v, w projected on the supports."""
        kernels.constrain(v, w, _c(self.d), self._bc_slot, self._Pv, self._Pw)

    def apply_supports(self):
        """Project the current v, omega on the supports (call after setting initial velocities)."""
        self._constrain(self.v, self.omega)

    # ------------------------------------------------------------------ time stepping
    def n_substeps(self, dt):
        """Number of sub-steps for a communication step dt (s)."""
        return max(1, math.ceil(dt / (self.safety * self.stable_dt) - 1e-12))

    def step(self, t, dt, pressure=None, forces=None, moments=None):
        """Advance from t to t+dt (sub-cycled). pressure (n,) Pa follower, forces (n,3) N global: the
        loads at t + dt, taken linearly over the step from the last step's (``p_load``, ``f_load``;
        docs/coupling.md §3.2). Extension: moments (n,3) N·m global, held (drilling part ignored)."""
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: expected a positive step (s), got {dt!r}")
        if abs(t - self.t) > 1e-9 * max(abs(t), dt):
            raise ValueError(f"t: expected the current time {self.t!r} s, got {t!r}")
        pressure, forces, moments = (self._load(name, a, shape) for name, a, shape in (
            ("pressure", pressure, (self.n,)), ("forces", forces, (self.n, 3)),
            ("moments", moments, (self.n, 3))))
        nsub = self.n_substeps(dt)
        self.last_substeps = nsub            # reporting (contract n_substeps)
        h = dt / nsub
        self.m_ext = np.zeros((self.n, 3)) if moments is None else _c(moments)
        for key in ("x", "v", "d", "omega", "q", "f_int", "m_int", "f_ext"):     # the kernels' layout
            setattr(self, key, _c(getattr(self, key)))
        p0, f0 = self.p_load, self.f_load
        p1 = np.zeros(self.n) if pressure is None else pressure
        f1 = np.zeros((self.n, 3)) if forces is None else forces
        ramp_p = pressure is not None or p0.any()
        for k in range(1, nsub + 1):
            s = k / nsub
            # the loads at the sub-step's end, on the ramp from the last step's end to the new ones
            p = (p1 if k == nsub else p0 + s * (p1 - p0)) if ramp_p else None
            f = f1 if k == nsub else f0 + s * (f1 - f0)
            self._substep(h, p, f)
        self.p_load, self.f_load = p1.copy(), f1.copy()
        self.t = t + dt

    @staticmethod
    def _load(name, a, shape):
        """``a`` as a float array of ``shape`` with finite values (ValueError naming it), or None."""
        if a is None:
            return None
        a = np.asarray(a, dtype=float)
        if a.shape != shape or not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: expected finite values of shape {shape}, got {a.shape}")
        return a

    def _substep(self, h, pressure, forces):
        """One central-difference step of length h s (kernels.predict, internal forces,
        kernels.correct, work increments)."""
        c, n = self.damping, self.n
        sup = (self._bc_slot, self._Pv, self._Pw)
        vh, wh, x, d = (np.empty((n, 3)) for _ in range(4))
        q = np.empty((n, 4))
        self._kernels.predict(h, c, self.v, self.omega, self.f_ext, self.f_int, self.m_ext, self.m_int,
                        self.mass, self.inertia, self.x, self.q, self.d, self.D, *sup, vh, wh, x, q, d)
        self.x, self.q, self.d = x, q, d
        f_int, m_int, state, dissip = self.internal_forces(x, d, self.section_state)
        f_ext = self._external(pressure, forces)
        v, w = np.empty((n, 3)), np.empty((n, 3))
        wi, we, wd = self._kernels.correct(h, c, vh, wh, f_ext, f_int, self.m_ext, m_int, self.mass,
                                     self.inertia, d, *sup, self.f_ext, self.f_int, self.m_int, v, w)
        W = self._W
        W["internal"] += wi
        W["external"] += we
        if dissip is not None and not self._elastic:
            W["plastic"] += float(np.sum(self.stress_weight * dissip))
        if c > 0.0:
            W["damping"] += c * h * wd
        self.v, self.omega = v, w
        self.f_int, self.m_int, self.f_ext = f_int, m_int, f_ext
        self.section_state = state
