"""SPH shell structural solver (numpy/scipy, time loop in numba kernels where numba is installed;
knows nothing of FMI)."""
from .material import Material, ShellSection
from .shell import SPHShell
from .supports import Support, near_plane

__all__ = ["SPHShell", "Support", "near_plane", "Material", "ShellSection"]
