"""Exact modal-series reference: a sphere in a plane acoustic wave (docs/verification.md §1).

Independent of the solvers (no code of ``fmus`` or ``orchestrator`` is used): the sphere of radius a
is either fixed and rigid, a free rigid body of mass M, or an evacuated elastic shell (thin
Kirchhoff-Love, optionally with rotary inertia, or Mindlin with transverse shear and rotary inertia).
The incident plane wave p_i = P0 f(t - (x + a)/c) travels along +x and touches the front pole
x = -a at t = 0 (f = e^{-t/theta} or the unit step, zero before arrival).

Frame and signs: polar angle theta_p measured from the front pole, mu = cos(theta_p) = -x/a; radial
displacement w and velocity outward (into the fluid); pressure positive in compression, acting on the
body as -p n. All fields are axisymmetric and expanded in Legendre polynomials P_n(mu), n = 0..N.

Per mode, in the Laplace variable s (q = s a / c):

* incident field  p_i,n = P0 F(s) (2n+1) e^{-q} i_n(q),  u_i,n = -P0 F(s)/(rho c) (2n+1) e^{-q} i_n'(q)
  (e^{q mu} = sum (2n+1) i_n(q) P_n(mu), i_n(q) = i^n j_n(-i q); u_i = p_i e.n/(rho c), e.n = -mu);
* fluid           p_s,n = rho c z_n(q) (s W_n - u_i,n), with z_n the EXACT outgoing-wave impedance
  z_n = -k_n(q)/k_n'(q) = -i h_n^(2)(k a)/h_n^(2)'(k a), k a = -i q, or the impedance of one DAA order
  on the sphere (``impedance``);
* body            W_n = -H_n(s) p_n with H_n = 0 (fixed), H_1 = 4 pi a^2/(3 M s^2) (free rigid body, its
  translation along the axis) or the shell's modal compliance (``ShellSpec``).

The time histories come from a Laplace-shifted FFT (s = gamma + i omega on a periodic grid of period
T_p = ``pad`` t_end, gamma = ln(1/eps)/T_p, so the wrap-around is e^{-gamma T_p} = eps of the signal).
The discontinuous part of the surface pressure, p_i (1 + mu) (the plane-wave-approximation pressure of
a rigid wall, exact at the arrival), and the local curved-wave part -mu (c/a) int e^{-c(t-t')/a} p_i dt'
are evaluated pointwise; only the continuous remainder goes through the Legendre and Fourier series,
so both converge without Gibbs ringing. Accuracy: see ``tests/test_sphere_exact.py`` (convergence in
N, the FFT step and the shift) and docs/verification.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre as npleg
from scipy.special import eval_legendre

__all__ = ["ORDERS", "Fluid", "Wave", "RigidBody", "ShellSpec", "impedance", "incident_coefficients", "solve", "modal_matrices",
           "shell_frequencies", "membrane_frequencies"]

#: impedances available: the exact one and every DAA order's closed form on the sphere (docs/daa.md §3.2)
ORDERS = ("exact", "pwa", "vma", "daa1", "daa2", "daa2d", "cdaa2")


@dataclass(frozen=True)
class Fluid:
    rho: float = 1000.0     # kg/m3
    c: float = 1500.0       # m/s


@dataclass(frozen=True)
class Wave:
    P0: float = 1.0e6       # Pa, peak
    theta: float = 1.0e-4   # s, decay constant; 0 = step wave


@dataclass(frozen=True)
class RigidBody:
    mass: float             # kg, free rigid sphere


@dataclass(frozen=True)
class ShellSpec:
    """Evacuated spherical shell. ``theory``: "thin" (Kirchhoff-Love: membrane + bending, the normal
    stays normal) or "mindlin" (independent rotation, transverse shear kappa_s G h). ``rotary``: factor
    alpha on the rotary inertia rho h^3/12 (0: none, the classical thin shell; 1: physical)."""
    E: float = 210e9
    nu: float = 0.3
    rho: float = 7850.0
    h: float = 0.01
    theory: str = "thin"
    rotary: float = 0.0
    kappa_s: float = 5.0 / 6.0
    bending: bool = True


def impedance(order, n, q):
    """z_n(q) = p_s,n / (rho c u_s,n) of mode n at q = s a/c (array), exact or of one DAA order.

    exact: -k_n/k_n' by the ratio recurrence R_n = k_{n+1}/k_n = 1/R_{n-1} + (2n+1)/q, R_0 = 1 + 1/q,
    z_n = 1/(R_n - n/q) (forward recurrence of the dominant k_n: stable, no overflow). The orders, with
    nu = n + 1: pwa 1, vma q/nu, daa1 q/(q+nu), daa2 q(q+nu)/(q^2+nu q+nu^2),
    daa2d q(q+nu)/(q^2+(nu+1)q+nu^2), cdaa2 (the curvature-corrected DAA2 of the literature)
    (q^2+nq)/(q^2+(n+1)q+n(n+1))."""
    q = np.asarray(q, complex)
    nu = n + 1
    if order == "exact":
        R = 1.0 + 1.0 / q
        for k in range(1, n + 1):
            R = 1.0 / R + (2 * k + 1) / q
        return 1.0 / (R - n / q)
    if order == "pwa":
        return np.ones_like(q)
    if order == "vma":
        return q / nu
    if order == "daa1":
        return q / (q + nu)
    if order == "daa2":
        return q * (q + nu) / (q * q + nu * q + nu * nu)
    if order == "daa2d":
        return q * (q + nu) / (q * q + (nu + 1) * q + nu * nu)
    if order == "cdaa2":
        return (q * q + n * q) / (q * q + (n + 1) * q + n * (n + 1))
    raise ValueError(f"order: expected one of {ORDERS}, got {order!r}")


def incident_coefficients(N, q):
    """e^{-q} i_n(q) and e^{-q} i_n'(q), n = 0..N (rows), for complex q with Re q > 0.

    Ratios r_n = i_n/i_{n-1} = 1/((2n+1)/q + r_{n+1}) by the backward continued fraction (Miller),
    started at n = N + 30 + max|q|; e^{-q} i_0 = (1 - e^{-2q})/(2q); i_0' = i_1,
    i_n' = i_{n-1} - (n+1) i_n/q."""
    q = np.asarray(q, complex)
    top = N + 30 + int(np.abs(q).max())
    r = np.zeros_like(q)
    ratios = []
    for k in range(top, 0, -1):
        r = 1.0 / ((2 * k + 1) / q + r)
        if k <= N + 1:
            ratios.append(r)
    ratios = ratios[::-1]                              # r_1 .. r_{N+1}
    i = np.empty((N + 2, len(q)), complex)
    i[0] = -np.expm1(-2 * q) / (2 * q)
    for k in range(1, N + 2):
        i[k] = i[k - 1] * ratios[k - 1]
    d = np.empty((N + 1, len(q)), complex)
    d[0] = i[1]
    n = np.arange(1, N + 1)[:, None]
    d[1:] = i[:-2] - (n + 1) * i[1:-1] / q
    return i[:N + 1], d


def _legendre_at(n, x, der=0):
    c = np.zeros(n + 1)
    c[n] = 1.0
    if der:
        c = npleg.legder(c, der)
    return npleg.legval(x, c)


def modal_matrices(n, a, shell: ShellSpec):
    """Stiffness K and mass M (per unit generalized amplitude) of shell mode n, DOFs (U, W[, Psi]):
    u_theta = U dP_n/dtheta, w = W P_n, rotation psi = Psi dP_n/dtheta (Mindlin; thin: psi = (U - W)/a).

    Strains (Love, sphere of radius a): eps_t = (U g' + W P)/a, eps_p = (U g cot + W P)/a,
    kappa_t = Psi g'/a, kappa_p = Psi g cot/a, gamma = (Psi - (U - W)/a) g, with g = dP_n/dtheta =
    -sin P_n'(mu), g' = mu P_n' - n(n+1) P_n, g cot = -mu P_n'. Energy density
    C/2 (eps_t^2 + eps_p^2 + 2 nu eps_t eps_p) + D/2 (same in kappa) + kappa_s G h/2 gamma^2,
    kinetic rho h/2 (u^2 + w^2) + rotary rho h^3/24 psi^2; integrands are polynomials in mu,
    integrated exactly by Gauss-Legendre. n = 0: the single DOF W."""
    E, nu_, rho, h = shell.E, shell.nu, shell.rho, shell.h
    C = E * h / (1 - nu_**2)
    D = E * h**3 / (12 * (1 - nu_**2)) if shell.bending else 0.0
    G = E / (2 * (1 + nu_))
    x, wq = npleg.leggauss(n + 4)
    wq = wq * 2 * np.pi * a * a                        # dA = 2 pi a^2 dmu
    P = _legendre_at(n, x)
    dP = _legendre_at(n, x, 1) if n > 0 else np.zeros_like(x)
    g2 = (1 - x * x) * dP**2                           # g^2
    gp = x * dP - n * (n + 1) * P                      # g'
    gc = -x * dP                                       # g cot
    mindlin = shell.theory == "mindlin"
    if shell.theory not in ("thin", "mindlin"):
        raise ValueError(f"theory: expected 'thin' or 'mindlin', got {shell.theory!r}")
    if n == 0:
        ndof = 1
    else:
        ndof = 3 if mindlin else 2
    iU, iW, iS = 0, (0 if n == 0 else 1), 2
    k = len(x)
    Bet, Bep = np.zeros((k, ndof)), np.zeros((k, ndof))
    Bkt, Bkp = np.zeros((k, ndof)), np.zeros((k, ndof))
    Bpsi = np.zeros(ndof)                              # psi / g as a function of the DOFs
    Bet[:, iW] = P / a
    Bep[:, iW] = P / a
    if n > 0:
        Bet[:, iU] = gp / a
        Bep[:, iU] = gc / a
        if mindlin:
            Bpsi[iS] = 1.0
        else:
            Bpsi[iU], Bpsi[iW] = 1.0 / a, -1.0 / a
        Bkt = np.outer(gp / a, Bpsi)
        Bkp = np.outer(gc / a, Bpsi)

    def quad(A, B, w=wq):
        return np.einsum("k,ki,kj->ij", w, A, B)

    K = C * (quad(Bet, Bet) + quad(Bep, Bep) + nu_ * (quad(Bet, Bep) + quad(Bep, Bet)))
    K += D * (quad(Bkt, Bkt) + quad(Bkp, Bkp) + nu_ * (quad(Bkt, Bkp) + quad(Bkp, Bkt)))
    M = np.zeros((ndof, ndof))
    M[iW, iW] = rho * h * np.sum(wq * P * P)
    if n > 0:
        G2 = np.sum(wq * g2)
        M[iU, iU] = rho * h * G2
        M += shell.rotary * rho * h**3 / 12 * G2 * np.outer(Bpsi, Bpsi)
        if mindlin:
            Bg = np.array([-1.0 / a, 1.0 / a, 1.0])
            K += shell.kappa_s * G * h * G2 * np.outer(Bg, Bg)
    return K, M


def shell_frequencies(n, a, shell: ShellSpec):
    """In-vacuo angular frequencies (rad/s) of shell mode n, ascending (rigid modes give 0)."""
    K, M = modal_matrices(n, a, shell)
    ev = np.linalg.eigvals(np.linalg.solve(M, K)).real
    return np.sqrt(np.clip(np.sort(ev), 0, None))


def membrane_frequencies(n, a, E, nu, rho):
    """Closed form of the membrane sphere (Baker 1961; Junger & Feit §7): Omega = omega a / c_p with
    c_p^2 = E/(rho (1 - nu^2)) solves Omega^4 - (1 + 3 nu + l) Omega^2 + (l - 2)(1 - nu^2) = 0,
    l = n(n + 1) (n = 0: the breathing Omega^2 = 2 (1 + nu) only). Returns omega (rad/s), ascending."""
    lam = n * (n + 1)
    cp = math.sqrt(E / (rho * (1 - nu**2)))
    if n == 0:
        return np.array([math.sqrt(2 * (1 + nu)) * cp / a])
    b = 1 + 3 * nu + lam
    d = math.sqrt(b * b - 4 * (lam - 2) * (1 - nu**2))
    return np.sqrt(np.array([(b - d) / 2, (b + d) / 2]).clip(0)) * cp / a


def _compliance(n, s, a, body):
    """H_n(s) = W_n / (-p_n) (m/Pa), plus the tangential and rotation amplitudes per W when a shell."""
    if body == "fixed":
        return np.zeros_like(s), None
    if isinstance(body, RigidBody):
        if n != 1:
            return np.zeros_like(s), None
        return 4 * np.pi * a * a / (3 * body.mass * s * s), None
    if isinstance(body, ShellSpec):
        K, M = modal_matrices(n, a, body)
        A = s[:, None, None] ** 2 * M + K              # (nf, ndof, ndof)
        rhs = np.zeros(K.shape[0])
        iW = 0 if n == 0 else 1
        rhs[iW] = 4 * np.pi * a * a / (2 * n + 1)      # generalized force of -p_n = 1
        X = np.linalg.solve(A, np.broadcast_to(rhs, (len(s), len(rhs)))[..., None])[..., 0]
        return X[:, iW], X
    raise ValueError("body: expected 'fixed', RigidBody or ShellSpec")


@dataclass
class Result:
    """Histories on t (s): p, w (angles, t) surface pressure (Pa) and radial displacement (m, outward)
    at the polar angles ``angles`` (deg, 0 = front pole); x, v (t,) centre-of-mass displacement (m)
    and velocity (m/s) along the wave direction +x; F (t,) fluid force on the body along +x (N)."""
    t: np.ndarray
    angles: np.ndarray
    p: np.ndarray
    w: np.ndarray
    x: np.ndarray
    v: np.ndarray
    F: np.ndarray


def solve(a, body="fixed", *, order="exact", fluid=Fluid(), wave=Wave(), angles=(0.0, 90.0, 180.0),
          t_end=None, N=60, dt=None, pad=8, eps=1e-8, filter_order=8):
    """Histories of the sphere of radius a (m) in the plane wave, on t = 0, dt, ..., t_end.

    body: "fixed" (rigid, held), ``RigidBody(mass)`` (free) or ``ShellSpec`` (evacuated shell).
    order: the fluid impedance, "exact" or a DAA order (``ORDERS``; "vma" has a Dirac pressure at the
    arrival of a discontinuous wave and is refused). N: highest Legendre mode. dt: output/FFT step
    (default a/(c N): the series resolves c/a N). pad: FFT period / t_end; eps: wrap-around level."""
    if order == "vma":
        raise ValueError("order 'vma': its pressure has a Dirac at the arrival of a discontinuous wave")
    rho, c = fluid.rho, fluid.c
    t_end = 6 * a / c if t_end is None else float(t_end)
    dt = a / (c * N) if dt is None else float(dt)
    Tp = pad * t_end
    M = int(2 ** math.ceil(math.log2(Tp / dt)))
    dt = Tp / M
    gamma = math.log(1 / eps) / Tp
    omega = 2 * np.pi * np.fft.rfftfreq(M, dt)
    s = gamma + 1j * omega
    q = s * a / c
    F = 1.0 / s if wave.theta == 0 else 1.0 / (s + 1.0 / wave.theta)
    I, Id = incident_coefficients(N, q)
    mu = np.cos(np.radians(np.asarray(angles, float)))
    zloc = 1.0 - 1.0 / (q + 1.0)                       # local curved-wave impedance (subtracted)
    rem_p = np.zeros((len(mu), len(s)), complex)       # continuous remainder of the surface pressure
    W_sum = np.zeros((len(mu), len(s)), complex)
    p1 = W1 = U1 = None
    for n in range(N + 1):
        pin = wave.P0 * F * (2 * n + 1) * I[n]
        uin = -wave.P0 * F / (rho * c) * (2 * n + 1) * Id[n]
        z = impedance(order, n, q)
        H, X = _compliance(n, s, a, body)
        pn = (pin - rho * c * z * uin) / (1.0 + rho * c * z * s * H)
        Wn = -H * pn
        Pn = eval_legendre(n, mu)
        sig = math.exp(-36.0 * (n / N) ** filter_order) if filter_order else 1.0
        rem_p += np.outer(sig * Pn, rho * c * (zloc - z) * uin + rho * c * z * s * Wn)
        W_sum += np.outer(Pn, Wn)
        if n == 1:
            p1, W1 = pn, Wn
            U1 = X[:, 0] * (-pn) if X is not None else Wn      # a rigid body translates: U = W
    # pointwise local part of the pressure: -mu (c/a)/(s + c/a) p_i(mu), its arrival delay e^{-q(1-mu)}
    loc = -mu[:, None] * (1.0 / (q + 1.0)) * wave.P0 * F * np.exp(-np.outer(1 - mu, q))
    nt = int(round(t_end / dt)) + 1
    t = np.arange(nt) * dt
    back = np.exp(gamma * t)

    def inv(X):
        return np.fft.irfft(X, n=M, axis=-1)[..., :nt] / dt * back

    ta = a * (1 - mu)[:, None] / c
    tau = t[None, :] - ta
    f = np.where(tau >= 0, 1.0 if wave.theta == 0 else np.exp(-np.clip(tau, 0, None) / max(wave.theta, 1e-300)), 0.0)
    p = wave.P0 * f * (1 + mu)[:, None] + inv(rem_p + loc)
    w = inv(W_sum)
    xcm = -(W1 + 2 * U1) / 3.0                           # along +x = -e_mu
    return Result(t=t, angles=np.asarray(angles, float), p=p, w=w, x=inv(xcm), v=inv(s * xcm),
                  F=inv(p1) * 4 * np.pi * a * a / 3.0)
