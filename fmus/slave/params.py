"""Parameter declarations of our units: what a unit's ``parameters`` tuple holds."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

try:  # inside a built FMU the contract is bundled in the private package
    from .. import interface_contract as contract
except ImportError:  # in the source tree
    from interface import contract


@dataclass(frozen=True)
class Param:
    """An FMI parameter of a unit (causality parameter, variability fixed); the unit owns its
    validation.

    ``kind`` is "Real" (stored in the numeric store, has a unit), "Integer", "Boolean" (a switch:
    :func:`flag`) or "String"; ``choices`` the allowed values of a String, ``bounds`` the interval a
    Real or Integer must lie in ("(0, inf)", "[0, 0.5)": :func:`interface.contract.bounds_problem`).
    Both go into the model description (``VendorAnnotations/Tool[@name="undex-cosim"]/Unit/
    Parameter/@allowed`` and ``@bounds``, see ``undex params``); the slave checks them, and the
    finiteness of every Real, when it builds its solver, and ``undex build``/``undex run`` check a
    case's values against them before anything is instantiated.
    """

    name: str
    start: float | int | str | bool
    unit: str
    description: str
    kind: str = "Real"
    choices: tuple = ()
    bounds: str = ""

    def problem(self, value) -> str | None:
        """None if ``value`` is acceptable, else what was expected (without the name)."""
        if self.kind == "String":
            return None if not self.choices or value in self.choices else \
                f"expected one of {', '.join(map(repr, self.choices))}, got {value!r}"
        if self.kind == "Boolean":
            return None
        if not np.isfinite(value):
            return f"expected a finite number, got {value!r}"
        return contract.bounds_problem(value, self.bounds)


def flag(name: str, start: bool, description: str) -> Param:
    """An on/off switch: an FMI Boolean parameter."""
    return Param(name, bool(start), "", description, kind="Boolean")


def vector_params(name: str, default, unit: str, what: str) -> tuple[Param, ...]:
    """The three Real parameters ``name[1..3]`` of a 3-vector parameter."""
    return tuple(Param(f"{name}[{k}]", float(default[k - 1]), unit, f"{what}, {'xyz'[k - 1]}")
                 for k in (1, 2, 3))


POSITIVE, NON_NEGATIVE = "(0, inf)", "[0, inf)"


#: incident plane exponential wave, shared by the fluids that have one
PLANE_WAVE_PARAMS = (
    Param("P0", 1.0e6, "Pa", "peak incident pressure at the standoff point", bounds=NON_NEGATIVE),
    Param("theta", 1.0e-4, "s", "decay constant (0 = step wave)", bounds=NON_NEGATIVE),
    Param("t0", 0.0, "s", "arrival time at the standoff point"),
    *vector_params("direction", (1.0, 0.0, 0.0), "1", "plane-wave propagation direction"),
    *vector_params("standoff", (0.0, 0.0, 0.0), "m", "standoff point (where the front is at t0)"),
)
