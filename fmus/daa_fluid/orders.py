"""The DAA orders as small strategy classes (equations: docs/daa.md §2-4; conventions: daa.py).

Each order turns the scattered normal input of a communication step into the scattered pressure:

* ``setup(basis)`` receives the fluid's modal.ModalBasis (None for pwa) once the operator is known;
* ``init_state(st, m)`` adds the order's state arrays to the fluid's state dict ``st`` (all state
  lives there, so ``DAAFluid.get_state``/``set_state`` cover it: the basis's incremental
  projections keep their records in ``st["proj"]``);
* ``advance(st, um, xim, h)`` integrates the state over the step's sub-steps, given u_s (m/s) and
  xi_s (m) at the sub-step midpoints (rows, time order) and the sub-step h (s); called only when
  ``integrates``;
* ``scattered(st, us, xis, dudt)`` the scattered pressure p_s (Pa) at the step end from the exact
  end values of u_s, xi_s (and, when ``needs_rate``, du_s/dt as the backward difference).

Fields are per panel (N,), modal vectors (K,) in the basis (modal.py). The orders read the fluid
(``self.f``) only for its public constants: rho, c, areas, curvature.
"""
from __future__ import annotations

import math
import weakref

import numpy as np
from scipy.linalg import expm

from ..wave.pwa import radiation_pressure

__all__ = ["ORDERS", "RENAMED", "order_class", "hkey"]

_BETA = 1.0
_RK4_STEP = 0.5        # local complement: RK4 steps with |eigenvalue| * step <= this (error ~ 3e-4 a step)
_THIN = 0.3            # largest fraction of panels off the common curvature for the thin B-flow form
_SHARED = weakref.WeakKeyDictionary()   # BEM operator -> cdaa2 set-up (CDAA2.setup)


def hkey(h):
    """A step rounded to 12 significant digits (round-off-level differences in the master's step are
    not worth a new coefficient set or a new O(N^3) B-flow matrix)."""
    return float(f"{h:.12g}")


class _Oscillator:
    """Exact step of y'' + 2 s y' + w^2 y = f0 + (f1 - f0) tau/h over [0, h], per mode (underdamped)."""

    def __init__(self, sigma, omega, h):
        wd = omega * np.sqrt(1.0 - (sigma / omega) ** 2)
        e = np.exp(-sigma * h)
        self.cos, self.sin = e * np.cos(wd * h), e * np.sin(wd * h) / wd
        self.sigma, self.w2, self.h = sigma, omega**2, h
        self._hw2, self._2sigma = h * self.w2, 2.0 * sigma

    def step(self, y, yd, f0, f1):
        g = (f1 - f0) / self._hw2                         # particular solution a + g tau
        a = (f0 - self._2sigma * g) / self.w2
        e1, ed1 = self._free(y - a, yd - g)
        return e1 + a + g * self.h, ed1 + g

    def step_constant(self, y, yd, f):
        """``step(y, yd, f, f)``, bit for bit for finite f (its g = 0 terms left out)."""
        a = f / self.w2
        e1, ed1 = self._free(y - a, yd)
        return e1 + a + 0.0, ed1 + 0.0

    def _free(self, e0, ed0):
        """The free oscillation over h from the deviation (e0, ed0) from the particular solution."""
        e1 = self.cos * e0 + self.sin * (ed0 + self.sigma * e0)
        ed1 = self.cos * ed0 - self.sin * (self.w2 * e0 + self.sigma * ed0)
        return e1, ed1


class Order:
    """Base: one DAA order bound to its ``DAAFluid`` (``self.f``) and, after ``setup``, to its modal
    basis (``self.basis``)."""
    name = ""
    needs_operator = True        # needs the BEM added-mass operator
    integrates = True            # has a state advanced by ``advance``
    needs_rate = False           # ``scattered`` takes du_s/dt
    matvecs = 2                  # dense N x N mat-vecs per sub-step (docs/daa.md §4.5)
    integrates_complement = False   # integrates a reduced operator's complement (local or lam_c; daa1, daa2)
    dashpot = True               # p_s holds rho c u_s with no delay (all but vma): its jumps are u_s's

    def __init__(self, fluid):
        self.f = fluid
        self.basis = None

    def setup(self, basis):
        """Called at the end of ``DAAFluid.assemble`` with its modal.ModalBasis (None without an
        operator); per-order caches reset."""
        self.basis = basis

    def init_state(self, st, m):
        pass

    def advance(self, st, um, xim, h):
        raise NotImplementedError

    def scattered(self, st, us, xis, dudt):
        raise NotImplementedError


class PWA(Order):
    """p_s = rho c u_s (docs/daa.md §2.1)."""
    name = "pwa"
    needs_operator = False
    integrates = False
    matvecs = 0

    def scattered(self, st, us, xis, dudt):
        return radiation_pressure(self.f.rho, self.f.c, us)


class VMA(Order):
    """p_s = rho L_s du_s/dt, du_s/dt the backward difference over the step (docs/daa.md §2.2)."""
    name = "vma"
    integrates = False
    needs_rate = True
    dashpot = False

    def scattered(self, st, us, xis, dudt):
        b = self.basis
        return self.f.rho * (b.Phi @ (b.lam * b.project(st["proj"], "dudt", dudt[None])[0]))


class _PsiOrder(Order):
    """Orders of the velocity form p_s = rho c u_s + psi with a modal state psi (daa1, daa2)."""

    def init_state(self, st, m):
        k = self.basis.size                                 # modes (N dense, K <= N reduced)
        st["y"] = np.zeros(k)                               # modal psi
        st["yd"] = np.zeros(k)                              # its rate
        st["pending"] = 0.0
        st["chi"] = np.zeros(m)                             # physical psi
        if self.integrates_complement and self.basis.local is not None:   # complement by the local inverse
            st["xl"], st["xdl"] = np.zeros(m), np.zeros(m)  # all modes under M = T A, physical
        elif self.integrates_complement and self.basis.lam_c is not None:   # complement at one lam_c (fast.py)
            st["yc"], st["ydc"] = np.zeros(k), np.zeros(k)  # the kept modes' part of it (subtracted)
            st["xc"], st["xdc"] = np.zeros(m), np.zeros(m)  # all modes at lam_c, physical

    def _integrate(self, st, keys, lam, tag, h, U):
        """Advance the state st[keys] of modes with eigenvalue(s) lam [m] over one sub-step h under the
        inputs U (rows in time order); ``tag`` keys the cached coefficients."""
        raise NotImplementedError

    def _integrate_local(self, st, loc, k, n, ru):
        """n RK4 steps k [s] of the complement's all-mode physical state st["xl"] (, st["xdl"]) under
        M = loc.M, forced by ru = rho c u^ (Pa)."""
        raise NotImplementedError

    def advance(self, st, um, xim, h):
        """The kept modes (modal, inputs projected); with a reduced operator also its complement
        (docs/bem.md §8): with its local inverse, the complement part x - Phi Phi^T A x of an all-mode
        physical state x under M = T A (RK4, ``_integrate_local``); with its lam_c, all modes at lam_c
        (physical, from um) minus the kept modes' lam_c part (modal, from the projected inputs)."""
        f, b, rec = self.f, self.basis, st["proj"]
        uh = b.project(rec, "u", um)
        self._integrate(st, ("y", "yd"), b.lam, "modes", h, uh)
        loc = b.local if self.integrates_complement else None
        if loc is not None:                                     # by RK4 (``_RK4_STEP``)
            # the eigenvalues of both orders' systems have modulus c mu <= c mu_max (daa2: c mu (-1 +- i sqrt 3) / 2)
            n = b.coefficients(("rk4", self.name), h, lambda: max(1, math.ceil(f.c * loc.mu_max * h / _RK4_STEP)))
            for j in range(um.shape[0]):
                self._integrate_local(st, loc, h / n, n, f.rho * f.c * um[j])
            x = st["xl"]
            st["chi"] = b.physical(rec, "chi", st["y"] - b.project(rec, "xl", x[None])[0]) + x
            return
        lc = b.lam_c                                            # O(N) a sub-step
        if lc is None:
            st["chi"] = b.physical(rec, "chi", st["y"])
            return
        self._integrate(st, ("yc", "ydc"), lc, "lam_c", h, uh)
        self._integrate(st, ("xc", "xdc"), lc, "lam_c", h, um)
        st["chi"] = b.physical(rec, "chi", st["y"] - st["yc"]) + st["xc"]

    def scattered(self, st, us, xis, dudt):
        f = self.f
        return f.rho * f.c * us + st["chi"]


class DAA1(_PsiOrder):
    """L psi' + c psi = -rho c^2 u_s (docs/daa.md §2.3, §4.3)."""
    name = "daa1"
    integrates_complement = True

    def _integrate_local(self, st, loc, k, n, ru):
        """n RK4 steps k of x' = -c M (x + rho c u^), ru = rho c u^ (Pa)."""
        c = self.f.c
        x = st["xl"]
        for _ in range(n):
            a1 = -c * loc.M(x + ru)
            a2 = -c * loc.M(x + 0.5 * k * a1 + ru)
            a3 = -c * loc.M(x + 0.5 * k * a2 + ru)
            a4 = -c * loc.M(x + k * a3 + ru)
            x = x + (k / 6.0) * (a1 + 2.0 * (a2 + a3) + a4)
        st["xl"] = x

    def _integrate(self, st, keys, lam, tag, h, U):
        """lam psi' + c psi = -rho c^2 u^ with u^ constant per sub-step: psi <- E psi - (1 - E) rho c u^."""
        f = self.f
        c = f.c
        E = self.basis.coefficients((self.name, tag), h, lambda: np.exp(-c * h / lam))
        y = st[keys[0]]
        for j in range(U.shape[0]):
            y = E * y - (1.0 - E) * (f.rho * c) * U[j]
        st[keys[0]] = y


def _osc(basis, c, h, beta):
    lam = basis.lam
    return basis.coefficients(("osc", beta), h,
                              lambda: _Oscillator(0.5 * c * beta / lam, c * math.sqrt(beta) / lam, h))


class DAA2(_PsiOrder):
    """The seed paper's eq. 20 (docs/daa.md §2.4): psi'' + c L^-1 psi' + c^2 L^-2 psi = -rho c^3 L^-2 u_s."""
    name = "daa2"
    integrates_complement = True

    def _integrate_local(self, st, loc, k, n, ru):
        """n RK4 steps k of x'' = -M (c x' + c^2 M (x + rho c u^)), ru = rho c u^ (Pa)."""
        c = self.f.c
        x, xd = st["xl"], st["xdl"]

        def acc(p, dp):
            return -loc.M(c * dp + (c * c) * loc.M(p + ru))
        for _ in range(n):
            a1 = acc(x, xd)
            d2 = xd + 0.5 * k * a1
            a2 = acc(x + 0.5 * k * xd, d2)
            d3 = xd + 0.5 * k * a2
            a3 = acc(x + 0.5 * k * d2, d3)
            d4 = xd + k * a3
            a4 = acc(x + k * d3, d4)
            x = x + (k / 6.0) * (xd + 2.0 * (d2 + d3) + d4)
            xd = xd + (k / 6.0) * (a1 + 2.0 * (a2 + a3) + a4)
        st["xl"], st["xdl"] = x, xd

    def _integrate(self, st, keys, lam, tag, h, U):
        """Modal oscillators psi'' + c/lam psi' + c^2/lam^2 psi = -rho c^3/lam^2 u^, exact for u^ constant
        per sub-step."""
        f = self.f
        c = f.c
        osc = self.basis.coefficients((self.name, tag), h, lambda: _Oscillator(0.5 * c / lam, c / lam, h))
        gain = self.basis.coefficients((self.name, tag, "gain"), h, lambda: -f.rho * c**3 / lam**2)
        F = gain * U
        y, yd = st[keys[0]], st[keys[1]]
        for j in range(U.shape[0]):
            y, yd = osc.step_constant(y, yd, F[j])
        st[keys[0]], st[keys[1]] = y, yd


class DAA2D(_PsiOrder):
    """DAA2 with the curvature in the damping term, beta = 1 (docs/daa.md §2.5, §4.4); formerly
    ``daa2c``: L p'' + c(beta + L K) p' + beta c^2 L^-1 p = rho c (L u'' + beta c u'). Velocity form
    p_s = rho c (u_s - c K xi_s) + chi with
    chi'' + c(beta L^-1 + K) chi' + beta c^2 L^-2 chi
         = rho c^3 (beta L^-1 + K) K u_s - beta rho c^3 L^-2 u_s + beta rho c^4 L^-2 K xi_s,
    integrated by the Strang splitting B(h/2) A(h) B(h/2) of ``advance``."""
    name = "daa2d"
    matvecs = 4

    def setup(self, basis):
        super().setup(basis)
        self._Q = None

    def scattered(self, st, us, xis, dudt):
        f = self.f
        return f.rho * f.c * (us - f.c * f.curvature * xis) + st["chi"]

    def _apply_B(self, yd, rh, length):
        """Exact B-flow over ``length`` on the modal chi': chi' <- r + exp(-c K length)(chi' - r), r^ = rh.

        Steady stepping (length equals the current sub-step h) uses the cached modal operator
        Q = Phi^T A exp(-c K h) Phi = I - D, built once per distinct h and applied as z - D z with the
        small correction D = Phi^T A diag(d) Phi, d = 1 - exp(-c kappa h) (||D||_2 <= max d), in single
        precision (relative error <= 6e-8 ||D|| in chi' per step; D z is itself O(c kappa h) smaller
        than z). Since Phi^T A Phi = I, D = d0 I + Phi_S^T A_S diag(d - d0)_S Phi_S with d0 the most
        common value of d and S the panels where d differs from it: when S is small (a body of
        mostly one curvature, such as the capped cylinder's tube) D is applied through
        the |S| x N rows Phi_S only (``_THIN`` of N at most), else as a dense N x N float32 matrix.
        Otherwise (first step) the physical route (Phi, scale, project: two double mat-vecs). The choice
        depends only on the state and the step, so a rollback repeats it exactly."""
        f = self.f
        if self._Q is not None and self._Q[0] == length:
            z = yd - rh
            return rh + z - self._apply_D(z)
        E = np.exp(-f.c * f.curvature * length)
        x = self.basis.Phi @ (yd - rh)
        return rh + self.basis.modal((E * x)[None])[0]

    def _apply_D(self, z):
        _, kind, *ops = self._Q
        if kind == "dense":
            return ops[0] @ z.astype(np.float32)
        d0, PhiS, w = ops
        return d0 * z + PhiS.T @ (w * (PhiS @ z.astype(np.float32)))

    def _ensure_Q(self, h):
        f, Phi = self.f, self.basis.Phi
        if self._Q is None or self._Q[0] != h:
            self._Q = None
            d = -np.expm1(-f.c * f.curvature * h)              # 1 - exp(-c kappa h), no cancellation
            vals, counts = np.unique(d, return_counts=True)
            d0 = float(vals[np.argmax(counts)])
            S = np.flatnonzero(np.abs(d - d0) > 1e-12 * d0)     # round-off-level differences are d0
            if S.size <= _THIN * d.size:
                PhiS = np.ascontiguousarray(Phi[S], dtype=np.float32)
                w = (f.areas[S] * (d[S] - d0)).astype(np.float32)
                self._Q = (h, "thin", d0, PhiS, w)
            else:
                B = Phi * (f.areas * d)[:, None]
                self._Q = (h, "dense", (B.T @ Phi).astype(np.float32))

    def advance(self, st, um, xim, h):
        """Strang splitting B(h/2) A(h) B(h/2) of the vector field (chi, chi') ->
        A: (chi', -c beta L^-1 chi' - beta c^2 L^-2 chi + f_A),
           f_A = beta rho c^3 L^-1 K u_s - beta rho c^3 L^-2 u_s + beta rho c^4 L^-2 K xi_s
               = Lam^-1 g1^ + Lam^-2 g2^,  g1 = beta rho c^3 K u_s,  g2 = beta rho c^3 (c K xi_s - u_s);
           with u_s = u_m constant and xi_s' = u_m over the sub-step, g1^ is constant and g2^ linear with
           slope c g1^ (both from the midpoint projections): modal oscillators, exact;
        B: (0, -c K (chi' - rho c^2 K u_s))  (diagonal in physical space, r = rho c^2 K u_m = g1/(beta c)
           of the sub-step it leads: chi' <- r + exp(-c kappa l)(chi' - r); chi unchanged).
        A + B is the full chi-equation. The trailing B(h/2) of a sub-step is merged with the leading B(h/2)
        of the next (state: A-advanced chi' plus ``pending`` = h/2), so each sub-step costs one B(h).
        The steady ramp of a body in uniform motion (chi = rho c^2 K xi_s - rho c u_s, chi' = rho c^2 K u_s,
        p_s = 0) is an exact trajectory of both parts, so the late-time state is exact for any h. In the
        energy norm E = 1/2 |chi'|_A^2 + 1/2 beta c^2 |L^-1 chi|_A^2 the free A-flow is dissipative and the
        free B-flow only shrinks the kinetic part (K >= 0): the homogeneous step is non-expansive for any h."""
        f, b, rec = self.f, self.basis, st["proj"]
        lam, c, beta = b.lam, f.c, _BETA
        osc = _osc(b, c, h, beta)
        k = um.shape[0]
        bc3 = beta * f.rho * c**3
        kap = f.curvature
        G1 = b.project(rec, "g1", bc3 * kap * um)               # g1^, g2^ at the midpoints
        G2 = b.project(rec, "g2", bc3 * (c * kap * xim - um))
        il = 1.0 / lam
        fm = il * G1 + il**2 * G2                                # f_A at the midpoints
        df = (0.5 * h * c) * il**2 * G1                          # half-step change of f_A
        R = G1 / (beta * c)
        y, yd, pending = st["y"], st["yd"], st["pending"]
        for j in range(k):
            length = hkey(pending + h / 2)
            if length == h:
                self._ensure_Q(h)
            yd = self._apply_B(yd, R[j], length)
            y, yd = osc.step(y, yd, fm[j] - df[j], fm[j] + df[j])
            pending = h / 2
        st["y"], st["yd"], st["pending"] = y, yd, pending
        st["chi"] = b.physical(rec, "chi", y)


class CDAA2(Order):
    """Curvature-corrected DAA2 exact on a sphere for n = 0 and n = 1 (docs/daa.md §2.6, §4.7):

        L p_s'' + c p_s' + c^2 N p_s = rho c (L u_s'' + c (I - L K) u_s'),   N = L^-1 - K,

    realised as an added mass rho L in series with a Kelvin-Voigt element (dashpot rho c, spring
    rho c^2 N): with x the added-mass element's displacement,
        p_s = rho L x'' = rho c (u_s - x') + rho c^2 N (xi_s - x).
    Passivity needs the spring A N >= 0; on a non-spherical body N may be indefinite, so the spring
    is replaced by its non-negative part N+ in the added-mass metric (``clipped`` reports what was
    removed). State: x and x' in the coordinates of the generalised eigenvectors V of
    (Phi^T A N Phi, Lam) (``setup``). Over a sub-step (u_s constant, xi_s linear with slope u_s) the
    deviation (e, w) = (x - xi_s, x' - u_s) obeys the autonomous system e' = w,
    w' = -c^2 mu+ e - c W^T Lam^-1 W w, advanced by its exact exponential (``_flow``): stable for any
    step, since the energy 1/2 |w|^2 + 1/2 c^2 sum mu+ e^2 of the exact flow can only decrease."""
    name = "cdaa2"
    matvecs = 8                  # two projections, the 2N x 2N flow (4), the output (two)

    def setup(self, basis):
        """The spring's generalised eigen-decomposition and the bases, once per operator, curvature and
        c (kept with the operator in ``_SHARED``, so fluids sharing one operator share it too)."""
        super().setup(basis)
        f = self.f
        key = (f.c, f.curvature.tobytes(), f.areas.tobytes())
        shared = _SHARED.setdefault(basis.operator, {})
        if key not in shared:
            shared.clear()
            shared[key] = self._decompose()
        self._shared = shared[key]
        for name in ("clipped", "mu", "omega", "W", "basis_in", "basis_v", "basis_n"):
            setattr(self, name, self._shared[name])

    def _decompose(self):
        f = self.f
        lam, Phi, c = self.basis.lam, self.basis.Phi, f.c
        AK = f.areas * f.curvature
        Khat = (Phi * AK[:, None]).T @ Phi                     # Phi^T A K Phi (N, N) 1/m
        r = 1.0 / np.sqrt(lam)
        Nt = -(r[:, None] * Khat * r[None, :])                 # Lam^-1/2 (Lam^-1 - Khat) Lam^-1/2
        Nt[np.diag_indices_from(Nt)] += 1.0 / lam**2
        Nt = 0.5 * (Nt + Nt.T)
        mu, W = np.linalg.eigh(Nt)                              # generalised eigenvalues [1/m^2]
        floor = -1e-9 * float(np.abs(mu).max())                 # round-off of the eigensolver
        neg = mu < floor
        out = {"clipped": {"modes": int(neg.sum()), "mu_min": float(mu.min()), "mu_max": float(mu.max())}}
        out["mu"] = np.maximum(mu, 0.0)
        out["omega"] = c * np.sqrt(out["mu"])                   # undamped frequencies [rad/s]
        out["W"] = W
        Psi = Phi * r[None, :] @ W                              # x_phys = Psi x_V
        Psi2 = Phi * np.sqrt(lam)[None, :] @ W                  # x_V = Psi2^T A x_phys; N+ Psi = Psi2 mu+
        out["basis_in"] = (Psi2, Psi2.astype(np.float32))
        out["basis_v"] = (Psi, Psi.astype(np.float32))
        out["basis_n"] = out["basis_in"]
        out["flows"] = {}
        return out

    def init_state(self, st, m):
        k = self.basis.size                                     # modes (N dense, K <= N reduced)
        st["y"] = np.zeros(k)                                   # x in V coordinates (m)
        st["yd"] = np.zeros(k)                                  # x' in V coordinates (m/s)
        st["xend"] = np.zeros(k)                                # xi_s^V at the end of the last sub-step
        st["pending"] = 0.0

    def _flow(self, h):
        """exp(h J) of the free deviation system in V coordinates, z = (e, w):
        e' = w, w' = -c^2 mu+ e - c W^T Lam^-1 W w; (2N, 2N), once per distinct h (scipy.linalg.expm)."""
        flows = self._shared["flows"]
        if h not in flows:
            if len(flows) >= 4:
                flows.clear()
            m = self.mu.size
            J = np.zeros((2 * m, 2 * m))
            J[:m, m:] = np.eye(m)
            J[m:, :m] = -np.diag(self.f.c**2 * self.mu)
            Dm = (self.W.T / self.basis.lam[None, :]) @ self.W
            J[m:, m:] = -self.f.c * 0.5 * (Dm + Dm.T)
            flows[h] = expm(h * J)
        return flows[h]

    def advance(self, st, um, xim, h):
        b, rec = self.basis, st["proj"]
        U = b.project(rec, "cdaa2-u", um, self.basis_in)        # u_s^V, xi_s^V at the midpoints
        X = b.project(rec, "cdaa2-xi", xim, self.basis_in)
        E = self._flow(h)
        m = U.shape[1]
        y, yd = st["y"], st["yd"]
        for j in range(um.shape[0]):
            z = E @ np.concatenate([y - (X[j] - 0.5 * h * U[j]), yd - U[j]])   # deviation: exact flow
            st["xend"] = X[j] + 0.5 * h * U[j]
            y, yd = z[:m] + st["xend"], z[m:] + U[j]
        st["y"], st["yd"] = y, yd

    def scattered(self, st, us, xis, dudt):
        """p_s = rho c (u_s - x') + rho c^2 N+ (xi_s - x): u_s the exact end value, the rest from the
        state (x', and xi_s - x at the end of the last sub-step)."""
        f, b, rec = self.f, self.basis, st["proj"]
        rc = f.rho * f.c
        v = b.physical(rec, "cdaa2-v", -rc * st["yd"], self.basis_v)
        k = b.physical(rec, "cdaa2-k", (rc * f.c) * self.mu * (st["xend"] - st["y"]), self.basis_n)
        return rc * us + v + k


_CLASSES = {cls.name: cls for cls in (PWA, VMA, DAA1, DAA2, CDAA2, DAA2D)}
ORDERS = tuple(_CLASSES)
#: names removed in 0.1 -> the current name (DAAFluid refuses them, naming it)
RENAMED = {"daa2c": "daa2d"}


def order_class(name):
    """The strategy class of an order name."""
    return _CLASSES[name]
