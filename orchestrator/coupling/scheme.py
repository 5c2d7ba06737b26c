"""The coupling-scheme protocol, the coupling's choices, defaults and validation, and the one
factory that builds a scheme from a case's ``[coupling]`` (``CouplingSpec``).

A scheme advances a :class:`~orchestrator.master.Master` by one communication step; it owns the
memory that survives from step to step (predictor history, accelerator columns), which is part of a
checkpoint, and reports what it did instead of printing or raising case errors:

* :meth:`CouplingScheme.step` returns a :class:`StepReport` (iterations, convergence, residual);
  the master turns a step that did not converge into a failure;
* :func:`stability` returns the explicit guardrail's estimate as a dict with a ``status``
  ("ok", "warning", "unstable", "not estimated") and a ``message``; the run refuses or warns.

Theory: docs/coupling.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Protocol, runtime_checkable

import numpy as np

SCHEMES = ("explicit", "implicit")
#: which unit steps first; "parallel": both at once (explicit only); "auto": parallel where it is as
#: accurate and far from its stability limit, else fluid first (:func:`choose_sequence`)
SEQUENCES = ("auto", "fluid_first", "structure_first", "parallel")
PREDICTORS = ("none", "linear")
DEFAULT_SCHEME = "explicit"
DEFAULT_SEQUENCE = "auto"


def default_predictor(scheme: str) -> str:
    """The predictor a case that names none gets: the linear one (second order) for explicit
    coupling; the implicit scheme iterates from the motion at t and takes none."""
    return "linear" if scheme == "explicit" else "none"


#: (sequence, predictor) -> the dashpot number a = rho c dt / m at which the Taylor-plate recursion
#: becomes unstable, for the more restrictive of the two kinds of structure (holding its load over
#: the step, or taking it linearly from the last load: docs/coupling.md §3, §3.2); without the
#: predictor the DAA fluids' breathing mode lowers the serial limit from 2 to 1.6 (daa2, measured)
STABILITY_LIMIT = {
    ("fluid_first", "none"): 1.6, ("structure_first", "none"): 1.6,
    ("fluid_first", "linear"): 2.0 / 3.0, ("structure_first", "linear"): 2.0 / 3.0,
    ("parallel", "none"): 2.0 * math.sqrt(2.0) - 2.0,   # linear loads; holding ones: 1
    ("parallel", "linear"): 0.276742,                   # holding loads (linear ones: 0.386736)
}


def coupling_problem(scheme: str, sequence: str, predictor: str) -> tuple[str, str] | None:
    """The first invalid choice among the ``[coupling]`` keys scheme, sequence, predictor, as
    (key, what is wrong), or None."""
    if scheme not in SCHEMES:
        return "scheme", f"expected one of {_names(SCHEMES)}, got {scheme!r}"
    if sequence not in SEQUENCES:
        return "sequence", f"expected one of {_names(SEQUENCES)}, got {sequence!r}"
    if predictor not in PREDICTORS:
        return "predictor", f"expected one of {_names(PREDICTORS)}, got {predictor!r}"
    if scheme == "implicit" and sequence not in ("fluid_first", "auto"):
        return "sequence", (f"{sequence!r} needs scheme = 'explicit': implicit coupling iterates the "
                            "fluid first, and a converged step is the same fixed point in either "
                            "order (docs/coupling.md §4)")
    if scheme == "implicit" and predictor != "none":
        return "predictor", ("needs scheme = 'explicit' (the implicit scheme iterates from the "
                             "motion at t)")
    return None


def _names(values) -> str:
    return ", ".join(map(repr, values))


@dataclass
class StepReport:
    """What one communication step of a scheme did: coupling iterations (1 for explicit), whether
    it converged, and the last relative motion residual (0 for explicit)."""

    iterations: int = 1
    converged: bool = True
    residual: float = 0.0


@runtime_checkable
class CouplingScheme(Protocol):
    """One coupling scheme (explicit serial or parallel, implicit)."""

    #: "explicit" | "implicit"
    name: str
    sequence: str
    predictor: str
    #: the scheme works on the motion vectors at the fluid elements (the master builds the motion
    #: map unfused)
    vector_motion: bool

    def check(self, master) -> None:
        """CouplingError when these units cannot serve the scheme (e.g. no state rollback)."""

    def step(self, master, dt: float) -> StepReport:
        """Advance the master's units from master.t to master.t + dt."""

    def loaded_pressure(self, p_new: np.ndarray, p_old: np.ndarray) -> np.ndarray:
        """The fluid pressure (Pa) behind the load the structure got for the end of the step just
        taken, given the fluid's pressure after (p_new) and before (p_old) the step."""

    def get_state(self) -> dict:
        """Copies of the memory that survives from step to step (for a checkpoint)."""

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state`."""

    def diagnostics(self) -> dict:
        """The scheme's summary of the run so far (summary.json ``coupling``)."""


def choose_sequence(spec, structure, fluid, dt=None) -> tuple[str, str]:
    """``sequence = "auto"``: the sequence to run and why (docs/coupling.md §3.3).

    "parallel" when the coupling is explicit with the linear predictor, the fluid offers the
    pressure's look-ahead (contract 1.6: p_instant, p_instant_next; with it the parallel scheme is
    second order across fronts) and the dashpot number a = rho c dt / m is below half the parallel
    scheme's limit (where it would not even warn); else "fluid_first", whose limit is 2.4 times
    wider. A ``spec`` naming its sequence keeps it. ``dt``: the longest communication step (s)."""
    if spec.sequence != "auto":
        return spec.sequence, "set in the case"
    if spec.scheme != "explicit":
        return "fluid_first", "implicit coupling iterates the fluid first"
    if spec.predictor != "linear":
        return "fluid_first", f"predictor = {spec.predictor!r}"
    from .exchange import has_look_ahead
    if not has_look_ahead(fluid):
        return "fluid_first", "the fluid has no look-ahead of its pressure (p_instant, p_instant_next)"
    info = stability(replace(spec, sequence="parallel"), structure, fluid, dt=dt)
    a, limit = info["dashpot_number"], info["limit"]
    if a is None:
        return "fluid_first", "the stability of the parallel scheme is not estimated (" + info["note"] + ")"
    if a >= limit / 2:
        return "fluid_first", (f"rho*c*dt/m = {a:.3g}, not below half the parallel scheme's limit "
                               f"{limit:.3g}")
    return "parallel", f"rho*c*dt/m = {a:.3g} < {limit / 2:.3g}, half the parallel scheme's limit"


def make_scheme(spec) -> CouplingScheme:
    """The scheme of a ``CouplingSpec`` (validated by the case reader with :func:`coupling_problem`
    and :meth:`ImplicitOptions.problem`); ``sequence = "auto"`` must be chosen first
    (:func:`choose_sequence`, which needs the units)."""
    problem = coupling_problem(spec.scheme, spec.sequence, spec.predictor)
    if problem is not None:
        raise ValueError(f"[coupling] {problem[0]}: {problem[1]}")
    if spec.sequence == "auto" and spec.scheme == "explicit":
        raise ValueError("[coupling] sequence = 'auto': choose it with choose_sequence first")
    if spec.scheme == "implicit":
        from .implicit import ImplicitCoupling, ImplicitOptions
        return ImplicitCoupling(ImplicitOptions(**spec.implicit))
    if spec.sequence == "parallel":
        from .parallel import ParallelExplicit
        return ParallelExplicit(spec.predictor)
    from .explicit import SerialExplicit
    return SerialExplicit(spec.sequence, spec.predictor)


def stability(spec, structure, fluid, path="", dt=None) -> dict:
    """Estimate of the explicit coupling's stability from the units' exposed parameters.

    The velocity-form fluids feed back the radiation dashpot rho c v with a one-step lag (two in
    parallel); on a structure of mass per area m the Taylor-plate recursion is stable only for
    a = rho c dt / m below ``STABILITY_LIMIT[sequence, predictor]`` (docs/coupling.md §3). Status
    "unstable" (explicit, a >= limit), "warning" (a >= limit / 2), "ok", or "not estimated" (the
    FMUs do not expose m_area, rho, c; implicit coupling has no limit). ``dt``: the longest
    communication step (s; default ``spec.dt``)."""
    s, f = structure, fluid
    limit = STABILITY_LIMIT.get((spec.sequence, spec.predictor))
    info = {"dashpot_number": None, "sequence": spec.sequence, "predictor": spec.predictor,
            "limit": limit, "status": "not estimated", "message": ""}
    if not (s.has("m_area") and f.has("rho") and f.has("c")):
        missing = [n for u, n in ((s, "m_area"), (f, "rho"), (f, "c")) if not u.has(n)]
        info["note"] = info["message"] = f"not estimated: the FMUs do not expose {', '.join(missing)}"
        return info
    m = float(np.min(s.get("m_area")))
    rc = float(f.get("rho")[0] * f.get("c")[0])
    dt = spec.dt if dt is None else dt
    a = rc * dt / m if m > 0 else float("inf")
    info.update(dashpot_number=a, m_area_min=m, impedance=rc,
                dt_limit=limit * m / rc if rc and limit else None)
    if spec.scheme != "explicit":
        info["status"] = "ok"
        return info
    how = "parallel explicit coupling" if spec.sequence == "parallel" else "explicit staggering"
    with_p = "" if spec.predictor == "none" else f" with predictor = {spec.predictor!r}"
    where = f"{path}: " if path else ""
    if a >= limit:
        info["status"] = "unstable"
        info["message"] = (
            f"{where}[coupling] dt: {how}{with_p} is unstable here: rho*c*dt/m = {a:.3g} >= "
            f"{limit:.3g} (rho*c = {rc:.4g} Pa s/m, lightest structure m = {m:.4g} kg/m2); use "
            f"dt < {limit * m / rc:.3g} s, or coupling.scheme = \"implicit\" (or check_stability = "
            "false to run anyway)")
    elif a >= limit / 2:
        info["status"] = "warning"
        info["message"] = (f"{where}explicit coupling{with_p} near its stability limit (rho*c*dt/m = "
                           f"{a:.3g}, limit {limit:.3g}); consider coupling.scheme = \"implicit\"")
    else:
        info["status"] = "ok"
    return info
