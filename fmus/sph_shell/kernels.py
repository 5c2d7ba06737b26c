"""Numba kernels of the shell's time loop: stress-point strains and forces, the J2
section, the transposed scatter to the particles, the follower pressure forces and the particle
updates.

The MLS operators come as stencils: ``st = (indptr, cols, C)`` (CSR over the stress points, int32
columns ascending per row, C (nnz, 3) the coefficients [G1 (1/m), G2 (1/m), N] of each stress
point's particles, 0 where one operator lacks the entry) and its transpose ``stt = (indptr, rows,
C)`` per particle (stress points ascending).  Every product runs in parallel over its output rows
(no atomics) and sums in index order, as scipy's CSR product of each operator does.  Conjugate
forces of a stress point s are stored as F (2 ns, 6): row s = (F1, Fd1) conjugate to (gx1, dd1),
row ns + s = (F2, Fd2) conjugate to (gx2, dd2), and Fs (ns, 3) conjugate to the interpolated
director ds.  Strains E (ns, 8): membrane [e11, e22, 2e12], bending [k11, k22, 2k12] (1/m),
transverse shear [2e13, 2e23].  Arrays are read and written in the kernels' own loops: the
helpers they call per point take scalars only (a numba call with array arguments, repeated per
point, costs more than the point's arithmetic).  Compiled on first use and cached next to this
file (``__pycache__``, else numba's user cache), each in a parallel and a serial form
(``kernels_for``); threads: numba's default, one per core (NUMBA_NUM_THREADS to change).  Where numba is not installed, shell.py uses
``kernels_numpy.py`` instead (same functions).
"""
import math
import types

import numpy as np
from numba import njit, prange

#: which implementation this is (kernels_numpy.py is the one without numba)
BACKEND = "numba"

#: the kernels the shell calls release the GIL, so that another unit's Python (the fluid's, stepping
#: at the same time under ``[coupling] sequence = "parallel"``) runs meanwhile
_PAR = dict(cache=True, parallel=True, fastmath=False, nogil=True)
_SER = dict(cache=True, fastmath=False, nogil=True)

#: below this many particles a shell runs the serial compilation of the kernels (``kernels_for``):
#: a sub-step is then too short for the fork-join of the threads to pay reliably, above all on a
#: machine busy with other processes or when the threads alternate with the fluid's OpenBLAS
#: threads in a coupled run (both pools spin-wait while the other runs), and the serial form
#: compiles several times faster; ``tests/benchmarks/bench_shell.py`` and ``bench_cylinder.py``
#: measure it
PARALLEL_MIN_PARTICLES = 2000

_serial = {}


def _kernel(f):
    """A time-loop kernel, compiled on first use in two forms: in parallel over its ``prange`` loop
    (returned) and serially (a loop on the calling thread, without numba's parallel passes: its
    compilation takes a fraction of the time), kept for ``kernels_for``. The same arithmetic in the
    same order per point."""
    g = types.FunctionType(f.__code__, f.__globals__, f.__name__, f.__defaults__, f.__closure__)
    g.__qualname__ = f.__qualname__ + "_serial"        # its own entry in numba's cache
    g.__doc__ = f.__doc__
    _serial[f.__name__] = njit(**_SER)(g)
    return njit(**_PAR)(f)


def kernels_for(n_particles):
    """The kernels for a shell of ``n_particles``: the parallel ones (numba's threads, one per core
    by default) from PARALLEL_MIN_PARTICLES on, else their serial compilation; a namespace with the
    functions of this module's names."""
    if n_particles >= PARALLEL_MIN_PARTICLES:
        return _PARALLEL
    return _SERIAL


# ---------------------------------------------------------------------- scalar helpers
@njit(cache=True)
def _strains(a0, a1, a2, b0, b1, b2, c0, c1, c2, e0, e1, e2, n0, n1, n2):
    """The 8 strains (before the reference is subtracted) of tangents gx1 = a, gx2 = c, director
    derivatives dd1 = b, dd2 = e and interpolated director ds = n."""
    return (0.5 * (a0 * a0 + a1 * a1 + a2 * a2), 0.5 * (c0 * c0 + c1 * c1 + c2 * c2),
            a0 * c0 + a1 * c1 + a2 * c2, a0 * b0 + a1 * b1 + a2 * b2, c0 * e0 + c1 * e1 + c2 * e2,
            (a0 * e0 + a1 * e1 + a2 * e2) + (c0 * b0 + c1 * b1 + c2 * b2),
            a0 * n0 + a1 * n1 + a2 * n2, c0 * n0 + c1 * n1 + c2 * n2)


@njit(cache=True)
def _accelerations(fe0, fe1, fe2, fi0, fi1, fi2, me0, me1, me2, mi0, mi1, mi2, m, J, d0, d1, d2):
    """(a, alpha) of a particle, 6 scalars: a = (f_ext - f_int)/m m/s², alpha = (m_ext - m_int)/J
    rad/s² with its drilling part (along the director d) removed."""
    a0, a1, a2 = (fe0 - fi0) / m, (fe1 - fi1) / m, (fe2 - fi2) / m
    b0, b1, b2 = (me0 - mi0) / J, (me1 - mi1) / J, (me2 - mi2) / J
    bd = b0 * d0 + b1 * d1 + b2 * d2
    return a0, a1, a2, b0 - bd * d0, b1 - bd * d1, b2 - bd * d2


@njit(cache=True)
def _undrilled(w0, w1, w2, d0, d1, d2):
    """w with its drilling part (along the director d) removed."""
    wd = w0 * d0 + w1 * d1 + w2 * d2
    return w0 - wd * d0, w1 - wd * d1, w2 - wd * d2


@njit(cache=True)
def _quaternion_step(qw, qx, qy, qz, tx, ty, tz):
    """Normalized exp(θ/2) ⊗ q for the rotation vector θ = (tx, ty, tz) rad."""
    th = math.sqrt(tx * tx + ty * ty + tz * tz)
    half = 0.5 * th
    s = 0.5 - th**2 / 48.0 if th < 1e-4 else math.sin(half) / th
    pw, px, py, pz = math.cos(half), s * tx, s * ty, s * tz
    w = pw * qw - (px * qx + py * qy + pz * qz)
    x = pw * qx + qw * px + (py * qz - pz * qy)
    y = pw * qy + qw * py + (pz * qx - px * qz)
    z = pw * qz + qw * pz + (px * qy - py * qx)
    nrm = math.sqrt(w * w + x * x + y * y + z * z)
    return w / nrm, x / nrm, y / nrm, z / nrm


@njit(cache=True)
def _rotate(w, x, y, z, a0, a1, a2):
    """Vector a rotated by the unit quaternion (w, x, y, z)."""
    c0 = 2.0 * (y * a2 - z * a1)
    c1 = 2.0 * (z * a0 - x * a2)
    c2 = 2.0 * (x * a1 - y * a0)
    return (a0 + w * c0 + (y * c2 - z * c1), a1 + w * c1 + (z * c0 - x * c2),
            a2 + w * c2 + (x * c1 - y * c0))


# ---------------------------------------------------------------------- helpers with arrays
# (called once per stress point of a rarer branch, or per supported particle)
@njit("UniTuple(float64, 3)(float64[:, :, ::1], int64, float64, float64, float64)", cache=True)
def _mat3(A, k, a, b, c):
    """A[k] (3, 3) of a stack A (K, 3, 3) times (a, b, c)."""
    return (A[k, 0, 0] * a + A[k, 0, 1] * b + A[k, 0, 2] * c,
            A[k, 1, 0] * a + A[k, 1, 1] * b + A[k, 1, 2] * c,
            A[k, 2, 0] * a + A[k, 2, 1] * b + A[k, 2, 2] * c)


@njit("UniTuple(float64, 3)(float64[:, :, :, ::1], int64, int64, float64, float64, float64)",
      cache=True)
def _mat34(A, k, j, a, b, c):
    """A[k, j] (3, 3) of a table A (K, nb, 3, 3) times (a, b, c)."""
    return (A[k, j, 0, 0] * a + A[k, j, 0, 1] * b + A[k, j, 0, 2] * c,
            A[k, j, 1, 0] * a + A[k, j, 1, 1] * b + A[k, j, 1, 2] * c,
            A[k, j, 2, 0] * a + A[k, j, 2, 1] * b + A[k, j, 2, 2] * c)


@njit(cache=True)
def _elastic_resultants(AD, S, k, r, e0, e1, e2, e3, e4, e5, e6, e7):
    """Resultants (N11, N22, N12 N/m, M11, M22, M12 N, Q1, Q2 N/m) of the elastic section moduli
    AD[k] (nb, 3, 3) [A, D(, B)] and S[r] (2, 2) at the strains e: N = A ε (+ B κ), M = D κ
    (+ B ε), Q = S γ."""
    N11, N22, N12 = _mat34(AD, k, 0, e0, e1, e2)
    M11, M22, M12 = _mat34(AD, k, 1, e3, e4, e5)
    if AD.shape[1] == 3:                 # membrane-bending coupling B of eccentric bars
        b0, b1, b2 = _mat34(AD, k, 2, e3, e4, e5)
        c0, c1, c2 = _mat34(AD, k, 2, e0, e1, e2)
        N11, N22, N12, M11, M22, M12 = N11 + b0, N22 + b1, N12 + b2, M11 + c0, M22 + c1, M12 + c2
    return (N11, N22, N12, M11, M22, M12, S[r, 0, 0] * e6 + S[r, 0, 1] * e7,
            S[r, 1, 0] * e6 + S[r, 1, 1] * e7)


@njit(cache=True)
def _support_projection(Pv, Pw, k, v0, v1, v2, w0, w1, w2):
    """(v, w) projected by the support projectors Pv[k], Pw[k] (3, 3): 6 scalars."""
    v0, v1, v2 = _mat3(Pv, k, v0, v1, v2)
    w0, w1, w2 = _mat3(Pw, k, w0, w1, w2)
    return v0, v1, v2, w0, w1, w2


# ---------------------------------------------------------------------- stress-point kernels
@_kernel
def stress_points(st, xd, ref, E, moduli, R, w, wq, F, Fs):
    """Strains and conjugate forces of every stress point at xd = [x (m), d] (n, 6).

    Kinematics: the stencil st = (indptr, cols, C) applied to xd: [G1; G2] xd (tangents gx, director
    derivatives dd) and N d (ds).  Strains minus ref (ns, 8) into E (ns, 8), skipped if E is empty;
    forces F, Fs from the resultants R (ns, 8) [N (N/m), M (N), Q (N/m)] weighted by w (ns,) m² (wq
    for Q), or, if R is empty, from the elastic section moduli = (AD (K', nb, 3, 3) rows [A, D(, B)],
    S (K, 2, 2), row (ns,), reg (ns,)) (N/m, N·m, N; N/m): stress point s takes AD[row[s]] and
    S[reg[s]]; skipped if F is empty.  Where F is empty, returns False if a strain is not
    finite (True otherwise)."""
    indptr, cols, C = st
    ns, keep, forces, given = ref.shape[0], E.shape[0] > 0, F.shape[0] > 0, R.shape[0] > 0
    AD, S, row, reg = moduli
    bad = 0
    for s in prange(ns):
        a0 = a1 = a2 = b0 = b1 = b2 = c0 = c1 = c2 = e0 = e1 = e2 = n0 = n1 = n2 = 0.0
        for p in range(indptr[s], indptr[s + 1]):
            j, g1, g2, gn = cols[p], C[p, 0], C[p, 1], C[p, 2]
            x0, x1, x2, y0, y1, y2 = xd[j, 0], xd[j, 1], xd[j, 2], xd[j, 3], xd[j, 4], xd[j, 5]
            a0, a1, a2, b0, b1, b2 = a0 + g1 * x0, a1 + g1 * x1, a2 + g1 * x2, b0 + g1 * y0, b1 + g1 * y1, b2 + g1 * y2
            c0, c1, c2, e0, e1, e2 = c0 + g2 * x0, c1 + g2 * x1, c2 + g2 * x2, e0 + g2 * y0, e1 + g2 * y1, e2 + g2 * y2
            n0, n1, n2 = n0 + gn * y0, n1 + gn * y1, n2 + gn * y2
        k0, k1, k2, k3, k4, k5, k6, k7 = _strains(a0, a1, a2, b0, b1, b2, c0, c1, c2, e0, e1, e2, n0, n1, n2)
        k0, k1, k2, k3 = k0 - ref[s, 0], k1 - ref[s, 1], k2 - ref[s, 2], k3 - ref[s, 3]
        k4, k5, k6, k7 = k4 - ref[s, 4], k5 - ref[s, 5], k6 - ref[s, 6], k7 - ref[s, 7]
        if keep:
            E[s, 0], E[s, 1], E[s, 2], E[s, 3] = k0, k1, k2, k3
            E[s, 4], E[s, 5], E[s, 6], E[s, 7] = k4, k5, k6, k7
        if not forces:
            if not (math.isfinite(k0) and math.isfinite(k1) and math.isfinite(k2) and math.isfinite(k3)
                    and math.isfinite(k4) and math.isfinite(k5) and math.isfinite(k6)
                    and math.isfinite(k7)):
                bad += 1
            continue
        if given:
            N11, N22, N12, M11, M22, M12, Q1, Q2 = (R[s, 0], R[s, 1], R[s, 2], R[s, 3], R[s, 4],
                                                    R[s, 5], R[s, 6], R[s, 7])
        else:
            N11, N22, N12, M11, M22, M12, Q1, Q2 = _elastic_resultants(
                AD, S, np.int64(row[s]), np.int64(reg[s]), k0, k1, k2, k3, k4, k5, k6, k7)
        ws, wqs = w[s], wq[s]                # weighted resultants N (N), M (N·m), Q (N)
        N11, N22, N12, M11, M22, M12 = N11 * ws, N22 * ws, N12 * ws, M11 * ws, M22 * ws, M12 * ws
        Q1, Q2 = Q1 * wqs, Q2 * wqs
        t = ns + s
        F[s, 0] = N11 * a0 + N12 * c0 + M11 * b0 + M12 * e0 + Q1 * n0
        F[s, 1] = N11 * a1 + N12 * c1 + M11 * b1 + M12 * e1 + Q1 * n1
        F[s, 2] = N11 * a2 + N12 * c2 + M11 * b2 + M12 * e2 + Q1 * n2
        F[s, 3], F[s, 4], F[s, 5] = M11 * a0 + M12 * c0, M11 * a1 + M12 * c1, M11 * a2 + M12 * c2
        F[t, 0] = N12 * a0 + N22 * c0 + M12 * b0 + M22 * e0 + Q2 * n0
        F[t, 1] = N12 * a1 + N22 * c1 + M12 * b1 + M22 * e1 + Q2 * n1
        F[t, 2] = N12 * a2 + N22 * c2 + M12 * b2 + M22 * e2 + Q2 * n2
        F[t, 3], F[t, 4], F[t, 5] = M12 * a0 + M22 * c0, M12 * a1 + M22 * c1, M12 * a2 + M22 * c2
        Fs[s, 0], Fs[s, 1], Fs[s, 2] = Q1 * a0 + Q2 * c0, Q1 * a1 + Q2 * c1, Q1 * a2 + Q2 * c2
    return bad == 0


# ---------------------------------------------------------------------- particle kernels
@_kernel
def particle_forces(stt, F, Fs, d, fh, gh, f, m):
    """f = [G1; G2]ᵀ F[:, :3] (+ fh) N and m = d × ([G1; G2]ᵀ F[:, 3:] + Nᵀ Fs (+ gh)) N·m per
    particle, by the transposed stencil stt = (indptr, rows, C); fh, gh (n, 3) extra forces /
    director forces, or empty.  The G1 terms are summed before the G2 terms (the column order of
    [G1; G2]ᵀ)."""
    indptr, rows, C = stt
    ns, extra = Fs.shape[0], fh.shape[0] > 0
    for i in prange(f.shape[0]):
        a0 = a1 = a2 = a3 = a4 = a5 = b0 = b1 = b2 = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            s, g1, gn = rows[p], C[p, 0], C[p, 2]
            a0, a1, a2 = a0 + g1 * F[s, 0], a1 + g1 * F[s, 1], a2 + g1 * F[s, 2]
            a3, a4, a5 = a3 + g1 * F[s, 3], a4 + g1 * F[s, 4], a5 + g1 * F[s, 5]
            b0, b1, b2 = b0 + gn * Fs[s, 0], b1 + gn * Fs[s, 1], b2 + gn * Fs[s, 2]
        for p in range(indptr[i], indptr[i + 1]):
            s, g2 = ns + rows[p], C[p, 1]
            a0, a1, a2 = a0 + g2 * F[s, 0], a1 + g2 * F[s, 1], a2 + g2 * F[s, 2]
            a3, a4, a5 = a3 + g2 * F[s, 3], a4 + g2 * F[s, 4], a5 + g2 * F[s, 5]
        g0, g1, g2 = a3 + b0, a4 + b1, a5 + b2
        if extra:
            a0, a1, a2 = a0 + fh[i, 0], a1 + fh[i, 1], a2 + fh[i, 2]
            g0, g1, g2 = g0 + gh[i, 0], g1 + gh[i, 1], g2 + gh[i, 2]
        f[i, 0], f[i, 1], f[i, 2] = a0, a1, a2
        m[i, 0] = d[i, 1] * g2 - d[i, 2] * g1
        m[i, 1] = d[i, 2] * g0 - d[i, 0] * g2
        m[i, 2] = d[i, 0] * g1 - d[i, 1] * g0


@_kernel
def follower_forces(x, cells, scatter, p, an, f):
    """Follower pressure forces f (n, 3) N = -p_i (A n)_i at the current positions x (n, 3) m:
    (A n)_i = row i of ``scatter`` (CSR, n x m) applied to the cells' area vectors an (m, 3) m²,
    written into ``an``. A cell's area vector is 1/2 (x2 - x0) x (x3 - x1), which equals the sum
    of those of its triangles (0, 1, 2) and (0, 2, 3) for any quadrilateral, and that of the
    triangle when node 3 repeats node 2. p (n,) Pa, positive in compression."""
    for c in prange(cells.shape[0]):
        i0, i1, i2, i3 = cells[c, 0], cells[c, 1], cells[c, 2], cells[c, 3]
        ax, ay, az = x[i2, 0] - x[i0, 0], x[i2, 1] - x[i0, 1], x[i2, 2] - x[i0, 2]
        bx, by, bz = x[i3, 0] - x[i1, 0], x[i3, 1] - x[i1, 1], x[i3, 2] - x[i1, 2]
        an[c, 0] = 0.5 * (ay * bz - az * by)
        an[c, 1] = 0.5 * (az * bx - ax * bz)
        an[c, 2] = 0.5 * (ax * by - ay * bx)
    indptr, indices, data = scatter
    for i in prange(f.shape[0]):
        s0 = s1 = s2 = 0.0
        for q in range(indptr[i], indptr[i + 1]):
            j, c = indices[q], data[q]
            s0, s1, s2 = s0 + c * an[j, 0], s1 + c * an[j, 1], s2 + c * an[j, 2]
        f[i, 0] = -p[i] * s0
        f[i, 1] = -p[i] * s1
        f[i, 2] = -p[i] * s2


@njit(cache=True, nogil=True)
def constrain(v, w, d, slot, Pv, Pw):
    """In place: w ⟂ d, then v, w projected on the supports (slot (n,) index into Pv, Pw
    (k, 3, 3) or -1)."""
    for i in range(v.shape[0]):
        w[i, 0], w[i, 1], w[i, 2] = _undrilled(w[i, 0], w[i, 1], w[i, 2], d[i, 0], d[i, 1], d[i, 2])
        k = slot[i]
        if k >= 0:
            v[i, 0], v[i, 1], v[i, 2], w[i, 0], w[i, 1], w[i, 2] = _support_projection(
                Pv, Pw, np.int64(k), v[i, 0], v[i, 1], v[i, 2], w[i, 0], w[i, 1], w[i, 2])


@_kernel
def predict(h, c, v, omega, f_ext, f_int, m_ext, m_int, mass, inertia, x, q, d, D, slot, Pv, Pw,
            vh, wh, x1, q1, d1):
    """First half of a central-difference step of length h s with damping c 1/s: accelerations
    from the forces (N, N·m) at the current state, half-step velocities vh, wh (constrained on
    the current d), positions x1, quaternions q1, directors d1 = q1 D."""
    hh = 0.5 * h
    keep = 1.0 - c * hh
    for i in prange(v.shape[0]):
        a0, a1, a2, b0, b1, b2 = _accelerations(
            f_ext[i, 0], f_ext[i, 1], f_ext[i, 2], f_int[i, 0], f_int[i, 1], f_int[i, 2],
            m_ext[i, 0], m_ext[i, 1], m_ext[i, 2], m_int[i, 0], m_int[i, 1], m_int[i, 2],
            mass[i], inertia[i], d[i, 0], d[i, 1], d[i, 2])
        if c > 0.0:
            v0, v1, v2 = v[i, 0] * keep + hh * a0, v[i, 1] * keep + hh * a1, v[i, 2] * keep + hh * a2
            w0, w1, w2 = (omega[i, 0] * keep + hh * b0, omega[i, 1] * keep + hh * b1,
                          omega[i, 2] * keep + hh * b2)
        else:
            v0, v1, v2 = hh * a0 + v[i, 0], hh * a1 + v[i, 1], hh * a2 + v[i, 2]
            w0, w1, w2 = hh * b0 + omega[i, 0], hh * b1 + omega[i, 1], hh * b2 + omega[i, 2]
        w0, w1, w2 = _undrilled(w0, w1, w2, d[i, 0], d[i, 1], d[i, 2])
        if slot[i] >= 0:
            v0, v1, v2, w0, w1, w2 = _support_projection(Pv, Pw, np.int64(slot[i]), v0, v1, v2, w0, w1, w2)
        vh[i, 0], vh[i, 1], vh[i, 2], wh[i, 0], wh[i, 1], wh[i, 2] = v0, v1, v2, w0, w1, w2
        x1[i, 0], x1[i, 1], x1[i, 2] = x[i, 0] + h * v0, x[i, 1] + h * v1, x[i, 2] + h * v2
        qw, qx, qy, qz = _quaternion_step(q[i, 0], q[i, 1], q[i, 2], q[i, 3], h * w0, h * w1, h * w2)
        q1[i, 0], q1[i, 1], q1[i, 2], q1[i, 3] = qw, qx, qy, qz
        d1[i, 0], d1[i, 1], d1[i, 2] = _rotate(qw, qx, qy, qz, D[i, 0], D[i, 1], D[i, 2])


@_kernel
def correct(h, c, vh, wh, f_ext, f_int, m_ext, m_int, mass, inertia, d, slot, Pv, Pw,
            f_ext0, f_int0, m_int0, v, w):
    """Second half of the step: accelerations from the new forces, velocities v, w
    (damped, constrained on the new d).  Returns the work increments (J) of the step:
    internal and external (trapezoidal in the old f_ext0, f_int0, m_int0 and new forces,
    m_ext held) and the damping sum Σ (m vh² + J wh²) (times c h by the caller)."""
    hh = 0.5 * h
    wi = we = wd = 0.0
    for i in prange(v.shape[0]):
        acc = _accelerations(f_ext[i, 0], f_ext[i, 1], f_ext[i, 2], f_int[i, 0], f_int[i, 1],
                             f_int[i, 2], m_ext[i, 0], m_ext[i, 1], m_ext[i, 2], m_int[i, 0],
                             m_int[i, 1], m_int[i, 2], mass[i], inertia[i], d[i, 0], d[i, 1], d[i, 2])
        pi = pe = pd = 0.0
        for k in range(3):
            vk, wk = hh * acc[k] + vh[i, k], hh * acc[3 + k] + wh[i, k]
            if c > 0.0:
                vk, wk = vk / (1.0 + c * hh), wk / (1.0 + c * hh)
            v[i, k], w[i, k] = vk, wk
            dx, th = h * vh[i, k], h * wh[i, k]
            pi += (f_int0[i, k] + f_int[i, k]) * dx + (m_int0[i, k] + m_int[i, k]) * th
            pe += 0.5 * (f_ext0[i, k] + f_ext[i, k]) * dx + m_ext[i, k] * th
            pd += mass[i] * vh[i, k] ** 2 + inertia[i] * wh[i, k] ** 2
        w[i, 0], w[i, 1], w[i, 2] = _undrilled(w[i, 0], w[i, 1], w[i, 2], d[i, 0], d[i, 1], d[i, 2])
        if slot[i] >= 0:
            v[i, 0], v[i, 1], v[i, 2], w[i, 0], w[i, 1], w[i, 2] = _support_projection(
                Pv, Pw, np.int64(slot[i]), v[i, 0], v[i, 1], v[i, 2], w[i, 0], w[i, 1], w[i, 2])
        wi += 0.5 * pi
        we += pe
        wd += pd
    return wi, we, wd


# ---------------------------------------------------------------------- J2 section (material.py)
@njit(cache=True)
def _hardening(alpha, sy0, H, ta, ts, slopes, r, nt):
    """(σ_y(ᾱ), dσ_y/dᾱ) Pa: linear sy0 + H ᾱ, or if nt[r] > 0 the table row r (ta, ts)[r,
    :nt[r]] with its right-hand slopes (Material._hardening: np.interp's formula, ᾱ >= 0)."""
    n = nt[r]
    if n == 0:
        return sy0 + H * alpha, H
    k = 0
    while k + 1 < n and ta[r, k + 1] <= alpha:
        k += 1
    if k == n - 1:
        return ts[r, k], slopes[r, k]
    return slopes[r, k] * (alpha - ta[r, k]) + ts[r, k], slopes[r, k]


@njit(cache=True, error_model="numpy")
def _j2_point(s, E, reg, z, wl, eps_p0, alpha0, mat, consts, ta, ts, slopes, nt, R, eps_p,
              alpha, dissip):
    """Layers of stress point s of ``j2_resultants``; returns 1 if a return map did not
    converge (material.ShellSection._return_map, the same arithmetic per point)."""
    r = reg[s]
    Em, nu, G, sy_init, H = mat[r, 0], mat[r, 1], mat[r, 2], mat[r, 3], mat[r, 4]
    rtol, max_iter, sqrt23 = consts
    cc = Em / (1.0 - nu ** 2)
    c1, c2 = Em / (3.0 * (1.0 - nu)), 2.0 * G
    cmin = min(c1, c2)
    n0 = n1 = n2 = m0 = m1 = m2 = dw = 0.0
    failed = 0
    for l in range(z.shape[1]):
        zl = z[r, l]
        e0 = (E[s, 0] + zl * E[s, 3]) - eps_p0[s, l, 0]
        e1 = (E[s, 1] + zl * E[s, 4]) - eps_p0[s, l, 1]
        e2 = (E[s, 2] + zl * E[s, 5]) - eps_p0[s, l, 2]
        t0, t1, t2 = cc * (e0 + nu * e1), cc * (nu * e0 + e1), G * e2
        p0, p1, p2, al = eps_p0[s, l, 0], eps_p0[s, l, 1], eps_p0[s, l, 2], alpha0[s, l]
        a1 = (t0 + t1) ** 2 / 6.0
        a2 = 0.5 * (t1 - t0) ** 2 + 2.0 * t2 ** 2
        ftr2 = a1 + a2
        sy_n = _hardening(al, sy_init, H, ta, ts, slopes, r, nt)[0]
        s0, s1, s2, dW = t0, t1, t2, 0.0
        if 0.5 * ftr2 - sy_n ** 2 / 3.0 > rtol * sy_n ** 2 / 3.0:
            hi = (math.sqrt(ftr2) / (sqrt23 * sy_n) - 1.0) / cmin
            lo = g = dg = 0.0
            conv = False
            for _ in range(max_iter):
                d1, d2 = 1.0 + c1 * g, 1.0 + c2 * g
                q1, q2 = a1 / (d1 * d1), a2 / (d2 * d2)
                fb = math.sqrt(q1 + q2)
                dfb = -(c1 * q1 / d1 + c2 * q2 / d2) / fb
                sy, h = _hardening(al + sqrt23 * g * fb, sy_init, H, ta, ts, slopes, r, nt)
                phi = sqrt23 * sy / fb - 1.0
                done = abs(phi) <= rtol
                if phi < 0:
                    lo = g
                else:
                    hi = g
                dphi = sqrt23 * (h * sqrt23 * (fb + g * dfb) - sy * dfb / fb) / fb
                g_new = g - phi / dphi              # IEEE division (error_model numpy)
                if not math.isfinite(g_new) or g_new <= lo or g_new >= hi:
                    g_new = 0.5 * (lo + hi)
                if done or (hi - lo) <= 4e-16 * hi:
                    dg, conv = g, True
                    break
                g = g_new
            if not conv:
                failed = 1
            d1, d2 = 1.0 + c1 * dg, 1.0 + c2 * dg
            ssum, sdif = (t0 + t1) / d1, (t1 - t0) / d2
            s0, s1, s2 = 0.5 * (ssum - sdif), 0.5 * (ssum + sdif), t2 / d2
            f2 = a1 / d1 ** 2 + a2 / d2 ** 2
            p0 += dg * ((2.0 * s0 - s1) / 3.0)
            p1 += dg * ((2.0 * s1 - s0) / 3.0)
            p2 += dg * (2.0 * s2)
            al = al + sqrt23 * dg * math.sqrt(f2)
            dW = dg * f2
        eps_p[s, l, 0], eps_p[s, l, 1], eps_p[s, l, 2], alpha[s, l] = p0, p1, p2, al
        wll = wl[r, l]
        wz = wll * zl
        n0, n1, n2 = n0 + wll * s0, n1 + wll * s1, n2 + wll * s2
        m0, m1, m2 = m0 + wz * s0, m1 + wz * s1, m2 + wz * s2
        dw += dW * wll
    R[s, 0], R[s, 1], R[s, 2], R[s, 3], R[s, 4], R[s, 5] = n0, n1, n2, m0, m1, m2
    dissip[s] = dw
    return failed


@_kernel
def j2_resultants(E, reg, z, wl, eps_p0, alpha0, mat, consts, ta, ts, slopes, nt, S, bars, row,
                  R, eps_p, alpha, dissip):
    """Through-thickness J2 plane-stress section: strains E (ns, 8) -> resultants R (ns, 8)
    [N (N/m), M (N), Q = S γ (N/m)], new history eps_p (ns, L, 3), alpha (ns, L), plastic work
    dissip (ns,) J/m², from the history eps_p0, alpha0.  Stress point s takes the section row
    r = reg[s]: layer heights z[r] (L,) m with weights wl[r] (L,) m, mat[r] = (E, nu, G,
    sigma_y, H) (Pa, -, Pa, Pa, Pa), hardening table (ta, ts, slopes)[r, :nt[r]] (nt[r] = 0:
    linear), S[r] (2, 2); consts = (rtol, max_iter, sqrt(2/3)).  bars (K', 3, 3, 3) [A, D, B]
    of elastic smeared stiffeners, row (ns,) into it (bars empty: none) add N += A ε + B κ,
    M += B ε + D κ.  Returns the number of stress points whose return map did not converge."""
    failed = 0
    for s in prange(E.shape[0]):
        si = np.int64(s)
        failed += _j2_point(si, E, reg, z, wl, eps_p0, alpha0, mat, consts, ta, ts, slopes, nt,
                            R, eps_p, alpha, dissip)
        r = reg[si]
        R[si, 6] = S[r, 0, 0] * E[si, 6] + S[r, 0, 1] * E[si, 7]
        R[si, 7] = S[r, 1, 0] * E[si, 6] + S[r, 1, 1] * E[si, 7]
        if bars.shape[0] > 0:
            k = row[si]
            a0, a1, a2 = _mat34(bars, k, 0, E[si, 0], E[si, 1], E[si, 2])
            d0, d1, d2 = _mat34(bars, k, 1, E[si, 3], E[si, 4], E[si, 5])
            b0, b1, b2 = _mat34(bars, k, 2, E[si, 3], E[si, 4], E[si, 5])
            c0, c1, c2 = _mat34(bars, k, 2, E[si, 0], E[si, 1], E[si, 2])
            R[si, 0] += a0 + b0
            R[si, 1] += a1 + b1
            R[si, 2] += a2 + b2
            R[si, 3] += d0 + c0
            R[si, 4] += d1 + c1
            R[si, 5] += d2 + c2
    return failed


_NAMES = ("stress_points", "particle_forces", "follower_forces", "predict", "correct", "j2_resultants")
_PARALLEL = types.SimpleNamespace(constrain=constrain, **{k: globals()[k] for k in _NAMES})
_SERIAL = types.SimpleNamespace(constrain=constrain, **{k: _serial[k] for k in _NAMES})
