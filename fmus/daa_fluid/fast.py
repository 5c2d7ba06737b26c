"""Fast fluid operator: G, H mat-vecs by the fast multipole method, L = H^-1 G by GMRES, and a reduced
A-orthonormal eigenbasis of L_s (the K largest eigenvalues) by Lanczos (docs/bem.md §8).

Same discretization as bem.py (constant panels, centroid collocation, normals into the fluid):

    G q = FMM_1pt(G) q + C_G q,    H q = FMM_1pt(H) q + C_H q

FMM_1pt: the 1-point (centroid, cell area vector) rule for every pair i != j, summed by the Flatiron
FMM3D Laplace FMM (``fmm3dpy.lfmm3d``: charges A_j q_j for G, dipoles -a_j q_j for H, a_j the cell area
vector) to relative precision ``eps``; C_G, C_H: sparse near-field corrections = (refined quadrature of
``bem.near_field``) - (1-point value) on the pairs with r_ij < eta_far d_j, plus the exact self terms
(G_ii from ``bem.polygon_inverse_r_integral``, H_ii = 2 pi). Up to the FMM error this is bem.assemble_GH
applied to a vector.

Transposes (for S = 1/2 (A L + L^T A)): (G^T q)_i = A_i sum_j q_j / r_ij (far) = A_i FMM(charges q),
(H^T q)_i = a_i . sum_j q_j (x_i - x_j) / r_ij^3 (far) = -a_i . FMM-gradient(charges q), plus C^T.

H (second kind, 2 pi I + compact) is solved by GMRES with the incomplete LU of the near-field H (C_H with
the diagonal; scipy.sparse.linalg.spilu, drop_tol 1e-3, fill factor 2) as preconditioner. The
eigenpairs of the A-symmetric L_s = A^-1 S come from ARPACK (scipy.sparse.linalg.eigsh) on
A^-1/2 S A^-1/2 (each mat-vec: one L and one L^T application = two GMRES solves).

The result (``ReducedOperator``) has the attributes daa.py reads from a bem.BEMResult: ``A`` (N,) m2,
``lam`` (K,) m ascending, ``Phi`` (N, K) with Phi^T A Phi = I, ``h_rowsum`` (N,). daa.py then integrates
the K retained modes exactly, as in the dense case; the complement (modes with lam < lam[0]) carries no
modal state, so it gets the early-time (plane-wave) limit p = rho c u_s of the daa orders (daa2d: with
its curvature term) and no pressure under vma. docs/bem.md §8 gives the measured error of that truncation.
"""
from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import bem

_4PI = 4.0 * np.pi

__all__ = ["FastGH", "ReducedOperator", "reduced_operator", "cached_reduced_operator"]


def _fmm():
    try:
        import fmm3dpy
    except ImportError as exc:       # a declared dependency (pyproject.toml); say so rather than fail later
        raise ImportError("the fast fluid operator needs fmm3dpy (pip install fmm3dpy)") from exc
    return fmm3dpy


class FastGH:
    """Mat-vecs with G [m], H [-], G^T, H^T of bem.assemble_GH for one mesh, without forming them.

    eps: FMM relative precision (FMM3D's ``eps``); eta_far, eta_near, near_level: bem.near_field's.
    Memory: O(N) for the FMM plus the near-field pairs (~ (eta_far d / h)^2 pi per panel, 4 arrays)."""

    def __init__(self, mesh, *, eps=1e-6, eta_far=4.0, eta_near=1.0, near_level=2):
        if not (0 < eps < 1):
            raise ValueError(f"eps: expected 0 < eps < 1, got {eps!r}")
        self.eps = float(eps)
        geom = bem.panel_geometry(mesh)
        self.geom = geom
        x = geom["x"]
        self.N = N = x.shape[0]
        self.A = geom["A"]
        self.av = geom["area_vec"].sum(axis=1)                       # cell area vectors (N, 3)
        self._src = np.ascontiguousarray(x.T)                        # (3, N) for fmm3dpy
        ii, jj, g, h = bem.near_field(geom, eta_far=eta_far, eta_near=eta_near, near_level=near_level)
        d = x[ii] - x[jj]
        r = np.linalg.norm(d, axis=1)
        g1 = self.A[jj] / r                                          # the 1-point values the FMM adds
        h1 = -np.einsum("kd,kd->k", self.av[jj], d) / r**3
        diag = np.arange(N)
        gii = bem.polygon_inverse_r_integral(geom["vertices"], x, geom["n"])
        rows, cols = np.concatenate([ii, diag]), np.concatenate([jj, diag])
        self.CG = sp.csr_matrix((np.concatenate([g - g1, gii]), (rows, cols)), shape=(N, N))
        self.CH = sp.csr_matrix((np.concatenate([h - h1, np.full(N, 2 * np.pi)]), (rows, cols)), shape=(N, N))
        self.Hnear = sp.csc_matrix((np.concatenate([h, np.full(N, 2 * np.pi)]), (rows, cols)), shape=(N, N))
        self.n_near = ii.size
        self._lu = None
        self.n_fmm = 0                                               # FMM calls so far (cost counter)

    def _lfmm(self, **kw):
        """FMM3D sums with the kernel 1/(4 pi r) (charges) and v.(x - y)/(4 pi r^3) (dipoles v)."""
        self.n_fmm += 1
        return _fmm().lfmm3d(eps=self.eps, sources=self._src, **kw)

    def G(self, q):
        """G q, q (N,) -> (N,) [m * q]."""
        return _4PI * self._lfmm(charges=self.A * q, pg=1).pot + self.CG @ q

    def H(self, q):
        """H q [-]."""
        dip = np.ascontiguousarray((-self.av * q[:, None]).T)
        return _4PI * self._lfmm(dipvec=dip, pg=1).pot + self.CH @ q

    def GT(self, q):
        """G^T q."""
        return _4PI * self.A * self._lfmm(charges=np.ascontiguousarray(q, float), pg=1).pot + self.CG.T @ q

    def HT(self, q):
        """H^T q."""
        grad = self._lfmm(charges=np.ascontiguousarray(q, float), pg=2).grad      # (3, N)
        return -_4PI * np.einsum("id,di->i", self.av, grad) + self.CH.T @ q

    def _solve(self, apply, b, trans, x0, rtol):
        if self._lu is None:     # incomplete LU: the complete one fills in superlinearly (47 s at 8k panels)
            self._lu = spla.spilu(self.Hnear, drop_tol=1e-3, fill_factor=2)
        N = self.N
        op = spla.LinearOperator((N, N), matvec=apply, dtype=float)
        M = spla.LinearOperator((N, N), matvec=lambda r: self._lu.solve(r, trans=trans), dtype=float)
        x, info = spla.gmres(op, b, x0=x0, rtol=rtol, atol=0.0, restart=60, maxiter=20, M=M)
        if info != 0:
            raise RuntimeError(f"fast fluid operator: GMRES on H did not reach rtol {rtol:g} ({info} iterations)")
        return x

    def L(self, q, rtol=None, x0=None):
        """L q = H^-1 G q [m * q] (GMRES to ``rtol``, default 10 eps)."""
        return self._solve(self.H, self.G(q), "N", x0, 10 * self.eps if rtol is None else rtol)

    def LT(self, w, rtol=None, x0=None):
        """L^T w = G^T H^-T w."""
        return self.GT(self._solve(self.HT, w, "T", x0, 10 * self.eps if rtol is None else rtol))

    def h_rowsum(self):
        """sum_j H_ij (N,) = H 1 (4 pi on a closed surface with normals into the fluid)."""
        return self.H(np.ones(self.N))


class ReducedOperator:
    """K-mode added-mass operator for daa.py (module docstring): ``A`` (N,) m2, ``lam`` (K,) m ascending,
    ``Phi`` (N, K) A-orthonormal (S Phi = A Phi diag(lam) for the K largest lam), ``h_rowsum`` (N,);
    ``info``: dict of the set-up (K, eps, FMM calls, seconds, near pairs)."""

    def __init__(self, A, lam, Phi, h_rowsum, info=None):
        self.A, self.lam, self.Phi, self.h_rowsum = A, lam, Phi, h_rowsum
        self.info = dict(info or {})

    @property
    def nbytes(self):
        return self.A.nbytes + self.lam.nbytes + self.Phi.nbytes + self.h_rowsum.nbytes

    @property
    def S(self):
        raise ValueError("the fast (reduced) fluid operator keeps K modes, not the N x N added-mass "
                         "matrix S: use operator = 'dense' for it")


def reduced_operator(mesh, *, modes=200, eps=1e-6, tol=None, check=True, **quad):
    """The ``modes`` largest eigenpairs of L_s = A^-1 S, S = 1/2 (A L + L^T A), by ARPACK on the fast
    mat-vecs (module docstring). tol: eigsh's relative tolerance (default 100 eps). Raises ValueError for
    a wrongly oriented or open surface (sum_j H_ij far from 4 pi, as bem.added_mass_operator) or
    modes outside 1..N-2."""
    t0 = time.perf_counter()
    op = FastGH(mesh, eps=eps, **quad)
    N = op.N
    K = int(modes)
    if not 1 <= K <= N - 2:
        raise ValueError(f"modes (fluid parameter fast_modes): expected 1 <= modes <= N - 2 = {N - 2} for mesh {mesh.name!r}, got {modes!r}")
    h_rowsum = op.h_rowsum()
    if check:
        bem.check_row_sums(mesh, h_rowsum)
    A = op.A
    sa, isa = np.sqrt(A), 1.0 / np.sqrt(A)

    def sym(v):                                       # A^-1/2 S A^-1/2 v
        w = isa * v
        return isa * 0.5 * (A * op.L(w) + op.LT(A * w))

    T = spla.LinearOperator((N, N), matvec=sym, dtype=float)
    lam, V = spla.eigsh(T, k=K, which="LA", tol=100 * eps if tol is None else tol,
                        v0=sa / np.linalg.norm(sa))
    order = np.argsort(lam)
    lam, V = lam[order], V[:, order]
    Phi = V * isa[:, None]
    if check:
        bem.check_eigenvalues(mesh, lam)
    info = {"modes": K, "eps": eps, "fmm_calls": op.n_fmm, "near_pairs": op.n_near,
            "seconds": time.perf_counter() - t0}
    return ReducedOperator(A, lam, Phi, h_rowsum, info)


_ARRAYS = ("A", "lam", "Phi", "h_rowsum")


def operator_key(mesh, **params) -> str:
    """Digest of the mesh, the parameters and the sources of bem.py and this module."""
    h = hashlib.sha256(Path(bem.__file__).read_bytes())
    h.update(Path(__file__).read_bytes())
    h.update(np.ascontiguousarray(mesh.points, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.cells, dtype=np.int64).tobytes())
    h.update(json.dumps(params, sort_keys=True, default=str).encode())
    return h.hexdigest()[:32]


def cached_reduced_operator(mesh, folder, **params):
    """``reduced_operator(mesh, **params)`` through ``folder``/fast-<key>.npz (8 N K bytes: 160 MB at
    N = 50,000, K = 400), by ``bem.npz_cached`` (the 4 most recently used kept, at most 16 GiB)."""
    n = mesh.n_cells

    def load(arrs):
        r = ReducedOperator(*arrs, info={"cached": str(path)})
        return r if r.Phi.shape[0] == n and r.Phi.shape[1] == r.lam.size else None

    path = Path(folder) / f"fast-{operator_key(mesh, **params)}.npz"
    return bem.npz_cached(path, _ARRAYS, load, lambda: reduced_operator(mesh, **params),
                          max_bytes=8 << 30, keep=4, max_total=16 << 30)
