"""Linear MLS shape functions on pair arrays, their first derivatives, and the retry policy.

Pairs (j, t) of a source j and a target t are given as flat arrays: ``rows`` (target index
0..m-1, non-decreasing or not), the scaled tangent-plane offsets xi_j = (x_j - x_t).t_alpha / r
(dimensionless, t_alpha from frames.tangent_frames), the weights w_j and, for derivatives, the
weight derivatives with respect to the target position. With the linear basis
p_j = [1, xi_j1, xi_j2] and the moment matrix A = sum_j w_j p_j p_j^T of each target,

    phi_j = p(0)^T A^-1 p_j w_j                                  (p(0) = e_1: shifted basis),
    phi_j,alpha = (e_{alpha+1}^T A^-1 p_j / r - p(0)^T A^-1 A_,alpha A^-1 p_j) w_j
                  + p(0)^T A^-1 p_j w_j,alpha,   A_,alpha = sum_j w_j,alpha p_j p_j^T

(the full, "consistent" derivative, including (A^-1)_,alpha = -A^-1 A_,alpha A^-1). The shape
functions reproduce every field linear in the target's tangent plane: sum phi = 1,
sum phi xi = 0, sum phi_,alpha = 0, sum phi_,alpha xi_beta r = delta_alpha beta.
"""
import numpy as np

#: the symmetric 3 x 3 entries assembled (the others are copies)
_UPPER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def moment_matrices(rows, m, p, w):
    """Moment matrices sum_j w_j p_j p_j^T per target: (m, 3, 3) for weights w (k,), or
    (c, m, 3, 3) for c weight columns w (k, c) at once. rows (k,) target of each pair, p (k, 3)
    basis values."""
    W = np.asarray(w, dtype=float)
    cols = W[:, None] if W.ndim == 1 else W
    pT = np.ascontiguousarray(np.asarray(p, dtype=float).T)      # (3, k): contiguous rows
    A = np.empty((cols.shape[1], m, 3, 3))
    for c in range(cols.shape[1]):
        wp = pT * cols[:, c]                                     # w_j p_j, (3, k)
        for a, b in _UPPER:
            A[c, :, a, b] = A[c, :, b, a] = np.bincount(rows, weights=wp[a] * pT[b], minlength=m)
    return A[0] if W.ndim == 1 else A


def linear_shape_functions(rows, m, xi, w, *, dw=None, radius=None, max_cond=np.inf):
    """Linear MLS shape functions of pairs (module docstring) for m targets.

    rows (k,) target of each pair; xi (k, 2) scaled tangent offsets (x_j - x_t).t_alpha / r;
    w (k,) weights >= 0; dw (k, 2) optional weight derivatives d w_j / d x_t.t_alpha (1/m) and
    radius (k,) the pair's support radius r (m), both needed for derivatives; max_cond: the
    largest condition number of the moment matrix (scale-free, lambda_max / lambda_min) accepted.
    Returns a dict: phi (k,); dphi (k, 2) 1/m (with dw); count (m,) pairs per target; cond (m,)
    (inf where singular); ok (m,) = count >= 3 and cond <= max_cond. phi and dphi are 0 on the
    pairs of targets that are not ok.
    """
    rows = np.asarray(rows)
    p = np.empty((len(rows), 3))
    p[:, 0] = 1.0
    p[:, 1:] = xi
    count = np.bincount(rows, minlength=m)
    An = moment_matrices(rows, m, p, w)
    scale = np.where(An[:, 0, 0] > 0.0, An[:, 0, 0], 1.0)
    An /= scale[:, None, None]                          # dimensionless, A_00 = 1
    ev = np.linalg.eigvalsh(An)
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(ev[:, 0] > 0.0, ev[:, 2] / ev[:, 0], np.inf)
    ok = (count >= 3) & (cond <= max_cond)
    out = {"count": count, "cond": cond, "ok": ok}
    good = np.flatnonzero(ok)
    if dw is None:
        c0 = np.zeros((m, 3))
        if good.size:
            rhs = np.zeros((good.size, 3, 1))
            rhs[:, 0, 0] = 1.0
            c0[good] = np.linalg.solve(An[good], rhs)[:, :, 0] / scale[good, None]
        out["phi"] = np.einsum("ij,ij->i", c0[rows], p) * w
        return out
    if radius is None:
        raise ValueError("linear_shape_functions: derivatives need the pair radii (radius=)")
    Ainv = np.zeros((m, 3, 3))
    if good.size:
        Ainv[good] = np.linalg.inv(An[good]) / scale[good, None, None]
    c0 = Ainv[:, 0, :]                                   # A^-1 p(0) (A symmetric)
    c0p = np.einsum("ij,ij->i", c0[rows], p)
    Ad = moment_matrices(rows, m, p, dw)                 # A_,alpha (2, m, 3, 3), 1/m
    dphi = np.empty((len(rows), 2))
    for al in range(2):
        b = np.einsum("kij,kjl,kl->ki", Ainv, Ad[al], c0)    # A^-1 A_,alpha A^-1 p(0)
        dphi[:, al] = ((np.einsum("ij,ij->i", Ainv[rows, al + 1, :], p) / radius
                        - np.einsum("ij,ij->i", b[rows], p)) * w + c0p * dw[:, al])
    out["phi"] = c0p * w
    out["dphi"] = dphi
    return out


def enlarge_and_retry(fit, radius, *, grow, n_grow):
    """Fit every target, then refit only the failing ones with their radius x ``grow``, at most
    ``n_grow`` times.

    fit(idx, r) -> (ok, data): idx (t,) target indices, r (t,) their radii (m); ok (t,) bool
    (the target's fit is accepted), data whatever the caller needs (see accepted_pairs).
    Returns (passes, radius, level): passes, one (idx, ok, data) per pass; radius (n,) the final
    radii (m); level (n,) the number of enlargements after which each target was accepted, -1
    where it never was (the last pass's data of those are in passes[-1]).
    """
    if not grow > 1.0:
        raise ValueError(f"grow: expected a factor > 1, got {grow!r}")
    radius = np.array(radius, dtype=float, copy=True).reshape(-1)
    level = np.full(radius.size, -1, dtype=np.intp)
    todo = np.arange(radius.size)
    passes = []
    for attempt in range(int(n_grow) + 1):
        ok, data = fit(todo, radius[todo])
        passes.append((todo, ok, data))
        level[todo[ok]] = attempt
        todo = todo[~ok]
        if todo.size == 0 or attempt == n_grow:
            break
        radius[todo] *= grow
    return passes, radius, level


def accepted_pairs(passes):
    """The accepted pairs of all passes of enlarge_and_retry whose data are
    (rows, cols, *values) pair arrays (rows local to the pass's idx): returns the concatenated
    (rows, cols, *values) with rows as global target indices."""
    parts = []
    for idx, ok, (rows, cols, *values) in passes:
        keep = ok[rows]
        parts.append([idx[rows[keep]], cols[keep]] + [v[keep] for v in values])
    return [np.concatenate(col) for col in zip(*parts)]
