"""Independent reference: rigid-body added masses of an axisymmetric body by ring sources.

Written for the tests, sharing nothing with ``fmus/daa_fluid/bem.py``: potential flow outside a body
of revolution about the z axis, meridian (r(s), z(s)). The velocity potential of a rigid motion is
phi(r, theta, z) = f(r, z) cos(m theta): axial translation (m = 0, wall normal velocity n_z), and,
with m = 1, transverse translation along x (n_r cos theta) and rotation about the y axis through
(0, 0, z_o) (((z - z_o) n_r - r n_z) cos theta). f is a sum of mode-m source rings
(method of fundamental solutions) on a curve inside the body, a distance ``inset`` inside the wall,

    f(r, z) = sum_j c_j K_m(r, z; rho_j, zeta_j),
    K_m = int_0^2pi cos(m t) / (4 pi R) dt,  R^2 = r^2 + rho^2 - 2 r rho cos t + (z - zeta)^2,

(non-singular on the wall: evaluated by the periodic trapezoidal rule, exponentially accurate), with
the coefficients fitted to the wall normal velocity at more collocation points than rings by least
squares. Normals n point out of the body into the fluid; the added masses are
m_ij = -rho int_S phi_i dphi_j/dn dS (the fluid kinetic energy 1/2 m_ij U_i U_j), the theta integral
giving 2 pi (m = 0) or pi (m = 1), and the meridian integral by Gauss-Legendre on each smooth piece.
"""
from __future__ import annotations

import numpy as np


def _ring(m, r, z, rho, zeta, nt):
    """K_m and its r, z derivatives at field points (r, z) (P,) of rings (rho, zeta) (S,): (P, S)."""
    t = (np.arange(nt) + 0.5) * (2.0 * np.pi / nt)
    c = np.cos(t)
    w = np.cos(m * t) * (2.0 * np.pi / nt) / (4.0 * np.pi)
    dr = r[:, None, None] - rho[None, :, None] * c[None, None, :]          # (P, S, T)
    dz = (z[:, None] - zeta[None, :])[:, :, None]
    R2 = r[:, None, None] ** 2 + rho[None, :, None] ** 2 \
        - 2.0 * r[:, None, None] * rho[None, :, None] * c + dz ** 2
    inv = 1.0 / np.sqrt(R2)
    inv3 = inv ** 3
    K = inv @ w
    Kr = -(dr * inv3) @ w
    Kz = -(dz * inv3) @ w
    return K, Kr, Kz


class CappedCylinder:
    """Meridian of a cylinder of radius a and cylindrical length L with hemispherical caps, axis z,
    centre at z = 0: arc-length parametrised pieces (cap, side, cap)."""

    def __init__(self, a, L):
        self.a, self.L = float(a), float(L)

    def pieces(self):
        """[(s-interval length, function u in [0,1] -> (r, z, n_r, n_z))] from pole to pole."""
        a, h = self.a, self.L / 2

        def cap_top(u):
            phi = u * np.pi / 2                       # from the +z pole down to the equator
            return a * np.sin(phi), h + a * np.cos(phi), np.sin(phi), np.cos(phi)

        def side(u):
            return np.full_like(u, a), h - u * self.L, np.ones_like(u), np.zeros_like(u)

        def cap_bot(u):
            phi = np.pi / 2 + u * np.pi / 2
            return a * np.sin(phi), -h + a * np.cos(phi), np.sin(phi), np.cos(phi)

        return [(a * np.pi / 2, cap_top), (self.L, side), (a * np.pi / 2, cap_bot)]

    def inner(self, inset, u):
        """Points of the parallel curve ``inset`` inside, for u in [0, 1] along the whole meridian
        (only their radius and height matter)."""
        a = self.a - inset
        total = np.pi * a + self.L
        s = u * total
        r, z = np.empty_like(s), np.empty_like(s)
        c1, c2 = np.pi * a / 2, np.pi * a / 2 + self.L
        m1, m3 = s < c1, s > c2
        m2 = ~(m1 | m3)
        phi = s[m1] / a
        r[m1], z[m1] = a * np.sin(phi), self.L / 2 + a * np.cos(phi)
        r[m2], z[m2] = a, self.L / 2 - (s[m2] - c1)
        phi = np.pi / 2 + (s[m3] - c2) / a
        r[m3], z[m3] = a * np.sin(phi), -self.L / 2 + a * np.cos(phi)
        return r, z

    def volume(self):
        return np.pi * self.a ** 2 * self.L + 4.0 / 3.0 * np.pi * self.a ** 3


class Sphere(CappedCylinder):
    """The sphere of radius a (a capped cylinder of length 0)."""

    def __init__(self, a):
        super().__init__(a, 0.0)

    def pieces(self):
        return [p for p in super().pieces() if p[0] > 0]


def _points(body, n_per_piece, rule):
    """Points (r, z, n_r, n_z) and meridian weights ds on every piece: ``rule`` "gauss" (n points of
    Gauss-Legendre) or "uniform" (cell midpoints)."""
    out = []
    for length, f in body.pieces():
        n = max(4, int(round(n_per_piece * length / body.a)))
        if rule == "gauss":
            x, w = np.polynomial.legendre.leggauss(n)
            u, wu = 0.5 * (x + 1.0), 0.5 * w
        else:
            u, wu = (np.arange(n) + 0.5) / n, np.full(n, 1.0 / n)
        r, z, nr, nz = f(u)
        out.append((r, z, nr, nz, wu * length))
    return [np.concatenate(k) for k in zip(*out)]


def added_mass(body, rho=1.0, *, z_o=0.0, n_rings=160, inset=0.35, n_coll=6, n_quad=12, nt=512):
    """Rigid-body added masses (kg, kg m2) of ``body``: {"axial", "transverse", "pitch",
    "coupling"} = m_zz (axial translation), m_xx (transverse), the moment of inertia for rotation
    about the y axis through (0, 0, z_o), and the transverse-pitch coupling m_x,ry (kg m).

    n_rings: source rings on the parallel curve ``inset`` x a inside; n_coll, n_quad: collocation
    and quadrature points per radius of meridian length; nt: trapezoidal points of the ring
    integrals. The result converges with all of them (the tests check it by refining)."""
    a = body.a
    u = (np.arange(n_rings) + 0.5) / n_rings
    rho_s, zeta = body.inner(inset * a, u)
    keep = rho_s > 0.02 * a                     # rings of vanishing radius carry no m = 1 field
    rho_s, zeta = rho_s[keep], zeta[keep]
    rc, zc, nrc, nzc, _ = _points(body, n_coll, "uniform")
    rq, zq, nrq, nzq, wq = _points(body, n_quad, "gauss")
    out = {}
    for m, modes in ((0, {"axial": lambda r, z, nr, nz: nz}),
                     (1, {"transverse": lambda r, z, nr, nz: nr,
                          "pitch": lambda r, z, nr, nz: (z - z_o) * nr - r * nz})):
        K, Kr, Kz = _ring(m, rc, zc, rho_s, zeta, nt)
        A = nrc[:, None] * Kr + nzc[:, None] * Kz
        Kq, Krq, Kzq = _ring(m, rq, zq, rho_s, zeta, nt)
        theta = 2.0 * np.pi if m == 0 else np.pi
        coef, phi, q = {}, {}, {}
        for name, vn in modes.items():
            cj = np.linalg.lstsq(A, vn(rc, zc, nrc, nzc), rcond=None)[0]
            phi[name] = Kq @ cj
            q[name] = vn(rq, zq, nrq, nzq)              # the boundary condition itself
            coef[name] = cj
        for i in modes:
            for j in modes:
                val = -rho * theta * np.sum(phi[i] * q[j] * rq * wq)
                key = i if i == j else "coupling"
                if key == "coupling" and "coupling" in out:
                    out[key] = 0.5 * (out[key] + val)
                else:
                    out[key] = val
    return out
