"""Incident shock wave of an underwater explosion: pressure, fluid velocity and displacement fields.

Conventions: SI units, global Cartesian frame, pressure positive in compression, time t in s.
The incident field is the free-field wave *as if no body were present*.

Geometry (seed paper eqs. 15-17, docs/daa.md §5.2):

* plane front, unit propagation direction e, standoff point x0 where the front arrives at t0:
  arrival t_a(x) = t0 + e.(x - x0)/c (the paper's eq. 17 with e = (x0 - xs)/|x0 - xs|, the signed
  projection instead of |.| so that points behind the standoff point are reached earlier);
  p(x, t) = f(t - t_a(x)), fluid velocity u = p/(rho c) e (no afterflow).
* spherical front from the charge point xc, standoff point x0 (R_s = |x0 - xc|):
  R = |x - xc|, e_r = (x - xc)/R, t_a = t0 + (R - R_s)/c. Amplitude either acoustic spreading
  p = (R_s/R) f(t - t_a) (the paper's Q_x) or, for a charge, the similitude laws evaluated at R.
  Velocity (linear acoustics, from rho du/dt = -dp/dr): u = e_r [p/(rho c) + (1/(rho R)) int_{t_a}^t p dt'];
  the second term is the afterflow, identically zero before arrival.

Time history f(s), s = t - t_a (zero for s < 0):

* exponential  f = P0 exp(-s/theta)  (theta = inf gives the step wave P0 H(s));
* table        linear interpolation of (s_k, p_k), zero before s_0, last value held after s_last.
* geers_hunter the bubble of a charge (fmus/wave/bubble.py): the shock-wave phase's similitude
               profile, then the pressure and flow of the pulsating, rising bubble, all from its
               moving centre (``IncidentWave.geers_hunter``; ``bubble`` is the Bubble).

Free surface (optional): pressure-release plane through x_A with upward unit normal n (out of the water).
It is modelled by a negative image: p(x) = p_direct(x) - p_direct(x'), u(x) = u_direct(x) - M u_direct(x'),
with x' = x - 2((x - x_A).n) n the mirror point and M = I - 2 n n^T. For a spherical wave this is exactly
the negative image charge at the mirrored charge point (surface cutoff (R' - R)/c after the direct arrival).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..geometry import validate

__all__ = ["IncidentWave", "load_explosives", "similitude"]

_EXPLOSIVES_FILE = "explosives.json"


def load_explosives() -> dict:
    """Return the explosive table of ``explosives.json`` (constants in MPa, ms, kPa s, kJ/m2)."""
    with open(Path(__file__).with_name(_EXPLOSIVES_FILE), encoding="utf-8") as fh:
        return json.load(fh)["explosives"]


def similitude(explosive: str, W: float, R):
    """Similitude laws (docs/daa.md §5.1) for charge mass W [kg] at distance R [m] (scalar or array).

    Returns a dict with ``P_m`` [Pa], ``theta`` [s], ``I`` [Pa s], ``E`` [J/m2], arrays shaped like R.
    """
    table = load_explosives()
    if explosive not in table:
        raise ValueError(f"explosive: expected one of {sorted(table)}, got {explosive!r}")
    W = validate.positive("W", W, unit="kg")
    R = np.asarray(R, dtype=float)
    if np.any(~(R > 0.0)) or not np.all(np.isfinite(R)):
        raise ValueError("R: expected positive finite distances from the charge in m")
    k = table[explosive]
    w3 = W ** (1.0 / 3.0)
    Z = w3 / R
    return {
        "P_m": 1.0e6 * k["K1"] * Z ** k["A1"],
        "theta": 1.0e-3 * k["K2"] * w3 * Z ** k["A2"],
        "I": 1.0e3 * k["K3"] * w3 * Z ** k["A3"],
        "E": 1.0e3 * k["K4"] * w3 * Z ** k["A4"],
    }


def _points(x):
    """Points (m, 3) m; one point (3,) as (1, 3)."""
    x = np.asarray(x, dtype=float)
    return validate.points("x", x[None, :] if x.shape == (3,) else x)


class _Exponential:
    """f = P exp(-s/theta) for s >= 0 with per-point P, theta (theta = inf: step). Integrals from s = 0."""

    def __init__(self, P, theta):
        self.P, self.theta = P, theta

    def values(self, s, P, theta):
        return self.bind(P, theta).values(s)

    def bind(self, P, theta):
        """The history at fixed points of amplitude P and decay theta: ``values(s)`` (f, F1, F2)
        and ``first(s)`` (F1 alone), with what depends on the points only worked out once."""
        return _BoundExponential(P, theta)


class _BoundExponential:
    """_Exponential at fixed points: P (m,), theta (m,), and P theta kept."""

    def __init__(self, P, theta):
        self.P, self.theta = P, theta
        self.step = bool(np.all(np.isinf(theta)))
        self.Ptheta = None if self.step else P * theta
        # for ``first``: -(s/theta) = s/(-theta) and P theta (-expm1) = (-P theta) expm1 exactly
        self._neg_theta = -theta
        self._neg_Ptheta = None if self.step else -self.Ptheta

    def values(self, s):
        on = s >= 0.0
        sp = np.where(on, s, 0.0)
        P, theta = self.P, self.theta
        if self.step:
            f = P * np.ones_like(sp)
            F1 = P * sp
            F2 = 0.5 * P * sp**2
        else:
            x = sp / theta
            em1 = -np.expm1(-x)                     # 1 - exp(-s/theta), accurate for small s
            f = P * np.exp(-x)
            F1 = self.Ptheta * em1
            F2 = self.Ptheta * (sp - theta * em1)
        return np.where(on, f, 0.0), np.where(on, F1, 0.0), np.where(on, F2, 0.0)

    def first(self, s):
        """F1 = int_0^s f ds' alone (zero before arrival), as ``values(s)[1]`` bit for bit; ``s``
        (finite) is overwritten."""
        off = s < 0.0
        np.copyto(s, 0.0, where=off)
        if self.step:
            F1 = self.P * s
        else:
            F1 = np.divide(s, self._neg_theta, out=s)
            np.expm1(F1, out=F1)
            np.multiply(F1, self._neg_Ptheta, out=F1)
        np.copyto(F1, 0.0, where=off)
        return F1


class _Table:
    """Piecewise-linear f(s) through (s_k, p_k); zero for s < s_0; p_last held after s_last.

    F1 = int f ds and F2 = int F1 ds (from s_0) are exact for the piecewise-linear f."""

    def __init__(self, times, pressures):
        t = np.asarray(times, dtype=float)
        p = np.asarray(pressures, dtype=float)
        if t.ndim != 1 or t.size < 1 or p.shape != t.shape:
            raise ValueError("times, pressures: expected two 1-D arrays of the same non-zero length")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
            raise ValueError("times, pressures: expected finite values")
        if t[0] < 0.0 or np.any(np.diff(t) <= 0.0):
            raise ValueError("times: expected strictly increasing times after arrival, starting at >= 0 s")
        self.t, self.p = t, p
        h = np.diff(t)
        m = np.diff(p) / h if t.size > 1 else np.zeros(0)
        F1 = np.concatenate([[0.0], np.cumsum(0.5 * (p[:-1] + p[1:]) * h)])
        F2 = np.concatenate([[0.0], np.cumsum(F1[:-1] * h + p[:-1] * h**2 / 2 + m * h**3 / 6)])
        self.m, self.F1, self.F2 = np.concatenate([m, [0.0]]), F1, F2

    def values(self, s, P, theta):
        t = self.t
        k = np.clip(np.searchsorted(t, s, side="right") - 1, 0, t.size - 1)
        tau = s - t[k]
        pk, mk, F1k, F2k = self.p[k], self.m[k], self.F1[k], self.F2[k]
        f = pk + mk * tau
        F1 = F1k + pk * tau + mk * tau**2 / 2
        F2 = F2k + F1k * tau + pk * tau**2 / 2 + mk * tau**3 / 6
        on = s >= t[0]
        z = np.zeros_like(s)
        return P * np.where(on, f, z), P * np.where(on, F1, z), P * np.where(on, F2, z)

    def bind(self, P, theta):
        """The history at fixed points (``_Exponential.bind``'s interface)."""
        return _Bound(self, P, theta)


class _Bound:
    """A history's ``values(s, P, theta)`` at fixed P, theta: ``values(s)``, ``first(s)`` (F1)."""

    def __init__(self, history, P, theta):
        self.history, self.P, self.theta = history, P, theta

    def values(self, s):
        return self.history.values(s, self.P, self.theta)

    def first(self, s):
        return self.values(s)[1]


class IncidentWave:
    """Free-field incident wave. Build it with the class-method constructors, then sample it.

    Sampling methods take points x (m, 3) in m and a time t in s (a scalar, or one time per point):
    ``pressure`` (m,) Pa, ``velocity`` (m, 3) m/s, ``displacement`` (m, 3) m (time integral of velocity from
    before the arrival), ``arrival_time`` (m,) s, and ``cutoff_time`` (arrival of the free-surface image).
    """

    def __init__(self, *, front, history, c, rho, t0=0.0, direction=None, standoff_point=None,
                 charge_point=None, spreading="acoustic", similitude_law=None, afterflow=True,
                 free_surface=None):
        """Low-level constructor; prefer the class methods. ``spreading``: "acoustic" (R_s/R) or
        "similitude" (P_m(R), theta(R) of ``similitude_law = (explosive, W)``)."""
        if front not in ("plane", "spherical"):
            raise ValueError(f"front: expected 'plane' or 'spherical', got {front!r}")
        self.front = front
        self.history = history
        self.c = validate.positive("c", c)
        self.rho = validate.positive("rho", rho)
        self.t0 = float(t0)
        if not math.isfinite(self.t0):
            raise ValueError("t0: expected a finite arrival time at the standoff point")
        self.standoff_point = validate.vec3("standoff_point", standoff_point)
        if front == "plane":
            self.direction = validate.direction("direction", direction)
            self.charge_point = None
        else:
            self.charge_point = validate.vec3("charge_point", charge_point)
            self.R_s = float(np.linalg.norm(self.standoff_point - self.charge_point))
            if self.R_s == 0.0:
                raise ValueError("standoff_point: must differ from charge_point")
        if spreading not in ("acoustic", "similitude"):
            raise ValueError(f"spreading: expected 'acoustic' or 'similitude', got {spreading!r}")
        if spreading == "similitude" and (front != "spherical" or similitude_law is None):
            raise ValueError("spreading='similitude' needs a spherical front and similitude_law=(explosive, W)")
        self.spreading = spreading
        self.similitude_law = similitude_law
        self.afterflow = bool(afterflow) and front == "spherical"
        if free_surface is not None:
            try:
                xa, nu = free_surface
            except (TypeError, ValueError):
                raise ValueError("free_surface: expected (point, upward normal) or None") from None
            free_surface = (validate.vec3("free_surface point", xa), validate.direction("free_surface normal", nu))
        self.free_surface = free_surface
        self.bubble = None

    # ------------------------------------------------------------------ constructors
    @classmethod
    def plane(cls, direction, standoff_point, P0, theta, t0=0.0, c=1500.0, rho=1000.0, free_surface=None):
        """Plane exponential wave P0 exp(-(t - t_a)/theta), front moving along ``direction``, reaching
        ``standoff_point`` at ``t0``. P0 in Pa, theta in s (math.inf: step)."""
        hist = _Exponential(validate.finite("P0", P0), validate.positive("theta", theta, allow_inf=True))
        return cls(front="plane", history=hist, c=c, rho=rho, t0=t0, direction=direction,
                   standoff_point=standoff_point, free_surface=free_surface)

    @classmethod
    def step(cls, direction, standoff_point, P0, t0=0.0, c=1500.0, rho=1000.0, free_surface=None):
        """Plane step wave P0 H(t - t_a) (theta = inf)."""
        return cls.plane(direction, standoff_point, P0, math.inf, t0=t0, c=c, rho=rho,
                         free_surface=free_surface)

    @classmethod
    def spherical(cls, charge_point, standoff_point, P0, theta, t0=0.0, c=1500.0, rho=1000.0,
                  afterflow=True, free_surface=None):
        """Spherical exponential wave from ``charge_point``; P0 [Pa], theta [s] given at ``standoff_point``,
        amplitude spread as R_s/R; afterflow on by default."""
        hist = _Exponential(validate.finite("P0", P0), validate.positive("theta", theta, allow_inf=True))
        return cls(front="spherical", history=hist, c=c, rho=rho, t0=t0, charge_point=charge_point,
                   standoff_point=standoff_point, afterflow=afterflow, free_surface=free_surface)

    @classmethod
    def from_charge(cls, explosive, W, charge_point, standoff_point, front="spherical", t0=0.0,
                    c=1500.0, rho=1000.0, afterflow=True, free_surface=None):
        """Charge of mass W [kg] of ``explosive`` (a key of explosives.json) at ``charge_point``.

        Spherical front: P_m(R), theta(R) from the similitude laws at each point's own distance R.
        Plane front: the similitude values at the standoff distance, applied everywhere, the front moving
        along standoff_point - charge_point."""
        xc = validate.vec3("charge_point", charge_point)
        x0 = validate.vec3("standoff_point", standoff_point)
        Rs = float(np.linalg.norm(x0 - xc))
        if Rs == 0.0:
            raise ValueError("standoff_point: must differ from charge_point")
        sim = similitude(explosive, W, Rs)
        if front == "spherical":
            hist = _Exponential(float(sim["P_m"]), float(sim["theta"]))
            return cls(front="spherical", history=hist, c=c, rho=rho, t0=t0, charge_point=xc,
                       standoff_point=x0, spreading="similitude", similitude_law=(explosive, float(W)),
                       afterflow=afterflow, free_surface=free_surface)
        if front == "plane":
            hist = _Exponential(float(sim["P_m"]), float(sim["theta"]))
            return cls(front="plane", history=hist, c=c, rho=rho, t0=t0, direction=x0 - xc,
                       standoff_point=x0, free_surface=free_surface)
        raise ValueError(f"front: expected 'spherical' or 'plane', got {front!r}")

    @classmethod
    def geers_hunter(cls, explosive, W, charge_point, standoff_point, *, surface_point,
                     surface_normal, t0=0.0, c=1500.0, rho=1000.0, p_atm=101325.0, gravity=9.81,
                     drag=0.0, waves=True, free_surface=None):
        """Charge of W [kg] of ``explosive`` at ``charge_point`` with its bubble (Geers & Hunter
        2002, fmus/wave/bubble.py): the depth from the free-surface plane (``surface_point``,
        upward ``surface_normal``) whether or not ``free_surface`` images are on; the shock
        reaches ``standoff_point`` at ``t0``. ``drag``: the migration's drag coefficient C_D;
        ``waves = False``: the waveless (incompressible) oscillation phase."""
        from .bubble import Bubble

        b = Bubble(explosive, W, charge_point, surface_point=surface_point,
                   surface_normal=surface_normal, rho=rho, c=c, p_atm=p_atm, gravity=gravity,
                   drag=drag, waves=waves)
        w = cls(front="spherical", history=None, c=c, rho=rho, t0=t0, charge_point=charge_point,
                standoff_point=standoff_point, free_surface=free_surface)
        w.bubble = b
        w.t_detonation = w.t0 - (w.R_s - b.a_c) / w.c
        return w

    @classmethod
    def table(cls, times, pressures, direction=None, standoff_point=(0.0, 0.0, 0.0), charge_point=None,
              t0=0.0, c=1500.0, rho=1000.0, afterflow=True, free_surface=None):
        """User pressure history at the standoff point: ``times`` [s] after arrival, ``pressures`` [Pa],
        linear interpolation, zero before arrival. Plane if ``direction`` is given, spherical (R_s/R
        spreading) if ``charge_point`` is given."""
        hist = _Table(times, pressures)
        if (direction is None) == (charge_point is None):
            raise ValueError("direction, charge_point: give exactly one (plane or spherical front)")
        if direction is not None:
            return cls(front="plane", history=hist, c=c, rho=rho, t0=t0, direction=direction,
                       standoff_point=standoff_point, free_surface=free_surface)
        return cls(front="spherical", history=hist, c=c, rho=rho, t0=t0, charge_point=charge_point,
                   standoff_point=standoff_point, afterflow=afterflow, free_surface=free_surface)

    # ------------------------------------------------------------------ sampling
    def arrival_time(self, x):
        """Arrival time of the direct front at points x (m, 3) [s]."""
        x = _points(x)
        if self.front == "plane":
            return self.t0 + (x - self.standoff_point) @ self.direction / self.c
        R = np.linalg.norm(x - self.charge_point, axis=1)
        return self.t0 + (R - self.R_s) / self.c

    def cutoff_time(self, x):
        """Arrival time of the negative free-surface image at x [s] (inf without a free surface)."""
        x = _points(x)
        if self.free_surface is None:
            return np.full(x.shape[0], np.inf)
        return self.arrival_time(self._mirror(x))

    def pressure(self, x, t):
        """Incident pressure at points x (m, 3) and time t [Pa], including the free-surface image."""
        x = _points(x)
        p = self._direct(x, t)[0]
        if self.free_surface is not None:
            p = p - self._direct(self._mirror(x), t)[0]
        return p

    def velocity(self, x, t):
        """Incident fluid-particle velocity (m, 3) [m/s], with afterflow for spherical waves."""
        return self.sample(x, t)[1]

    def displacement(self, x, t):
        """Incident fluid-particle displacement (m, 3) [m]: time integral of ``velocity`` from before arrival."""
        return self.sample(x, t)[2]

    def sample(self, x, t):
        """(pressure, velocity, displacement) at once (cheaper than three calls)."""
        x = _points(x)
        p, u, d = self._direct(x, t)
        if self.free_surface is not None:
            pi, ui, di = self._direct(self._mirror(x), t)
            p, u, d = p - pi, u - self._reflect(ui), d - self._reflect(di)
        return p, u, d

    def normal_sampler(self, x, n):
        """Fast repeated sampling at fixed points: returns ``sample(t) -> (p, u.n, d.n)`` for points
        x (m, 3) and unit normals n (m, 3), equal to ``sample`` dotted with n; ``sample.impulse(t)``
        is the pressure's time integral int p dt up to t (Pa s), ``sample.integrals(t)`` that and d.n
        in one pass, ``sample.displacement(t)`` d.n alone. Arrival times, amplitudes, direction
        cosines (also of the free-surface image) and the histories' constant factors are computed
        once."""
        x = _points(x)
        n = np.asarray(n, dtype=float)
        if n.shape != x.shape:
            raise ValueError(f"n: expected normals of shape {x.shape}, got {n.shape}")
        if self.bubble is not None:
            return self._bubble_sampler(x, n)
        parts = []
        sources = [(x, 1.0, False)]
        if self.free_surface is not None:
            sources.append((self._mirror(x), -1.0, True))
        for xs, sign, mirrored in sources:
            P, th, e, R = self._amplitude(xs)
            if mirrored:
                e = self._reflect(np.asarray(e, dtype=float))
            en = np.einsum("id,id->i", e, n)
            after = self.afterflow and R is not None
            parts.append((self.arrival_time(xs), P, th, sign * en, sign, None if not after else R))
        rc, rho, hist = self.rho * self.c, self.rho, self.history
        parts = [(ta, hist.bind(P, th), en, sign, R) for ta, P, th, en, sign, R in parts]

        def sample(t):
            p = un = dn = 0.0
            for ta, h, en, sign, R in parts:
                f, F1, F2 = h.values(float(t) - ta)
                speed, disp = f / rc, F1 / rc
                if R is not None:
                    speed = speed + F1 / (rho * R)
                    disp = disp + F2 / (rho * R)
                p = p + sign * f
                un = un + en * speed
                dn = dn + en * disp
            return p, un, dn

        def displacement(t):
            """d.n alone (m), as ``sample(t)[2]`` (a plane front needs no pressure nor F2)."""
            dn = 0.0
            for ta, h, en, sign, R in parts:
                if R is None:
                    disp = h.first(float(t) - ta) / rc
                else:
                    _, F1, F2 = h.values(float(t) - ta)
                    disp = F1 / rc + F2 / (rho * R)
                dn = dn + en * disp
            return dn

        def impulse(t):
            """int p dt (Pa s) from before the arrival to t, at every point (exact)."""
            out = 0.0
            for ta, h, en, sign, R in parts:
                out = out + sign * h.first(float(t) - ta)
            return out

        def integrals(t):
            """(int p dt (Pa s), int u.n dt (m)) from before the arrival to t, at every point (exact;
            the second is ``sample``'s d.n)."""
            imp = dn = 0.0
            for ta, h, en, sign, R in parts:
                if R is None:
                    F1 = h.first(float(t) - ta)
                    disp = F1 / rc
                else:
                    _, F1, F2 = h.values(float(t) - ta)
                    disp = F1 / rc + F2 / (rho * R)
                imp = imp + sign * F1
                dn = dn + en * disp
            return imp, dn

        sample.displacement = displacement
        sample.impulse = impulse
        sample.integrals = integrals
        return sample

    def _bubble_sampler(self, x, n):
        """normal_sampler of a bubble's field: its centre moves, so every call samples anew."""
        sources = [(x, 1.0, None)]
        if self.free_surface is not None:
            sources.append((self._mirror(x), -1.0, True))

        def fields(t):
            out = []
            for xs, sign, mirrored in sources:
                p, u, d, I = self.bubble.field(xs, float(t) - self.t_detonation)
                if mirrored:
                    u, d = self._reflect(u), self._reflect(d)
                out.append((sign * p, sign * np.einsum("id,id->i", u, n),
                            sign * np.einsum("id,id->i", d, n), sign * I))
            return [sum(o[k] for o in out) for k in range(4)]

        def sample(t):
            return tuple(fields(t)[:3])

        def integrals(t):
            """(int p dt (Pa s), int u.n dt (m)) at every point: the bubble field's impulse and
            displacement."""
            f = fields(t)
            return f[3], f[2]

        sample.displacement = lambda t: fields(t)[2]
        sample.impulse = lambda t: fields(t)[3]
        sample.integrals = integrals
        return sample

    # ------------------------------------------------------------------ internals
    def _mirror(self, x):
        xa, nu = self.free_surface
        return x - 2.0 * ((x - xa) @ nu)[:, None] * nu[None, :]

    def _reflect(self, v):
        nu = self.free_surface[1]
        return v - 2.0 * (v @ nu)[:, None] * nu[None, :]

    def _amplitude(self, x):
        """Per-point (scale P, decay theta, direction e (m,3), distance R or None)."""
        m = x.shape[0]
        h = self.history
        if self.front == "plane":
            P = np.full(m, getattr(h, "P", 1.0))
            th = np.full(m, getattr(h, "theta", math.inf))
            return P, th, np.broadcast_to(self.direction, (m, 3)), None
        d = x - self.charge_point
        R = np.linalg.norm(d, axis=1)
        if np.any(R == 0.0):
            raise ValueError("x: a sample point coincides with the charge point")
        e = d / R[:, None]
        if self.spreading == "similitude":
            sim = similitude(self.similitude_law[0], self.similitude_law[1], R)
            return sim["P_m"], sim["theta"], e, R
        P = getattr(h, "P", 1.0) * self.R_s / R
        th = np.full(m, getattr(h, "theta", math.inf))
        return P, th, e, R

    def _direct(self, x, t):
        t = np.asarray(t, dtype=float)
        if t.ndim > 1 or (t.ndim == 1 and t.shape[0] != x.shape[0]):
            raise ValueError(f"t: expected a scalar time or one time per point, got shape {t.shape}")
        if self.bubble is not None:
            return self.bubble.field(x, t - self.t_detonation)[:3]
        P, th, e, R = self._amplitude(x)
        s = t - self.arrival_time(x)
        f, F1, F2 = self.history.bind(P, th).values(s)
        speed = f / (self.rho * self.c)
        disp = F1 / (self.rho * self.c)
        if self.afterflow and R is not None:
            speed = speed + F1 / (self.rho * R)          # afterflow (1/(rho R)) int p dt, zero before t_a
            disp = disp + F2 / (self.rho * R)
        return f, speed[:, None] * e, disp[:, None] * e

