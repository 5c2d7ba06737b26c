"""Incident shock waves of an underwater explosion (pure numpy, no FMI), used by both fluids.

Modules: ``incident`` (plane and spherical fronts; exponential, similitude-law and tabulated
histories; the free-surface image; ``explosives.json`` holds the similitude constants) and
``pwa`` (the plane-wave radiation law p_s = rho c u_s).
"""
from .incident import IncidentWave, load_explosives, similitude
from .pwa import radiation_pressure

__all__ = ["IncidentWave", "load_explosives", "radiation_pressure", "similitude"]
