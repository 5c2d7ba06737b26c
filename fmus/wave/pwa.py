"""The plane-wave approximation (PWA): the radiation law shared by both fluids.

Each wet element radiates the scattered wave as a plane wave along its own normal, so the
scattered pressure is the acoustic impedance times the scattered normal velocity (docs/daa.md §2.1).
Exact at early time (before curvature or other elements matter) and for a flat infinite wall.
"""
from __future__ import annotations


def radiation_pressure(rho: float, c: float, u_s):
    """Scattered pressure p_s = rho c u_s (Pa, positive in compression) of the plane-wave
    approximation, for the scattered normal velocity u_s = v.n - u_inc.n (m/s; n the element
    normal into the fluid, so a wall moving into the fluid raises the pressure); ``rho`` (kg/m3)
    and ``c`` (m/s) the fluid's density and sound speed. ``u_s`` a scalar or an array (per element)."""
    return rho * c * u_s
