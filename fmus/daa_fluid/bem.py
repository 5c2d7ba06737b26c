"""Constant-panel collocation BEM for the exterior Laplace problem: G, H, L = H^-1 G and M_f.

One boundary element = one mesh cell, collocation at the cell centroid x_i, normals n into the fluid
(docs/bem.md §2). With the kernel 1/r:

    G_ij = int_{S_j} dS_y / |x_i - y|                                  [m]
    H_ij = 2 pi delta_ij - int_{S_j} d/dn_y (1/|x_i - y|) dS_y
         = 2 pi delta_ij - int_{S_j} n_y.(x_i - y) / |x_i - y|^3 dS_y   [-]

Green's third identity collocated at x_i gives H phi = -G q (q = dphi/dn), so for incompressible flow
p = -rho dphi/dt = rho L dq/dt with L = H^-1 G [m] (the "added-mass length"). On a closed surface
with outward normals sum_j H_ij = 4 pi (the free term 2 pi plus the solid angle 2 pi of the rest).

Quadrature on the source panel (each cell = triangles (0,1,2) and (0,2,3), each with its own area vector):
distance-adaptive, chosen per pair from r_ij / d_j (d_j = diameter of panel j):
  r >= eta_far * d_j          : 1 point (cell centroid, cell area vector),
  eta_near * d_j <= r < eta_far d_j : Dunavant degree-5 (7 points) per triangle,
  r < eta_near * d_j          : the 7-point rule on 4^k sub-triangles (k = ``near_level``).
Self terms: G_ii exactly (analytic integral of 1/r over the flat polygon, the cell projected on its
tangent plane, from the centroid), H_ii = 2 pi (the principal-value double layer vanishes on a flat panel).
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np
import scipy.linalg as sla
from scipy.spatial import cKDTree

__all__ = ["panel_geometry", "triangle_rule", "assemble_GH", "near_field", "polygon_inverse_r_integral",
           "added_mass_operator", "cached_added_mass_operator", "BEMResult", "rigid_modes",
           "rigid_added_mass", "OperatorTooLarge", "dense_peak_bytes", "check_dense_fits"]

# Dunavant (1985) degree-5 7-point rule on the reference triangle: barycentric coordinates, weights (sum 1).
_A1, _B1 = 0.059715871789770, 0.470142064105115
_A2, _B2 = 0.797426985353087, 0.101286507323456
_W0, _W1, _W2 = 0.225, 0.132394152788506, 0.125939180544827
_D7_BARY = np.array([[1 / 3, 1 / 3, 1 / 3],
                     [_A1, _B1, _B1], [_B1, _A1, _B1], [_B1, _B1, _A1],
                     [_A2, _B2, _B2], [_B2, _A2, _B2], [_B2, _B2, _A2]])
_D7_W = np.array([_W0, _W1, _W1, _W1, _W2, _W2, _W2])


def triangle_rule(level: int):
    """Composite rule on the reference triangle: the 7-point degree-5 rule on each of the 4^level
    midpoint-subdivided sub-triangles. Returns barycentric points (q, 3) and weights (q,) summing to 1."""
    tris = [np.eye(3)]                                   # sub-triangle vertices in barycentric coords
    for _ in range(int(level)):
        new = []
        for T in tris:
            a, b, c = T
            ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
            new += [np.array([a, ab, ca]), np.array([ab, b, bc]), np.array([ca, bc, c]),
                    np.array([bc, ca, ab])]
        tris = new
    pts = np.concatenate([_D7_BARY @ T for T in tris])
    w = np.tile(_D7_W, len(tris)) / len(tris)
    return pts, w


def panel_geometry(mesh):
    """Per-cell arrays of a SurfaceMesh: centroid (m,3), area (m,), unit normal (m,3), diameter
    (m,) and the two triangles' vertices (m,2,3,3) and area vectors (m,2,3) (all but the diameter
    and the vertices are the mesh's own)."""
    v = mesh.points[mesh.cells]                          # (m, 4, 3)
    tri = np.stack([v[:, [0, 1, 2]], v[:, [0, 2, 3]]], axis=1)   # (m, 2, 3, 3)
    diam = np.max(np.linalg.norm(v[:, :, None, :] - v[:, None, :, :], axis=-1), axis=(1, 2))
    return {"x": mesh.cell_centroids(), "A": mesh.cell_areas(), "n": mesh.cell_normals(),
            "diam": diam, "tri": tri, "area_vec": mesh.triangle_area_vectors(), "vertices": v}


def _source_points(geom, idx, level):
    """Quadrature points (k, q, 3), scalar weights (k, q) and area-vector weights (k, q, 3) of cells idx."""
    bary, w = triangle_rule(level)
    tri = geom["tri"][idx]                               # (k, 2, 3, 3)
    av = geom["area_vec"][idx]                           # (k, 2, 3)
    pts = np.einsum("qa,ktad->ktqd", bary, tri)          # (k, 2, q, 3)
    area = np.linalg.norm(av, axis=-1)                   # (k, 2)
    ws = w[None, None, :] * area[:, :, None]             # (k, 2, q)
    wv = w[None, None, :, None] * av[:, :, None, :]      # (k, 2, q, 3)
    k = len(idx)
    return pts.reshape(k, -1, 3), ws.reshape(k, -1), wv.reshape(k, -1, 3)


def polygon_inverse_r_integral(vertices, point, normal):
    """Exact int_P dA/|point - y| over flat polygons P (vertices (m, k, 3), counter-clockwise about
    ``normal`` (m, 3)), for ``point`` (m, 3) lying inside the polygon's plane-projection.

    The vertices are projected on the plane through ``point`` normal to ``normal``. Each edge e with
    unit direction t, in-plane outward normal nu = t x n, signed distance h = (a - P).nu > 0 and
    abscissae s_a, s_b = (a - P).t, (b - P).t contributes h [asinh(s_b/h) - asinh(s_a/h)]
    (the integral of h sec(phi) dphi over the sub-triangle (P, a, b)). Zero-length edges contribute 0."""
    V = vertices - point[:, None, :]
    V = V - np.einsum("mkd,md->mk", V, normal)[:, :, None] * normal[:, None, :]
    a, b = V, np.roll(V, -1, axis=1)
    e = b - a
    le = np.linalg.norm(e, axis=-1)
    ok = le > 1e-14 * np.max(le, axis=1, keepdims=True)
    t = e / np.where(ok, le, 1.0)[..., None]
    nu = np.cross(t, normal[:, None, :])
    h = np.einsum("mkd,mkd->mk", a, nu)
    sa = np.einsum("mkd,mkd->mk", a, t)
    sb = np.einsum("mkd,mkd->mk", b, t)
    hs = np.where(ok & (np.abs(h) > 0), h, 1.0)
    val = h * (np.arcsinh(sb / hs) - np.arcsinh(sa / hs))
    return np.sum(np.where(ok & (np.abs(h) > 0), val, 0.0), axis=1)


def _kernels(x, y, ws, wv):
    """G and H contributions of quadrature points y (..., q, 3) seen from x (..., 3)."""
    d = x[..., None, :] - y                              # x - y
    r2 = np.einsum("...d,...d->...", d, d)
    inv_r = 1.0 / np.sqrt(r2)
    g = np.sum(ws * inv_r, axis=-1)
    h = -np.sum(np.einsum("...d,...d->...", wv, d) * inv_r**3, axis=-1)
    return g, h


def assemble_GH(mesh, *, eta_far=4.0, eta_near=1.0, near_level=2, block_rows=None, geom=None):
    """Dense G (N, N) [m] and H (N, N) [-] of the module docstring, float64.

    eta_far, eta_near: distance thresholds in source-panel diameters (see module docstring).
    Memory: the two N x N matrices (16 N^2 bytes) plus row-block temporaries (~6 * 8 * block_rows * N)."""
    if not (eta_far >= eta_near >= 0):
        raise ValueError(f"eta_far, eta_near: expected eta_far >= eta_near >= 0, got {eta_far}, {eta_near}")
    geom = panel_geometry(mesh) if geom is None else geom
    x, A, nrm = geom["x"], geom["A"], geom["n"]
    N = x.shape[0]
    av = geom["area_vec"].sum(axis=1)                    # cell area vectors (N, 3)
    G = np.empty((N, N))
    H = np.empty((N, N))
    br = int(block_rows) if block_rows else max(1, min(N, 2_000_000 // max(N, 1)))
    for i0 in range(0, N, br):                           # far field: 1 point, row blocks
        i1 = min(N, i0 + br)
        d = x[i0:i1, None, :] - x[None, :, :]
        r2 = np.einsum("ijd,ijd->ij", d, d)
        idx = np.arange(i0, i1)
        r2[idx - i0, idx] = 1.0
        inv_r = 1.0 / np.sqrt(r2)
        G[i0:i1] = A[None, :] * inv_r
        H[i0:i1] = -np.einsum("jd,ijd->ij", av, d) * inv_r**3
    # near field: refined quadrature on the source panel for pairs with r < eta_far * d_j
    ii, jj, g, h = near_field(geom, eta_far=eta_far, eta_near=eta_near, near_level=near_level)
    G[ii, jj] = g
    H[ii, jj] = h
    diag = np.arange(N)
    G[diag, diag] = polygon_inverse_r_integral(geom["vertices"], x, nrm)
    H[diag, diag] = 2.0 * np.pi
    return G, H


def near_field(geom, *, eta_far=4.0, eta_near=1.0, near_level=2):
    """The off-diagonal pairs (i, j) with r_ij < eta_far * d_j and their G_ij [m], H_ij [-] by the
    refined source-panel quadrature of the module docstring (7 points per triangle, or on 4^near_level
    sub-triangles below eta_near * d_j). Returns int arrays ii, jj and float arrays g, h (same length);
    pairs farther out take the 1-point rule (``assemble_GH``; ``fast.py`` by the FMM)."""
    x, diam = geom["x"], geom["diam"]
    tree = cKDTree(x)
    pairs = tree.query_pairs(eta_far * float(diam.max()), output_type="ndarray")
    out = ([], [], [], [])
    if pairs.size:
        pi = np.concatenate([pairs[:, 0], pairs[:, 1]])
        pj = np.concatenate([pairs[:, 1], pairs[:, 0]])
        r = np.linalg.norm(x[pi] - x[pj], axis=1)
        for level, sel in ((0, (r < eta_far * diam[pj]) & (r >= eta_near * diam[pj])),
                           (near_level, r < eta_near * diam[pj])):
            ii, jj = pi[sel], pj[sel]
            chunk = max(1, 400_000 // (len(triangle_rule(level)[1]) * 2))
            for k0 in range(0, ii.size, chunk):
                a, b = ii[k0:k0 + chunk], jj[k0:k0 + chunk]
                pts, ws, wv = _source_points(geom, b, level)
                g, h = _kernels(x[a], pts, ws, wv)
                for lst, val in zip(out, (a, b, g, h)):
                    lst.append(val)
    if not out[0]:
        return np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros(0), np.zeros(0)
    return tuple(np.concatenate(lst) for lst in out)


class BEMResult:
    """Added-mass operator of a closed wet surface.

    Attributes: ``A`` (N,) panel areas [m2]; ``S`` (N, N) = 1/2 (A L + (A L)^T) [m3] (so M_f = rho S);
    ``lam`` (N,) eigenvalues of the A-weighted symmetric L_s = A^-1 S [m], ascending, all > 0;
    ``Phi`` (N, N) A-orthonormal eigenvectors: S Phi = A Phi diag(lam), Phi^T A Phi = I, so that
    L_s = Phi diag(lam) Phi^T A and L_s^-1 = Phi diag(1/lam) Phi^T A; ``h_rowsum`` (N,) sum_j H_ij.
    """

    def __init__(self, A, S, lam, Phi, h_rowsum):
        self.A, self.S, self.lam, self.Phi, self.h_rowsum = A, S, lam, Phi, h_rowsum

    @property
    def nbytes(self):
        return self.A.nbytes + self.S.nbytes + self.lam.nbytes + self.Phi.nbytes + self.h_rowsum.nbytes


class OperatorTooLarge(ValueError):
    """The dense operator of a mesh would not fit in the memory this machine has available."""


def dense_peak_bytes(n: int) -> int:
    """Peak memory of ``added_mass_operator`` for n panels, bytes: ~32 n^2 (its docstring)."""
    return 32 * int(n) ** 2


def check_dense_fits(mesh, available=None):
    """Raise OperatorTooLarge, before anything is allocated, when the dense operator of ``mesh`` needs
    more than ``available`` bytes (default: what the OS reports available, psutil; no check without
    psutil). A failure, never a switch to another operator: results do not depend on the machine."""
    if available is None:
        try:
            import psutil
        except ImportError:
            return
        available = psutil.virtual_memory().available
    need = dense_peak_bytes(mesh.n_cells)
    if need > available:
        raise OperatorTooLarge(
            f"mesh {mesh.name!r}: the dense boundary-element operator of {mesh.n_cells} panels needs about "
            f"{need / 1e9:.3g} GB at its peak (32 N^2 bytes), more than the {available / 1e9:.3g} GB "
            "this machine has available")


def added_mass_operator(mesh, *, check=True, **quad):
    """Assemble G, H; L = H^-1 G by one LU; S = 1/2 (A L + (A L)^T) (symmetrized, docs/bem.md §4);
    eigen-decomposition of S relative to A. Raises ValueError for a wrongly oriented surface
    (sum_j H_ij far from 4 pi, non-positive eigenvalues of L, or non-positive rigid-body added masses).

    Memory (8-byte doubles): 2 N^2 during assembly and the LU solve (G, H; the LU and L overwrite them),
    about 4 N^2 at the peak in the eigen-decomposition (S, its scaled copy, eigenvectors and LAPACK
    'evr' working copy; measured 2.02 N^2 traced inside eigh), so peak ~ 32 N^2 bytes
    (N = 10,000: 3.2 GB); kept afterwards: S and Phi, 16 N^2 bytes. Raises OperatorTooLarge first
    when that peak exceeds the memory available (``check_dense_fits``)."""
    check_dense_fits(mesh)
    geom = panel_geometry(mesh)
    G, H = assemble_GH(mesh, geom=geom, **quad)
    h_rowsum = H.sum(axis=1)
    if check:
        check_row_sums(mesh, h_rowsum)
    lu = sla.lu_factor(H, overwrite_a=True, check_finite=False)
    del H
    L = sla.lu_solve(lu, G, overwrite_b=True, check_finite=False)    # L = H^-1 G  (in G's memory)
    del lu, G
    A = geom["A"]
    L *= A[:, None]                                                  # A L
    S = L
    _symmetrize_inplace(S)
    w = 1.0 / np.sqrt(A)
    St = S * w[:, None] * w[None, :]                                 # A^-1/2 S A^-1/2, symmetric
    lam, V = sla.eigh(St, overwrite_a=True, check_finite=False, driver="evr")
    del St
    Phi = V * w[:, None]                                             # A-orthonormal eigenvectors
    res = BEMResult(A, S, lam, Phi, h_rowsum)
    if check:
        check_eigenvalues(mesh, lam)
        nrm = geom["n"]
        m_rigid = np.einsum("id,ij,jd->d", nrm, S, nrm)
        if not np.all(m_rigid > 0):
            raise ValueError(f"mesh {mesh.name!r}: rigid-body added masses/rho {m_rigid} m^3 not positive: "
                             f"normals must point into the fluid")
    return res


def rigid_modes(xc, nc, area):
    """Normal wall velocities (N, 6) of the six unit rigid-body motions, and their origin (3,):
    translations e_k (column k: n_k) and rotations about the wet surface's area centroid
    x_o = sum(A xc)/sum(A) (column 3+k: ((xc - x_o) x n)_k), global axes (docs/bem.md §7)."""
    xo = np.asarray(area, float) @ np.asarray(xc, float) / float(np.sum(area))
    nc = np.asarray(nc, float)
    return np.hstack([nc, np.cross(np.asarray(xc, float) - xo, nc)]), xo


def rigid_added_mass(op, xc, nc, area, rho):
    """The 6 x 6 rigid-body added mass of the wet surface, M = rho N^T S N (docs/bem.md §7):
    N = :func:`rigid_modes` (translations in m, rotations in rad about the area centroid),
    S = A Phi Lam Phi^T A (m3) from the A-orthonormal eigenpairs of ``op`` (a :class:`BEMResult`,
    exact; or fast.py's reduced operator: the kept modes' part). Blocks [[tt, tr], [tr^T, rr]] in
    kg, kg m, kg m2; symmetric positive semi-definite. Returns (M (6, 6), origin (3,))."""
    N, xo = rigid_modes(xc, nc, area)
    B = op.Phi.T @ (np.asarray(area, float)[:, None] * N)             # (K, 6) modal coordinates
    M = rho * (B.T @ (op.lam[:, None] * B))
    return 0.5 * (M + M.T), xo


def check_row_sums(mesh, h_rowsum):
    """Raise ValueError unless every sum_j H_ij is within 25 % of 4 pi (closed surface, normals into the
    fluid; a reversed orientation gives about 0)."""
    dev = np.abs(h_rowsum - 4 * np.pi).max() / (4 * np.pi)
    if not dev < 0.25:
        raise ValueError(
            f"mesh {mesh.name!r}: closed-surface identity sum_j H_ij = 4 pi violated (max relative "
            f"deviation {dev:.3g}; mean row sum {h_rowsum.mean():.4g}): normals must point out of the "
            f"body into the fluid (reversed orientation gives about 0) and the surface must be closed")


def check_eigenvalues(mesh, lam):
    """Raise ValueError unless the smallest of the eigenvalues ``lam`` (ascending, m) is positive."""
    if not lam[0] > 0:
        raise ValueError(
            f"mesh {mesh.name!r}: the added-mass operator has non-positive eigenvalues (min {lam[0]:.3g} m): "
            f"normals must point into the fluid (out of the body); check the orientation")


def _symmetrize_inplace(S, block=512):
    """S <- 1/2 (S + S^T) in place, by blocks (no N x N temporary)."""
    N = S.shape[0]
    for i0 in range(0, N, block):
        i1 = min(N, i0 + block)
        for j0 in range(i0, N, block):
            j1 = min(N, j0 + block)
            t = 0.5 * (S[i0:i1, j0:j1] + S[j0:j1, i0:i1].T)
            S[i0:i1, j0:j1] = t
            S[j0:j1, i0:i1] = t.T


_ARRAYS = ("A", "S", "lam", "Phi", "h_rowsum")


def operator_key(mesh, **quad) -> str:
    """Digest of everything the added-mass operator depends on: the mesh (points, cells), the
    quadrature options and this module's source (a changed assembly never reuses an old result)."""
    h = hashlib.sha256(Path(__file__).read_bytes())
    h.update(np.ascontiguousarray(mesh.points, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.cells, dtype=np.int64).tobytes())
    h.update(json.dumps(quad, sort_keys=True, default=str).encode())
    return h.hexdigest()[:32]


def cached_added_mass_operator(mesh, folder, *, max_bytes=1 << 30, keep=4, max_total=2 << 30,
                               **quad):
    """``added_mass_operator(mesh, **quad)`` through an on-disk cache: ``folder``/<key>.npz
    (uncompressed; 16 N^2 bytes, 63 MB at N = 1,984). Results larger than ``max_bytes`` are not
    stored; of the others the most recently used are kept, at most ``keep`` files and
    ``max_total`` bytes (the newest always). A missing, unreadable or mismatched file is
    recomputed; an unwritable folder only costs the recomputation next time."""
    n = mesh.n_cells
    return npz_cached(Path(folder) / f"bem-{operator_key(mesh, **quad)}.npz", _ARRAYS,
                      lambda arrs: (lambda r: r if r.lam.shape == (n,) and r.Phi.shape == (n, n) else None)(
                          BEMResult(*arrs)),
                      lambda: added_mass_operator(mesh, **quad),
                      max_bytes=max_bytes, keep=keep, max_total=max_total)


def npz_cached(path, names, load, compute, *, max_bytes=1 << 30, keep=4, max_total=2 << 30):
    """An operator through the on-disk cache file ``path`` (.npz of the attributes ``names``, no pickle).
    ``load(arrays)`` returns the result from the stored arrays or None when they do not fit; ``compute()``
    makes it. Results above ``max_bytes`` are not stored; of the files with path's prefix (up to the first
    '-') in its folder the most recently used are kept, at most ``keep`` and ``max_total`` bytes (the
    newest always). A missing, unreadable or mismatched file is recomputed; an unwritable folder only
    costs the recomputation next time."""
    path = Path(path)
    try:
        with np.load(path) as z:
            res = load([z[k] for k in names])
        if res is not None:
            os.utime(path)
            return res
    except Exception:    # missing, truncated, corrupted (zipfile, pickle-free npz): recompute
        pass
    res = compute()
    if res.nbytes <= max_bytes:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.{os.getpid()}.{time.time_ns()}.tmp")
            with open(tmp, "wb") as fh:
                np.savez(fh, **{k: getattr(res, k) for k in names})
            os.replace(tmp, path)
            prefix = path.name.split("-")[0]
            files = sorted(path.parent.glob(f"{prefix}-*.npz"), key=lambda q: q.stat().st_mtime, reverse=True)
            total = 0
            for i, q in enumerate(files):
                total += q.stat().st_size
                if i > 0 and (i >= keep or total > max_total):
                    q.unlink(missing_ok=True)
        except OSError:
            pass
    return res
