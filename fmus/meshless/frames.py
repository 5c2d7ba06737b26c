"""Tangent frames of unit normals: one rule for the whole code.

For a unit normal n, (t1, t2, n) is the right-handed orthonormal frame obtained by the shortest
rotation that carries the fixed reference frame (U, V, W) to (., ., n) — Frisvad's construction
(J. Graph. Tools 16, 2012; the same formula as Duff et al., "Building an orthonormal basis,
revisited", JCGT 6, 2017, without their sign switch). With x = n.U, y = n.V, z = n.W and
a = 1 / (1 + z):

    t1 = (1 - a x^2) U - a x y V - x W,        t2 = -a x y U + (1 - a y^2) V - y W.

The frame is a smooth function of n everywhere except at the single direction n = POLE = -W,
where it is singular (no tangent frame field on the sphere is continuous everywhere: hairy-ball
theorem). There is no branch, so no tie: a last-bit change of n moves the frame by round-off times
~2 / |n - POLE|. Duff et al.'s copysign(1, n_z) switch moves the discontinuity to the whole plane
n_z = 0 (a frame jump between n_z = +0 and -0, e.g. along two generators of a cylinder whose axis
is x or y); the global-axis rules it replaces (argmin |n_k|, or x unless |n_x| >= 0.9) jump where
the chosen axis changes and tie at the poles of a cap. POLE is a generic direction on none of the
symmetry planes of the mesh generators (x, y, z = 0, |x| = |y|, ...): at least 16.8 degrees from
every coordinate plane, 32 degrees from the nearest axis.
"""
import numpy as np

# reference frame (U, V, W), right-handed and orthonormal to round-off; W = -POLE with
# POLE = -(0.29, 0.53, 0.80) / |.|, U = the x axis projected normal to W, V = W x U
_U = np.array([0.9572452183010365, -0.1597660875804857, -0.24115635861205392])
_V = np.array([0.0, 0.8336499923211392, -0.5522931199127548])
_W = np.array([0.2892777074712135, 0.5286799481370454, 0.7980074688861064])
_UVW = np.array([_U, _V, _W])
#: the one normal direction at which the frame is singular
POLE = -_W


def tangent_frames(normals):
    """Orthonormal tangents (t1, t2), each (k, 3), with t1 x t2 = n, for unit normals n (k, 3)
    (global frame; normalized here). Rule and continuity: module docstring. The singular
    direction n = POLE itself (1 + n.W = 0) gets (U, -V)."""
    n = np.asarray(normals, dtype=float).reshape(-1, 3)
    n = n / np.sqrt(_dot(n, n))[:, None]
    x, y, z = (n @ _UVW.T).T
    den = 1.0 + z
    sing = ~(den > 0.0)
    a = 1.0 / np.where(sing, 1.0, den)
    b = -a * x * y
    t1 = np.column_stack([1.0 - a * x * x, b, -x]) @ _UVW
    t1[sing] = _U
    # orthonormal to round-off also where 1 + z loses digits (n within ~1e-4 of POLE): normalize,
    # then project out n twice ("twice is enough", Gram-Schmidt), then close the frame
    t1 /= np.sqrt(_dot(t1, t1))[:, None]
    for _ in range(2):
        t1 -= _dot(t1, n)[:, None] * n
        t1 /= np.sqrt(_dot(t1, t1))[:, None]
    t2 = np.cross(n, t1)
    return t1, t2


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def tangent_coordinates(d, t1, t2):
    """(k, 2) components (d.t1, d.t2) of offsets d (k, 3) along the tangents t1, t2 (k, 3);
    same units as d."""
    return np.stack([_dot(d, t1), _dot(d, t2)], axis=1)
