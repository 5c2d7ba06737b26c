"""DAA boundary-element fluid solver (pure numpy/scipy, no FMI).

Modules: ``bem`` (G, H, L = H^-1 G, M_f and its A-orthonormal eigenbasis), ``curvature`` (panel mean
curvature), ``daa`` (the DAAFluid time integrator: pwa, vma, daa1, daa2 = seed paper eq. 20, daa2d =
curvature-corrected, beta = 1). The incident wave comes from ``fmus.wave``.
"""
from ..wave.incident import IncidentWave
from .daa import DAAFluid

__all__ = ["DAAFluid", "IncidentWave"]
