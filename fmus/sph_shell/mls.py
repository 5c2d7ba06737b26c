"""Moving-least-squares (MLS) shape functions of the shell in the local tangent plane of its
stress points (the meshless core: fmus/meshless).

Linear, shifted and scaled basis p(xi) = [1, xi1/R, xi2/R], cubic B-spline weight of the in-plane
distance |xi| / R (R the support radius, m), consistent (full) derivatives. Everything is
evaluated once, in the reference configuration (total Lagrangian), and returned as constant
scipy.sparse operators.
"""
import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..meshless import (accepted_pairs, ball_pairs, cubic_spline, enlarge_and_retry,
                        linear_shape_functions, tangent_coordinates, tangent_frames)


class MLSError(ValueError):
    """MLS set-up failed (too few or collinear neighbours); the message names the points."""


def mls_operators(particles, points, normals, radius, *, min_neighbours=6, max_cond=1e6,
                  grow=1.25, max_grow=8):
    """Constant MLS operators from particles to evaluation points.

    particles (n, 3) m; points (k, 3) m; normals (k, 3) unit normals of the evaluation points
    (the tangent plane where the MLS lives); radius (k,) support radius R, m (locally enlarged by
    `grow` where fewer than `min_neighbours` particles or cond(A) > max_cond, at most `max_grow`
    times). Returns dict: N, G1, G2 (k, n) CSR — value and derivatives d/dxi_alpha along the
    tangents e1, e2 (meshless.tangent_frames of the normals, also returned) — the final radius
    (k,), and the pair arrays (rows, cols, xi1, xi2 in m, Nv, G1v, G2v), sorted by (row, col).
    """
    X = np.asarray(particles, dtype=float)
    P = np.asarray(points, dtype=float)
    R = np.array(radius, dtype=float, copy=True).reshape(-1)
    if X.ndim != 2 or X.shape[1] != 3:
        raise MLSError(f"particles: expected shape (n, 3), got {X.shape}")
    if P.ndim != 2 or P.shape[1] != 3 or R.shape != (len(P),):
        raise MLSError("points (k, 3) and radius (k,) expected")
    if np.any(~(R > 0)):
        raise MLSError("radius: expected positive support radii")
    e1, e2 = tangent_frames(normals)
    tree = cKDTree(X)

    def fit(idx, r):
        rows, cols = ball_pairs(tree, P[idx], r)
        t = idx[rows]
        xi = tangent_coordinates(X[cols] - P[t], e1[t], e2[t])
        Rp = r[rows]
        rho = np.sqrt(xi[:, 0] ** 2 + xi[:, 1] ** 2)
        w, dwq = cubic_spline(rho / Rp)
        # d w / d xi_alpha at the evaluation point (xi = X_a - X_s, so d/dX_s = -d/dxi)
        safe = np.where(rho > 0.0, rho, 1.0)
        dw = np.where((rho > 0.0)[:, None], -dwq[:, None] * xi / (safe * Rp)[:, None], 0.0)
        sf = linear_shape_functions(rows, idx.size, xi / Rp[:, None], w, dw=dw, radius=Rp,
                                    max_cond=max_cond)
        ok = sf["ok"] & (sf["count"] >= min_neighbours)
        return ok, (rows, cols, sf["phi"], sf["dphi"][:, 0], sf["dphi"][:, 1], xi[:, 0], xi[:, 1])

    passes, R, level = enlarge_and_retry(fit, R, grow=grow, n_grow=max_grow)
    failed = np.flatnonzero(level < 0)
    if failed.size:
        raise MLSError(f"MLS: {failed.size} evaluation points (e.g. index {failed[0]}) have too "
                       f"few non-collinear neighbours even after enlarging the support")
    rows, cols, N, G1, G2, xi1, xi2 = accepted_pairs(passes)
    order = np.lexsort((cols, rows))
    rows, cols, N, G1, G2, xi1, xi2 = (a[order] for a in (rows, cols, N, G1, G2, xi1, xi2))
    shape = (len(P), len(X))
    mk = lambda v: sp.csr_matrix((v, (rows, cols)), shape=shape)
    return dict(N=mk(N), G1=mk(G1), G2=mk(G2), e1=e1, e2=e2, radius=R,
                rows=rows, cols=cols, xi1=xi1, xi2=xi2, Nv=N, G1v=G1, G2v=G2)
