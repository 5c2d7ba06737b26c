"""numpy/scipy form of the shell's time-loop kernels (``kernels.py``), used where numba is not
installed: the same functions, arguments, array layouts and arithmetic, vectorized over the
stress points and particles instead of compiled loops (CSR products through scipy, which sums
a row in index order as the kernels do; per-point sums in the kernels' order).  The J2 section
is not here: without numba ``SPHShell`` uses ``ShellSection.resultants`` (material.py), whose
arithmetic the numba J2 kernel reproduces.  See ``kernels.py`` for the meaning of every
argument; frames, units and signs are the same.
"""
import sys

import numpy as np
import scipy.sparse as sp

#: which implementation this is (shell.py logs it; "numba" in kernels.py)
BACKEND = "numpy"
PARALLEL_MIN_PARTICLES = 0


def kernels_for(n_particles):
    """This module (one form of each kernel, whatever the size: numpy's own BLAS threading
    applies)."""
    return sys.modules[__name__]


def _apply(op, a):
    """CSR triple op (rows = len(indptr) - 1, columns = len(a)) times a (m, k)."""
    indptr, indices, data = op
    return sp.csr_matrix((data, indices, indptr), shape=(len(indptr) - 1, a.shape[0])) @ a


def _dot(a, b):
    """Row-wise a·b of (n, 3) arrays, summed x + y + z (the kernels' order)."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _mat3(A, a0, a1, a2):
    """A (n, 3, 3) times the vectors (a0, a1, a2) (n,) each: the three components."""
    return tuple(A[:, r, 0] * a0 + A[:, r, 1] * a1 + A[:, r, 2] * a2 for r in range(3))


def _operator(stencil, k, columns):
    """Operator k (0: G1, 1: G2, 2: N) of a kernels' stencil (indptr, cols, C) as CSR with
    ``columns`` columns (the stencil's explicit zeros kept: the kernels' summation order)."""
    indptr, cols, C = stencil
    return sp.csr_matrix((C[:, k], cols, indptr), shape=(len(indptr) - 1, columns))


def stress_points(st, xd, ref, E, moduli, R, w, wq, F, Fs):
    """kernels.stress_points: strains minus ref into E (unless empty), conjugate forces F, Fs
    (unless empty) from the weighted resultants R or the elastic moduli; False if a strain is
    not finite (checked only when F is empty, as the kernel does)."""
    n, ns = xd.shape[0], ref.shape[0]
    g1, g2 = _operator(st, 0, n) @ xd, _operator(st, 1, n) @ xd
    gx1, dd1, gx2, dd2 = g1[:, :3], g1[:, 3:], g2[:, :3], g2[:, 3:]
    ds = _operator(st, 2, n) @ xd[:, 3:]
    e = np.column_stack([0.5 * _dot(gx1, gx1), 0.5 * _dot(gx2, gx2), _dot(gx1, gx2),
                         _dot(gx1, dd1), _dot(gx2, dd2), _dot(gx1, dd2) + _dot(gx2, dd1),
                         _dot(gx1, ds), _dot(gx2, ds)]) - ref
    if E.shape[0] > 0:
        E[...] = e
    if F.shape[0] == 0:
        return bool(np.all(np.isfinite(e)))
    if R.shape[0] > 0:
        N11, N22, N12, M11, M22, M12 = (R[:, k] * w for k in range(6))
        Q1, Q2 = R[:, 6] * wq, R[:, 7] * wq
    else:
        AD, S, row, reg = moduli
        N = _mat3(AD[row, 0], *e[:, :3].T)
        M = _mat3(AD[row, 1], *e[:, 3:6].T)
        if AD.shape[1] == 3:                 # membrane-bending coupling B of eccentric bars
            B = AD[row, 2]
            N = tuple(a + b for a, b in zip(N, _mat3(B, *e[:, 3:6].T)))
            M = tuple(a + b for a, b in zip(M, _mat3(B, *e[:, :3].T)))
        N11, N22, N12 = (x * w for x in N)
        M11, M22, M12 = (x * w for x in M)
        Sp = S[reg]
        Q1 = (Sp[:, 0, 0] * e[:, 6] + Sp[:, 0, 1] * e[:, 7]) * wq
        Q2 = (Sp[:, 1, 0] * e[:, 6] + Sp[:, 1, 1] * e[:, 7]) * wq
    c = lambda a: a[:, None]
    F[:ns, :3] = c(N11) * gx1 + c(N12) * gx2 + c(M11) * dd1 + c(M12) * dd2 + c(Q1) * ds
    F[:ns, 3:] = c(M11) * gx1 + c(M12) * gx2
    F[ns:, :3] = c(N12) * gx1 + c(N22) * gx2 + c(M12) * dd1 + c(M22) * dd2 + c(Q2) * ds
    F[ns:, 3:] = c(M12) * gx1 + c(M22) * gx2
    Fs[...] = c(Q1) * gx1 + c(Q2) * gx2
    return True


def particle_forces(stt, F, Fs, d, fh, gh, f, m):
    """kernels.particle_forces: f = [G1; G2]ᵀ F[:, :3] (+ fh), m = d × ([G1; G2]ᵀ F[:, 3:] +
    Nᵀ Fs (+ gh)), by the transposed stencil stt (the G1 terms summed before the G2 terms)."""
    indptr, rows, C = stt
    ns, r = Fs.shape[0], np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
    # [G1; G2]ᵀ with each row's G1 entries before its G2 entries (COO to CSR keeps a row's order)
    GT = sp.csr_matrix((np.concatenate([C[:, 0], C[:, 1]]), (np.concatenate([r, r]),
                        np.concatenate([rows, rows + ns]))), shape=(len(indptr) - 1, 2 * ns))
    a = GT @ F
    g = a[:, 3:] + _operator(stt, 2, ns) @ Fs
    f[...] = a[:, :3]
    if fh.shape[0] > 0:
        f += fh
        g += gh
    m[:, 0] = d[:, 1] * g[:, 2] - d[:, 2] * g[:, 1]
    m[:, 1] = d[:, 2] * g[:, 0] - d[:, 0] * g[:, 2]
    m[:, 2] = d[:, 0] * g[:, 1] - d[:, 1] * g[:, 0]


def follower_forces(x, cells, scatter, p, an, f):
    """kernels.follower_forces: an = 1/2 (x2 - x0) × (x3 - x1) per cell, f = -p (scatter an)."""
    a = x[cells[:, 2]] - x[cells[:, 0]]
    b = x[cells[:, 3]] - x[cells[:, 1]]
    an[:, 0] = 0.5 * (a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1])
    an[:, 1] = 0.5 * (a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2])
    an[:, 2] = 0.5 * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    f[...] = -p[:, None] * _apply(scatter, an)


def constrain(v, w, d, slot, Pv, Pw):
    """kernels.constrain: in place, w ⟂ d, then v, w projected on the supports."""
    w -= _dot(w, d)[:, None] * d
    i = np.flatnonzero(slot >= 0)
    if len(i):
        k = slot[i]
        v[i] = np.column_stack(_mat3(Pv[k], v[i, 0], v[i, 1], v[i, 2]))
        w[i] = np.column_stack(_mat3(Pw[k], w[i, 0], w[i, 1], w[i, 2]))


def _accelerations(f_ext, f_int, m_ext, m_int, mass, inertia, d):
    a = (f_ext - f_int) / mass[:, None]
    b = (m_ext - m_int) / inertia[:, None]
    return a, b - _dot(b, d)[:, None] * d


def _quaternion_step(q, t):
    """Normalized exp(θ/2) ⊗ q for the rotation vectors θ = t (n, 3) rad."""
    tx, ty, tz = t[:, 0], t[:, 1], t[:, 2]
    th = np.sqrt(tx * tx + ty * ty + tz * tz)
    half = 0.5 * th
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(th < 1e-4, 0.5 - th ** 2 / 48.0, np.sin(half) / th)
    pw, px, py, pz = np.cos(half), s * tx, s * ty, s * tz
    qw, qx, qy, qz = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    w = pw * qw - (px * qx + py * qy + pz * qz)
    x = pw * qx + qw * px + (py * qz - pz * qy)
    y = pw * qy + qw * py + (pz * qx - px * qz)
    z = pw * qz + qw * pz + (px * qy - py * qx)
    nrm = np.sqrt(w * w + x * x + y * y + z * z)
    return np.column_stack([w / nrm, x / nrm, y / nrm, z / nrm])


def _rotate(q, a):
    """Vectors a (n, 3) rotated by the unit quaternions q (n, 4)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    c0 = 2.0 * (y * a[:, 2] - z * a[:, 1])
    c1 = 2.0 * (z * a[:, 0] - x * a[:, 2])
    c2 = 2.0 * (x * a[:, 1] - y * a[:, 0])
    return np.column_stack([a[:, 0] + w * c0 + (y * c2 - z * c1), a[:, 1] + w * c1 + (z * c0 - x * c2),
                            a[:, 2] + w * c2 + (x * c1 - y * c0)])


def predict(h, c, v, omega, f_ext, f_int, m_ext, m_int, mass, inertia, x, q, d, D, slot, Pv, Pw,
            vh, wh, x1, q1, d1):
    """kernels.predict: half-step velocities vh, wh (constrained on d), x1, q1, d1 = q1 D."""
    hh = 0.5 * h
    a, alpha = _accelerations(f_ext, f_int, m_ext, m_int, mass, inertia, d)
    if c > 0.0:
        vh[...] = v * (1.0 - c * hh) + hh * a
        wh[...] = omega * (1.0 - c * hh) + hh * alpha
    else:
        vh[...] = hh * a + v
        wh[...] = hh * alpha + omega
    constrain(vh, wh, d, slot, Pv, Pw)
    x1[...] = x + h * vh
    q1[...] = _quaternion_step(q, h * wh)
    d1[...] = _rotate(q1, D)


def correct(h, c, vh, wh, f_ext, f_int, m_ext, m_int, mass, inertia, d, slot, Pv, Pw,
            f_ext0, f_int0, m_int0, v, w):
    """kernels.correct: velocities v, w at the step's end; returns the work increments
    (internal, external, damping sum) J."""
    hh = 0.5 * h
    a, alpha = _accelerations(f_ext, f_int, m_ext, m_int, mass, inertia, d)
    v[...] = hh * a + vh
    w[...] = hh * alpha + wh
    if c > 0.0:
        v /= 1.0 + c * hh
        w /= 1.0 + c * hh
    dx, th = h * vh, h * wh
    pi = (f_int0 + f_int) * dx + (m_int0 + m_int) * th
    pe = 0.5 * (f_ext0 + f_ext) * dx + m_ext * th
    pd = mass[:, None] * vh ** 2 + inertia[:, None] * wh ** 2
    constrain(v, w, d, slot, Pv, Pw)
    rows = lambda t: t[:, 0] + t[:, 1] + t[:, 2]
    return float(np.sum(0.5 * rows(pi))), float(np.sum(rows(pe))), float(np.sum(rows(pd)))
