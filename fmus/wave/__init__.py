"""Incident shock waves of an underwater explosion (pure numpy, no FMI), used by both fluids.

Modules: ``incident`` (plane and spherical fronts; exponential, similitude-law and tabulated
histories; the free-surface image; ``explosives.json`` holds the similitude constants).
"""
from .incident import IncidentWave, load_explosives, similitude

__all__ = ["IncidentWave", "load_explosives", "similitude"]
