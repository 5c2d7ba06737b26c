"""Exception classes shared by the case reader and the coupling schemes (no imports of either, so
neither depends on the other for them)."""
from __future__ import annotations


class CaseError(ValueError):
    """An invalid case file; the message names the file, the key and what was expected."""


class CouplingError(ValueError):
    """The coupling asked for cannot be done with these units (e.g. no state rollback)."""


class StabilityError(ValueError):
    """The explicit coupling is beyond its stability limit for this case."""
