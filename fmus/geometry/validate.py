"""Checked input values, shared by the units and the master: numbers, 3-vectors, point sets, unit
normals and per-item fields.

Each check returns the value converted (a float, an int or a float64 array) or raises
:class:`InvalidValue` (a ValueError) whose message starts with the input's name,
``"<name>: expected ..., got ..."``; its ``problem`` is the message without the name (what a
case reader quotes after the file, table and key). SI units; vectors and points in the global
Cartesian frame; ``unit`` only names the unit in the message.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["InvalidValue", "finite", "positive", "non_negative", "count", "vec3", "direction",
           "points", "unit_normals", "field"]


class InvalidValue(ValueError):
    """A value out of its range or of the wrong shape: ``name`` and ``problem`` (the message
    without the name)."""

    def __init__(self, name: str, problem: str):
        super().__init__(f"{name}: {problem}")
        self.name, self.problem = name, problem


def _real(name, v, want):
    """v as a float (bools and strings refused: a TOML flag or text is no number)."""
    if isinstance(v, (bool, str, bytes)):
        raise InvalidValue(name, f"expected {want}, got {v!r}")
    try:
        return float(v)
    except (TypeError, ValueError):
        raise InvalidValue(name, f"expected {want}, got {v!r}") from None


def _in(unit):
    return f" ({unit})" if unit else ""


def finite(name, v, *, unit="") -> float:
    """A finite real number."""
    want = f"a finite number{_in(unit)}"
    x = _real(name, v, want)
    if not math.isfinite(x):
        raise InvalidValue(name, f"expected {want}, got {v!r}")
    return x


def positive(name, v, *, unit="", allow_inf=False) -> float:
    """A real number > 0, finite (or +inf with ``allow_inf``)."""
    if type(v) is float and v > 0.0 and (v < math.inf or allow_inf):
        return v                        # the common case, without building the message
    want = f"a {'' if allow_inf else 'finite '}number > 0{_in(unit)}"
    x = _real(name, v, want)
    if not (x > 0.0 and (math.isfinite(x) or (allow_inf and x == math.inf))):
        raise InvalidValue(name, f"expected {want}, got {v!r}")
    return x


def non_negative(name, v, *, unit="") -> float:
    """A finite real number >= 0."""
    want = f"a finite number >= 0{_in(unit)}"
    x = _real(name, v, want)
    if not (x >= 0.0 and math.isfinite(x)):
        raise InvalidValue(name, f"expected {want}, got {v!r}")
    return x


def count(name, n, minimum: int = 1) -> int:
    """A whole number >= ``minimum`` (an integral float is accepted)."""
    try:
        ok = not isinstance(n, (bool, str)) and int(n) == n and int(n) >= minimum
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise InvalidValue(name, f"expected an integer >= {minimum}, got {n!r}")
    return int(n)


def vec3(name, v, *, unit="") -> np.ndarray:
    """3 finite numbers (any array of 3 elements) as a (3,) array."""
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InvalidValue(name, f"expected 3 finite numbers{_in(unit)}, got {v!r}")
    return a


def direction(name, v) -> np.ndarray:
    """A non-zero 3-vector, normalised to unit length (3,)."""
    a = vec3(name, v)
    nrm = np.linalg.norm(a)
    if nrm == 0.0:
        raise InvalidValue(name, "expected a non-zero direction vector")
    return a / nrm


def points(name, x, *, min_count: int = 0) -> np.ndarray:
    """An (n, 3) array of finite positions (m), n >= ``min_count``."""
    try:
        x = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise InvalidValue(name, f"expected an (n, 3) array of positions in m, got {x!r}") from None
    if x.ndim != 2 or x.shape[1] != 3 or x.shape[0] < min_count:
        raise InvalidValue(name, f"expected an (n, 3) array of positions in m with n >= {min_count}, "
                                 f"got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise InvalidValue(name, "positions must be finite")
    return x


def unit_normals(name, n, count: int) -> np.ndarray:
    """A (count, 3) array of non-zero finite normals, each normalised to unit length."""
    n = np.asarray(n, dtype=float)
    if n.shape != (count, 3):
        raise InvalidValue(name, f"expected a ({count}, 3) array of unit normals, got shape {n.shape}")
    norm = np.linalg.norm(n, axis=1)
    bad = ~np.isfinite(norm) | (norm < 1e-12)
    if np.any(bad):
        raise InvalidValue(name, f"normal {int(np.flatnonzero(bad)[0])} is zero or not finite")
    return n / norm[:, None]


def field(name, a, shape: tuple, what: str = "values") -> np.ndarray:
    """A float64 array of ``shape`` with finite entries; ``what`` says what it holds (the message)."""
    a = np.asarray(a, dtype=float)
    if a.shape != tuple(shape):
        dims = ", ".join(map(str, shape)) + ("," if len(shape) == 1 else "")
        raise InvalidValue(name, f"expected a ({dims}) array of {what}, got shape {a.shape}")
    # a finite sum has finite terms (NaN and inf propagate); an overflowing one is looked at again
    if not (math.isfinite(a.sum()) or np.all(np.isfinite(a))):
        raise InvalidValue(name, "contains non-finite values")
    return a
