"""The undex-cosim FMU contract: the two roles, their variables, units, frames and signs.

This module is the single source of truth shared by the FMU slaves (a copy of it is bundled into every
FMU we build) and the master. It is pure Python (standard library only) so that it can be bundled.
`interface/CONTRACT.md` is the same contract in prose for third parties.

Conventions (both roles)
------------------------
* SI units, one global Cartesian frame, time in seconds from the experiment start.
* Mesh quantities are families of FMI scalars with *structured names*: ``u[i,k]`` is component k
  (1 = x, 2 = y, 3 = z) of item i (1-based: i = 1..N). Scalars per item are ``p[i]``.
* Value references of one field are contiguous, row-major (item-major, component-minor):
  ``vr(u[i,k]) = vr(u[1,1]) + 3*(i-1) + (k-1)``. The master reads/writes a whole field in one call.
* Unit normals point **from the structure into the fluid**. Pressure is positive in compression. The force
  of a pressure p on a wet area A with normal n is ``f = -p*A*n``. A normal velocity ``v.n > 0`` moves the
  wall into the fluid.
* Geometry is exposed as outputs of variability ``constant`` (readable right after instantiation),
  or array-only (1.5, below) through channels readable from initialization mode on.
* Packed channels (1.2, optional): a String variable ``packed.<field>`` carries a whole continuous
  field in one FMI call (see :func:`pack`); FMI 2.0 has no array or binary type, and a per-scalar
  transfer through pythonfmu costs several times more per value than a packed one
  (``tests/benchmarks/bench_exchange.py`` prints the figures).
* Memory channels (1.3, optional, for hosts that load the FMU into their own process): three Integer
  variables ``memory.<field>.base.lo``/``.base.hi``/``.size`` give the address and byte size of a
  float64 buffer holding the whole field (OSMP's binary-variable convention, see
  :func:`memory_names`); one FMI call and a memory copy move a field.
* Diagnostics (1.4, optional): a structure's rotary-inertia factor, stable sub-step, rotary
  frequency shift and sub-step count, a fluid's 6 x 6 rigid-body added mass (``tensor`` fields);
  the master reports those an FMU has and omits the others.
* Array-only fields (1.5, optional): a per-item field may be declared by its channels alone, with
  no Real variables ``name[i,k]`` (:func:`channel_kind`): its packed channel is then required, its
  memory channel optional. The channels of the constant and fixed fields (geometry, ``m_area``)
  are calculated parameters of variability ``fixed``, readable from initialization mode on. A
  mesh-sized FMU so keeps a model description of a few kB instead of ~3.6 kB per item.
"""
from __future__ import annotations

import binascii
import sys
from dataclasses import dataclass, field

__all__ = ["Field", "Role", "ROLES", "STRUCTURE", "FLUID", "variable_names", "first_name", "layout_names",
           "UNITS", "CONTRACT_VERSION", "packed_name", "packable", "pack", "unpack", "memory_names",
           "split_address", "join_address", "parse_bounds", "bounds_problem", "channel_kind",
           "MAX_ARRAY_BYTES", "max_items", "LOOK_AHEAD"]

CONTRACT_VERSION = "1.6"

#: the fluid's look-ahead of its pressure (1.6): optional, a host uses both or neither
LOOK_AHEAD = ("p_instant", "p_instant_next")

#: SI unit definitions used by the contract: name -> exponents (kg, m, s).
UNITS = {
    "m": (0, 1, 0),
    "m/s": (0, 1, -1),
    "m2": (0, 2, 0),
    "kg.m": (1, 1, 0),
    "kg.m2": (1, 2, 0),
    "Pa": (1, -1, -2),
    "N": (1, 1, -2),
    "J": (1, 2, -2),
    "kg": (1, 0, 0),
    "kg/m2": (1, -2, 0),
    "kg/m3": (1, -3, 0),
    "s": (0, 0, 1),
    "m/s2": (0, 1, -2),
    "1/s": (0, 0, -1),
    "1": (0, 0, 0),
}


@dataclass(frozen=True)
class Field:
    """One variable family of a role.

    shape: ``"item"`` (one scalar per item: ``p[i]``), ``"vector"`` (three per item: ``u[i,k]``),
    ``"scalar"`` (a single variable ``name``) or ``"tensor"`` (a 3 x 3 matrix of the unit, not per
    item: ``name[j,k]``, row j, column k, row-major value references).
    """

    name: str
    shape: str
    causality: str
    variability: str
    unit: str
    required: bool
    description: str

    @property
    def per_item(self) -> int:
        return {"item": 1, "vector": 3, "scalar": 0, "tensor": 0}[self.shape]

    def size(self, n: int) -> int:
        """Number of FMI variables of the field for ``n`` items."""
        return {"item": n, "vector": 3 * n, "scalar": 1, "tensor": 9}[self.shape]


@dataclass(frozen=True)
class Role:
    """A role an FMU can play: which count variable sizes it and which fields it has.

    ``one_of`` lists groups of optional fields of which at least one must be present;
    ``together`` groups of optional fields that a host uses only all at once.
    """

    name: str
    count: str
    item: str
    fields: tuple[Field, ...]
    one_of: tuple[tuple[str, ...], ...] = field(default=())
    together: tuple[tuple[str, ...], ...] = field(default=())

    def field(self, name: str) -> Field:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"role {self.name!r} has no field {name!r}")

    @property
    def required(self) -> tuple[Field, ...]:
        return tuple(f for f in self.fields if f.required)


def _f(name, shape, causality, variability, unit, required, description):
    return Field(name, shape, causality, variability, unit, required, description)


STRUCTURE = Role(
    name="structure",
    count="n_points",
    item="wet-surface point (SPH particle / mesh node)",
    fields=(
        _f("x0", "vector", "output", "constant", "m", True,
           "reference (initial) position of the point, global frame"),
        _f("n0", "vector", "output", "constant", "1", True,
           "reference unit normal, pointing from the structure into the fluid"),
        _f("area", "item", "output", "constant", "m2", True,
           "tributary wet area of the point (sums to the wet surface area)"),
        _f("u", "vector", "output", "continuous", "m", True,
           "displacement of the point from x0, global frame"),
        _f("v", "vector", "output", "continuous", "m/s", True,
           "velocity of the point, global frame"),
        _f("p", "item", "input", "continuous", "Pa", False,
           "pressure on the point, positive in compression; follower load -p*A*n on the current "
           "normal and area"),
        _f("f", "vector", "input", "continuous", "N", False,
           "external force on the point, global frame (added to the pressure load)"),
        _f("m_area", "item", "calculatedParameter", "fixed", "kg/m2", False,
           "structural mass per wet area at the point (used by the master's stability estimate)"),
        _f("thickness", "item", "calculatedParameter", "fixed", "m", False,
           "section thickness at the point (a shell's; the mean of the adjacent cells' where "
           "regions differ)"),
        _f("E_kin", "scalar", "output", "continuous", "J", False, "kinetic energy"),
        _f("E_int", "scalar", "output", "continuous", "J", False,
           "internal energy (elastic strain energy + plastic dissipation)"),
        _f("E_plastic", "scalar", "output", "continuous", "J", False, "plastic dissipation"),
        _f("W_ext", "scalar", "output", "continuous", "J", False,
           "work done on the structure by the applied loads"),
        # diagnostics (contract 1.4, optional): reported by the master in summary.json
        _f("rotary_inertia_factor", "scalar", "calculatedParameter", "fixed", "1", False,
           "factor applied to the physical rotary inertia rho t^3/12 of a shell (1 = unscaled)"),
        _f("dt_stable", "scalar", "calculatedParameter", "fixed", "s", False,
           "largest internal (sub-)step the unit takes; it sub-steps ceil(dt/dt_stable) times in a "
           "communication step dt"),
        _f("rotary_frequency_shift", "scalar", "calculatedParameter", "fixed", "1", False,
           "relative lowering of the frequency of the body's lowest bending modes by the "
           "rotary-inertia scaling, Mindlin plate dispersion"),
        _f("n_substeps", "scalar", "output", "continuous", "1", False,
           "internal sub-steps taken in the last communication step"),
    ),
    one_of=(("p", "f"),),
)

FLUID = Role(
    name="fluid",
    count="n_elements",
    item="wet-surface boundary element (collocation at its centroid)",
    fields=(
        _f("xc", "vector", "output", "constant", "m", True, "element centroid, global frame"),
        _f("nc", "vector", "output", "constant", "1", True,
           "element unit normal, pointing from the structure into the fluid"),
        _f("area", "item", "output", "constant", "m2", True, "element area"),
        _f("u", "vector", "input", "continuous", "m", False,
           "structure displacement at the element centroid, global frame"),
        _f("v", "vector", "input", "continuous", "m/s", False,
           "structure velocity at the element centroid, global frame"),
        _f("un", "item", "input", "continuous", "m", False,
           "normal structure displacement at the element centroid, u.nc (added to u.nc if the FMU "
           "also has u)"),
        _f("vn", "item", "input", "continuous", "m/s", False,
           "normal structure velocity at the element centroid, v.nc (added to v.nc if the FMU also "
           "has v)"),
        _f("p", "item", "output", "continuous", "Pa", True,
           "total pressure on the element (incident + scattered [+ image]), positive in compression"),
        _f("p_inc", "item", "output", "continuous", "Pa", False, "incident pressure"),
        _f("p_sca", "item", "output", "continuous", "Pa", False, "scattered pressure"),
        # the look-ahead of the pressure (contract 1.6, optional, both or neither)
        _f("p_instant", "item", "output", "continuous", "Pa", False,
           "the part of p that follows the incident field at the output time alone (p_inc and the "
           "dashpot of the incident velocity, p_inc - rho c u_inc.nc): p - p_instant is continuous"),
        _f("p_instant_next", "item", "output", "continuous", "Pa", False,
           "p_instant at the end of a next step as long as the last one; NaN before the first step"),
        _f("cavitating", "item", "output", "continuous", "1", False,
           "1 where the cavitation floor clips the total pressure, else 0"),
        _f("W_fluid", "scalar", "output", "continuous", "J", False,
           "work done by the fluid pressure on the structure, integral of -sum(p*A*v.n) dt"),
        _f("rho", "scalar", "parameter", "fixed", "kg/m3", False, "fluid density"),
        _f("c", "scalar", "parameter", "fixed", "m/s", False, "sound speed"),
        # diagnostics (contract 1.4, optional): the 6 x 6 rigid-body added mass of the wet surface,
        # M = [[tt, tr], [tr^T, rr]], translations (m) and rotations (rad) about the wet surface's
        # area centroid sum(A xc)/sum(A), global axes
        _f("added_mass_tt", "tensor", "calculatedParameter", "fixed", "kg", False,
           "rigid-body added mass, force j per translational acceleration k"),
        _f("added_mass_tr", "tensor", "calculatedParameter", "fixed", "kg.m", False,
           "rigid-body added mass, force j per angular acceleration k about the area centroid"),
        _f("added_mass_rr", "tensor", "calculatedParameter", "fixed", "kg.m2", False,
           "rigid-body added moment of inertia, moment j per angular acceleration k about the "
           "area centroid"),
        # diagnostics (contract 1.5, optional): how many modes of the added-mass operator the unit
        # integrates one by one (all for a dense operator, the K kept by a reduced one)
        _f("operator_modes", "scalar", "calculatedParameter", "fixed", "1", False,
           "modes of the added-mass operator integrated one by one: every panel's for a dense "
           "operator, the K kept by a reduced one; NaN = no operator"),
        # the explosion bubble of the incident wave (1.5, optional): NaN when the wave has none
        _f("bubble_radius", "scalar", "output", "continuous", "m", False,
           "radius of the incident wave's explosion bubble at the step's end; NaN = no bubble"),
        *(_f(f"bubble_{c}", "scalar", "output", "continuous", "m", False,
             f"{c} coordinate of the bubble's centre at the step's end, global frame; NaN = no bubble")
          for c in "xyz"),
    ),
    one_of=(("u", "un"), ("v", "vn")),
    together=(LOOK_AHEAD,),
)

ROLES = {"structure": STRUCTURE, "fluid": FLUID}


def variable_names(f: Field, n: int) -> list[str]:
    """Structured FMI names of field ``f`` for ``n`` items, in value-reference order."""
    if f.shape == "scalar":
        return [f.name]
    if f.shape == "item":
        return [f"{f.name}[{i}]" for i in range(1, n + 1)]
    if f.shape == "tensor":
        return [f"{f.name}[{j},{k}]" for j in (1, 2, 3) for k in (1, 2, 3)]
    return [f"{f.name}[{i},{k}]" for i in range(1, n + 1) for k in (1, 2, 3)]


def first_name(f: Field) -> str:
    """The first structured FMI name of field ``f`` (``u[1,1]``, ``p[1]``, ``E_kin``), without
    building the whole list (:func:`variable_names`)."""
    return {"scalar": f.name, "item": f"{f.name}[1]"}.get(f.shape, f"{f.name}[1,1]")


def layout_names(role: Role, fields: list[str], n: int) -> dict[str, list[str]]:
    """Names of each listed field of ``role`` for ``n`` items."""
    return {name: variable_names(role.field(name), n) for name in fields}


# --- packed channels (contract 1.2) ------------------------------------------------------------------
#: prefix of the String variable that carries a whole field: ``packed.u`` for ``u[i,k]``
PACKED_PREFIX = "packed."


def packed_name(f: Field) -> str:
    """Name of the optional String variable carrying the whole field ``f``."""
    return PACKED_PREFIX + f.name


def packable(f: Field) -> bool:
    """Fields that may have a packed (1.2) and a memory (1.3) channel: every per-item field
    (contract 1.5; up to 1.4 only the time-varying inputs and outputs)."""
    return f.per_item > 0


def channel_kind(f: Field) -> tuple[str, str]:
    """(causality, variability) of the channel variables of the per-item field ``f``.

    A time-varying input or output: the field's causality, variability ``discrete`` (1.2, 1.3).
    A constant output (geometry) or a fixed calculated parameter (``m_area``): causality
    ``calculatedParameter``, variability ``fixed`` (1.5) -- FMI 2.0 allows no ``constant`` variable
    without a start value, and a buffer address or the text of a mesh-sized field cannot be one.
    Such a channel is readable from ``fmi2EnterInitializationMode`` on (a ``fixed`` field's values
    are final after ``fmi2ExitInitializationMode``) and its buffer stays valid and unchanged until
    ``fmi2Terminate`` or ``fmi2FreeInstance``."""
    if f.variability == "continuous":
        return f.causality, "discrete"
    return "calculatedParameter", "fixed"


#: largest byte size of one field's array (a memory channel's ``size`` is a 32-bit fmi2Integer)
MAX_ARRAY_BYTES = 2**31 - 1


def max_items(role: Role) -> int:
    """Largest item count of an FMU of ``role`` with array-only fields: 8 bytes x the values of its
    widest per-item field must fit in a memory channel's size (:data:`MAX_ARRAY_BYTES`)."""
    return MAX_ARRAY_BYTES // (8 * max(f.per_item for f in role.fields))


def pack(values) -> str:
    """Text of a packed channel: the field's float64 values in value-reference order, little-endian,
    as lowercase hexadecimal (16 characters per value). ``values``: any C-contiguous float64
    buffer (e.g. a numpy array)."""
    if sys.byteorder != "little":  # pragma: no cover - no big-endian platform in use
        raise NotImplementedError("packed channels: big-endian hosts must byte-swap first")
    return binascii.hexlify(values).decode("ascii")


def unpack(text, count: int, what: str = "packed channel") -> bytes:
    """Bytes of ``count`` little-endian float64 values from a packed channel's text (str or
    bytes); ValueError naming ``what`` if the text is not 16*count hexadecimal characters."""
    if len(text) != 16 * count:
        raise ValueError(f"{what}: expected {16 * count} hexadecimal characters "
                         f"({count} float64 values), got {len(text)}")
    try:
        return binascii.unhexlify(text)
    except (binascii.Error, ValueError) as exc:
        raise ValueError(f"{what}: not hexadecimal text ({exc})") from None


# --- memory channels (contract 1.3) ------------------------------------------------------------------
#: prefix of the three Integer variables that locate a field's buffer: ``memory.u.base.lo`` ...
MEMORY_PREFIX = "memory."
#: their roles, in the order a host sets or reads them (OSMP binary variables: base.lo, base.hi, size)
MEMORY_PARTS = ("base.lo", "base.hi", "size")


def memory_names(f: Field) -> tuple[str, str, str]:
    """Names of the Integer variables of field ``f``'s memory channel: the low and high 32 bits of
    the buffer's address and its size in bytes (8 per value; 0 = no buffer).

    The buffer holds the field's values as native float64, C-contiguous, in value-reference order.
    Output: after ``fmi2ExitInitializationMode`` and each ``fmi2DoStep`` the FMU reports a buffer it
    owns, valid and unchanged until its next ``fmi2DoStep``, ``fmi2Set*``, ``fmi2SetFMUstate``,
    ``fmi2Terminate`` or ``fmi2FreeInstance``; the host copies it. Input: the host sets the address
    and size (size last, or all three in one call) of a buffer it owns, and keeps it valid and
    unchanged until the FMU's next ``fmi2DoStep`` (or ``fmi2ExitInitializationMode``) returns; the
    FMU copies it into the field (our FMUs do so at once, inside the ``fmi2SetInteger`` call)."""
    return tuple(f"{MEMORY_PREFIX}{f.name}.{part}" for part in MEMORY_PARTS)


def split_address(address: int) -> tuple[int, int]:
    """(lo, hi): a 64-bit address as two signed 32-bit FMI Integers (two's complement)."""
    lo, hi = address & 0xFFFFFFFF, (address >> 32) & 0xFFFFFFFF
    return (lo - (1 << 32) if lo >= 1 << 31 else lo, hi - (1 << 32) if hi >= 1 << 31 else hi)


def join_address(lo: int, hi: int) -> int:
    """The address from its two FMI Integers (inverse of :func:`split_address`)."""
    return (int(lo) & 0xFFFFFFFF) | ((int(hi) & 0xFFFFFFFF) << 32)


# --- parameter bounds (our units' VendorAnnotations) ---------------------------------------------
# A unit of ours declares the interval a numeric parameter must lie in, in interval notation:
# "(0, inf)" is > 0, "[0, inf)" >= 0, "[0, 0.5)" 0 <= x < 0.5 (model description:
# VendorAnnotations/Tool[@name="undex-cosim"]/Unit/Parameter/@bounds). The unit checks it when it
# builds its solver and the master checks a case's values against it before anything runs; both
# call :func:`bounds_problem`, so the two messages agree.

def parse_bounds(bounds: str) -> tuple[float, bool, float, bool]:
    """(low, low_closed, high, high_closed) of ``bounds`` ("(0, inf)", "[0, 0.5)", ...);
    ValueError if it is not an interval."""
    text = bounds.strip()
    try:
        lo, hi = (float(x) for x in text[1:-1].split(","))
    except ValueError:
        raise ValueError(f"bounds: expected an interval such as '(0, inf)', got {bounds!r}") from None
    if text[0] not in "([" or text[-1] not in ")]" or not lo <= hi:
        raise ValueError(f"bounds: expected an interval such as '(0, inf)', got {bounds!r}")
    return lo, text[0] == "[", hi, text[-1] == "]"


def bounds_problem(value: float, bounds: str) -> str | None:
    """None if the finite ``value`` lies within ``bounds`` (or ``bounds`` is ""), else what was
    expected, e.g. "expected a finite number > 0, got -1.0"."""
    if not bounds:
        return None
    lo, lo_in, hi, hi_in = parse_bounds(bounds)
    v = float(value)
    ok = (v == v and abs(v) != float("inf") and (v >= lo if lo_in else v > lo)
          and (v <= hi if hi_in else v < hi))
    if ok:
        return None
    if hi == float("inf"):
        want = f"{'>=' if lo_in else '>'} {lo:g}"
    elif lo == -float("inf"):
        want = f"{'<=' if hi_in else '<'} {hi:g}"
    else:
        want = f"in {bounds.strip()}"
    return f"expected a finite number {want}, got {value!r}"
