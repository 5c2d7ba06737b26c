"""MLS weight functions of q = distance / support radius (dimensionless; w(0) = 1, w = 0 for
q >= 1)."""
import numpy as np


def cubic_spline(q):
    """Cubic B-spline w(q) = 1 - 6 q^2 + 6 q^3 (q <= 1/2), 2 (1 - q)^3 (1/2 < q < 1), and dw/dq."""
    q = np.asarray(q, dtype=float)
    inner = q <= 0.5
    w = np.where(inner, 1.0 - 6.0 * q**2 + 6.0 * q**3, 2.0 * (1.0 - q) ** 3)
    dw = np.where(inner, -12.0 * q + 18.0 * q**2, -6.0 * (1.0 - q) ** 2)
    out = q >= 1.0
    w[out] = 0.0
    dw[out] = 0.0
    return w, dw


def wendland_c2(q):
    """Wendland C2 w(q) = (1 - q)^4 (4 q + 1) for q < 1, else 0."""
    q = np.minimum(q, 1.0)
    return (1.0 - q) ** 4 * (4.0 * q + 1.0)
