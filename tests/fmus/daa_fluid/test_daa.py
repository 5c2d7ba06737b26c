"""DAAFluid: rigid fixed / free sphere in a plane step wave, stability, rollback, cavitation, work."""

import numpy as np
import pytest
from scipy import signal

from fmus.daa_fluid.bem import added_mass_operator
from fmus.daa_fluid.daa import DAAFluid
from fmus.wave.incident import IncidentWave
from fmus.geometry.generators import sphere

RHO, C, P0 = 1000.0, 1500.0, 1.0e6
A_S = 1.0                                           # sphere radius, m
NU = 2                                              # n + 1 for the force-carrying mode n = 1
# modal transfer functions p_1/(rho c u_1) in sigma = s a/c (docs/daa.md §3.2), numerator, denominator
MODAL = {
    "exact": ([1, 1, 0], [1, 2, 2]),
    "pwa": ([1], [1]),
    "daa1": ([1, 0], [1, NU]),
    "daa2": ([1, NU, 0], [1, NU, NU * NU]),
    "daa2d": ([1, NU, 0], [1, NU + 1, NU * NU]),       # beta = 1
    "cdaa2": ([1, NU - 1, 0], [1, NU, NU * (NU - 1)]),  # n = 1: the exact impedance
}


def modal_force(order, tau):
    """Force on the fixed rigid sphere / (4 pi a^2 P0) predicted by the order's n = 1 modal ODE.

    Front first touches the sphere at tau = 0 (tau = c t/a); mu0 = max(1 - tau, -1) is the lit cap edge.
    Incident force pi a^2 P0 (1 - mu0^2); n = 1 component of the scattered normal velocity
    u_s1 = P0/(2 rho c) (1 - mu0^3); scattered force (4 pi/3) a^2 p_1 with p_1 from the modal ODE."""
    mu0 = np.maximum(1 - tau, -1)
    Fi = np.pi * P0 * (1 - mu0**2)
    us1 = P0 / 2 * (1 - mu0**3)                      # rho c u_s1
    _, p1, _ = signal.lsim(MODAL[order], us1, tau)
    return (Fi + 4 * np.pi / 3 * p1) / (4 * np.pi * P0)


def test_modal_exact_reduces_to_closed_form():
    # the exact n = 1 impedance must give F = 4 pi a^2 P0 e^-tau sin tau (docs/daa.md §7); lsim on a 1e-3
    # grid reproduces it to 3e-8 (measured)
    tau = np.linspace(0, 8, 8001)
    np.testing.assert_allclose(modal_force("exact", tau), np.exp(-tau) * np.sin(tau), atol=1e-6)


@pytest.fixture(scope="module")
def sphere600():
    m = sphere(A_S, 600, kind="quad")
    return m, added_mass_operator(m)


def step_wave():
    return IncidentWave.step([1.0, 0, 0], [-A_S, 0, 0], P0, c=C, rho=RHO)


def run_fixed(mesh, op, order, dt, tau_end):
    f = DAAFluid(mesh, rho=RHO, c=C, order=order, wave=step_wave())
    f.assemble(operator=op).initialize(0.0)
    z = np.zeros((mesh.n_cells, 3))
    T, F, t = [0.0], [0.0], 0.0
    for _ in range(int(round(tau_end * A_S / C / dt))):
        f.step(t, dt, z, z)
        t += dt
        T.append(t * C / A_S)
        F.append(-np.sum(f.p * f.areas * f.normals[:, 0]) / (4 * np.pi * A_S**2 * P0))
    return np.array(T), np.array(F)


@pytest.mark.slow
@pytest.mark.parametrize("order", ["pwa", "daa1", "daa2", "daa2d", "cdaa2"])
def test_fixed_rigid_sphere_step_wave(sphere600, order):
    """Peak force within 2 % of the order's own modal prediction and within that prediction's error of
    the exact 4 pi a^2 P0 e^-tau sin tau.

    Measured (600 quads, dt = 10 us = 0.015 a/c): peak vs modal -0.44 % (pwa), +0.76 % (daa1),
    +0.37 % (daa2), +0.49 % (daa2d); the modal peaks are 0.4167, 0.2988, 0.3390, 0.3143 against the exact
    0.3224 (docs/daa.md §7 lists the same). Max deviation over tau <= 4 is 0.019-0.020 (the front sweeping the
    discrete panels), bounded here at 0.03."""
    mesh, op = sphere600
    T, F = run_fixed(mesh, op, order, 10e-6, 4.0)
    tau = np.linspace(0, 4.0, 4001)
    pred = modal_force(order, tau)
    exact = np.exp(-tau) * np.sin(tau)
    assert F.max() == pytest.approx(pred.max(), rel=0.02)
    assert abs(F.max() - exact.max()) <= abs(pred.max() - exact.max()) + 0.02 * exact.max()
    assert np.abs(F - np.interp(T, tau, pred)).max() < 0.03


def run_free(mesh, op, order, rho_s, dt, tau_end, a=A_S, wave=None):
    """Rigid sphere (density rho_s, the mesh's volume) coupled in-process, staggered like the master:
    fluid step with the motion at t -> p(t+dt); V(t+dt) = V(t) + dt F(t+dt)/M."""
    wave = step_wave() if wave is None else wave
    f = DAAFluid(mesh, rho=RHO, c=C, order=order, wave=wave)
    f.assemble(operator=op).initialize(0.0)
    M = rho_s * mesh.signed_volume()
    An = f.areas[:, None] * f.normals
    X, V = np.zeros(3), np.zeros(3)
    vs, ps = [], []
    t = 0.0
    for _ in range(int(round(tau_end * a / C / dt))):
        u = np.broadcast_to(X, (mesh.n_cells, 3))
        v = np.broadcast_to(V, (mesh.n_cells, 3))
        f.step(t, dt, u, v)
        t += dt
        Vn = V + dt * (-(f.p @ An)) / M
        X = X + 0.5 * dt * (V + Vn)
        V = Vn
        vs.append(V[0])
        ps.append(np.abs(f.p_sca).max())
    return np.array(vs), np.array(ps), f


@pytest.mark.parametrize("order", ["daa1", "daa2", "daa2d"])
@pytest.mark.parametrize("ratio, dt_a, tau_end", [(1.0, 0.005, 8.0), (7.85, 0.01, 12.0)])
def test_free_rigid_sphere_late_velocity(sphere600, order, ratio, dt_a, tau_end):
    """Late-time velocity 3 P0 / [rho c (1 + 2 rho_s/rho)] within 1 %.

    Error budget measured (daa1, rho_s/rho = 7.85, dt = 0.005 a/c): 96 / 216 / 600 panels -> +1.19 % /
    +0.54 % / +0.25 %: the polyhedral body's added mass M_a/(rho V_h) = 0.520 / 0.509 / 0.503 instead of
    1/2. Plus the lag of the staggered step, O(rho c dt / ((rho_s + rho/2) a)). Measured at 600 panels:
    rho_s/rho = 1 (dt = 0.005 a/c): daa1 +0.21 %, daa2 +0.21 %, daa2d +0.33 %; rho_s/rho = 7.85
    (dt = 0.01 a/c): +0.24 %, +0.24 %, +0.35 %; first order in dt (daa1, ratio 1: +0.34 / +0.21 / +0.09 %
    at dt = 0.01 / 0.005 / 0.0025 a/c, daa2d +0.59 / +0.33 / +0.15 %). The velocity is converged (to 1e-4) by tau = 8 (ratio 1)
    and tau = 12 (ratio 7.85)."""
    mesh, op = sphere600
    vs, _, _ = run_free(mesh, op, order, ratio * RHO, dt_a * A_S / C, tau_end)
    v_inf = 3 * P0 / (RHO * C * (1 + 2 * ratio))
    assert vs[-1] == pytest.approx(v_inf, rel=0.01)


def cdaa2_impedance(n):
    """cdaa2's sphere impedance p_n/(rho c u_n) = (q^2 + n q)/(q^2 + (n + 1) q + n (n + 1)), q = s a/c
    (docs/daa.md §3.2): numerator, denominator in q."""
    return [1, n, 0], [1, n + 1, n * (n + 1)]


def test_cdaa2_impedance_is_exact_for_n0_and_n1():
    """The closed form equals the exact -k_n/k_n' for n = 0, 1 (docs/daa.md §3.1) identically, and
    not for n = 2 (checked on a grid of q, exact rational arithmetic up to round-off)."""
    q = np.linspace(0.01, 20, 500) * (1 + 0.3j)
    exact = {0: q / (q + 1), 1: q * (q + 1) / (q**2 + 2 * q + 2),
             2: q * (q**2 + 3 * q + 3) / (q**3 + 4 * q**2 + 9 * q + 9)}
    for n, ex in exact.items():
        num, den = cdaa2_impedance(n)
        z = np.polyval(num, q) / np.polyval(den, q)
        assert (np.abs(z - ex).max() < 1e-13) == (n < 2), n


def test_cdaa2_sphere_modes_match_closed_form(sphere600):
    """A step in wall velocity V sum_n P_n(cos theta), n = 0..4 (no incident wave): the P_n parts of the
    unit's scattered pressure (area-weighted least-squares fit on P_0..P_4) against the step responses
    of cdaa2's own modal impedances, tau = c t/a <= 2.5. The integrator is exact for the held input;
    what remains is the 600-panel sphere (its eigenvalues off a/(n + 1), the P_n not exactly discrete
    eigenvectors): measured max deviation 0.00002 / 0.0004 / 0.0013 / 0.0015 / 0.0005 rho c V for
    n = 0..4 (one mode at a time, tau <= 6; the largest by tau = 1.2); bound 0.005 rho c V (a 1 % error
    in the late-time added mass a/(n + 1) alone would show as more than that at n = 1)."""
    from numpy.polynomial import legendre
    mesh, op = sphere600
    quiet = IncidentWave.plane((1, 0, 0), (-10, 0, 0), P0=0.0, theta=np.inf, rho=RHO, c=C)
    f = DAAFluid(mesh, rho=RHO, c=C, order="cdaa2", wave=quiet).assemble(operator=op).initialize()
    mu = f.centroids[:, 0] / np.linalg.norm(f.centroids, axis=1)
    P = np.stack([legendre.legval(mu, [0] * n + [1]) for n in range(5)], axis=1)     # (m, 5)
    sw = np.sqrt(f.areas)[:, None]
    fit = np.linalg.pinv(sw * P) * sw[:, 0][None, :]         # area-weighted least squares, (5, m)
    vn = P.sum(axis=1)
    dt, steps = 0.01 * A_S / C, 250
    un, T, out = np.zeros(mesh.n_cells), [], []
    for k in range(steps):
        f.step_normal(k * dt, dt, un, vn)
        un = un + dt * vn
        T.append((k + 1) * dt * C / A_S)
        out.append(fit @ f.p_sca / (RHO * C))
    out = np.array(out)
    tt = np.concatenate([[0.0], T])
    for n in range(5):
        _, ref, _ = signal.lsim(cdaa2_impedance(n), np.ones_like(tt), tt)
        assert np.abs(out[:, n] - ref[1:]).max() < 0.005, n


@pytest.mark.slow
def test_cdaa2_translational_added_mass(sphere600):
    """Rigid sphere in uniform acceleration alpha (no incident wave): the late force is -M_a alpha with
    cdaa2's late-time impedance q/(n + 1) (docs/daa.md §3.2), i.e. rho a/2 per unit area for the n = 1
    mode: M_a = 2/3 pi rho a^3. The motion held over each communication step (docs/daa.md §4.2) lags
    the force by O(dt) for every order (measured -1.0 % per 0.01 a/c, identical for daa2), so the force
    is extrapolated from dt = 0.04 and 0.02 a/c (Richardson, first order). Against the discrete
    operator's own added mass e^T M_f e (the polyhedron) to 0.1 %, against 2/3 pi rho a^3 to 1 % (the
    600-panel polyhedron's is 0.45 % below). By tau = 8 the n = 1 transient (exp(-tau)) is 3e-4 of
    the force."""
    mesh, op = sphere600
    quiet = IncidentWave.plane((1, 0, 0), (-10, 0, 0), P0=0.0, theta=np.inf, rho=RHO, c=C)
    alpha, out = 100.0, []
    for dt_a in (0.04, 0.02):
        f = DAAFluid(mesh, rho=RHO, c=C, order="cdaa2", wave=quiet).assemble(operator=op).initialize()
        nx = f.normals[:, 0]
        dt = dt_a * A_S / C
        for k in range(int(round(8 / dt_a))):
            t = k * dt
            f.step_normal(t, dt, 0.5 * alpha * t**2 * nx, alpha * t * nx)
        out.append(np.sum(f.p * f.areas * nx) / alpha)
    M_a = 2 * out[1] - out[0]
    assert M_a == pytest.approx(nx @ (f.added_mass_matrix @ nx), rel=1e-3)
    assert M_a == pytest.approx(2 / 3 * np.pi * RHO * A_S**3, rel=0.01)


def free_sphere_exact(rho_s, tau):
    """Free rigid sphere (density rho_s) in the plane step wave P0 from the exact n = 1 impedance (which
    is cdaa2's): velocity V / (P0/(rho c)) and displacement X / (P0 a/(rho c^2)) along the wave at the
    dimensionless times tau = c t/a. Modal force F = 4/3 pi a^2 (p_inc,1 + p_s1) with the lit pole at
    mu = 1: p_inc,1 = 3/4 P0 (1 - mu0^2), u_i,1 = -P0/(2 rho c) (1 - mu0^3), mu0 = max(1 - tau, -1),
    u_s1 = -V - u_i,1 (the body's v_n = -V mu), p_s1 = rho c z_1 u_s1."""
    from scipy.integrate import solve_ivp
    Az, Bz, Cz, Dz = signal.tf2ss(*MODAL["exact"])
    m = rho_s * 4 / 3 * np.pi / (RHO * 4 / 3 * np.pi)     # M / (rho a^3 4/3 pi) in these units

    def rhs(t, y):
        xz, v = y[:2], y[2]
        mu0 = max(1 - t, -1.0)
        pinc1 = 0.75 * (1 - mu0**2)
        u = -v + 0.5 * (1 - mu0**3)
        p1 = (Cz @ xz)[0] + Dz[0, 0] * u
        return np.concatenate([Az @ xz + Bz[:, 0] * u, [(pinc1 + p1) / m, v]])
    sol = solve_ivp(rhs, (0, tau[-1]), np.zeros(4), t_eval=tau, rtol=1e-10, atol=1e-12, max_step=0.01)
    return sol.y[2], sol.y[3]


def test_cdaa2_free_rigid_sphere_motion_is_exact(sphere600):
    """Free rigid sphere, rho_s/rho = 1, plane step wave: velocity and displacement (the drift) against
    the exact n = 1 solution (``free_sphere_exact``), tau <= 6. The ODE reference reproduces the late
    velocity 3 P0/[rho c (1 + 2 rho_s/rho)] to 1e-6 at tau = 30 (asserted). Budget: the 600-panel body's added
    mass (+0.5 %) and the staggered lag (first order in dt); measured at dt = 0.005 a/c to tau = 8: max
    velocity error 0.37 % of the late velocity, displacement at tau = 8 +0.27 %; tested at dt = 0.01 a/c
    to tau = 6: 0.50 % and +0.50 %; bounds 1 %."""
    mesh, op = sphere600
    dt_a, tau_end = 0.01, 6.0
    vs, _, f = run_free(mesh, op, "cdaa2", RHO, dt_a * A_S / C, tau_end)
    tau = dt_a * np.arange(1, len(vs) + 1)
    V, X = free_sphere_exact(RHO, np.concatenate([tau, [30.0]]))
    v_inf = 3.0 / 3.0                                      # 3 / (1 + 2 rho_s/rho), units P0/(rho c)
    assert V[-1] == pytest.approx(v_inf, rel=1e-6)
    V, X = V[:-1], X[:-1]
    scale = P0 / (RHO * C)
    assert np.abs(vs / scale - V).max() < 0.01 * v_inf
    xs = np.cumsum(vs) * dt_a * A_S / C                    # the body displacement (rectangle rule)
    assert xs[-1] == pytest.approx(X[-1] * P0 * A_S / (RHO * C**2), rel=0.01)


@pytest.fixture(scope="module")
def sphere216():
    m = sphere(A_S, 216, kind="quad")
    return m, added_mass_operator(m)


@pytest.mark.parametrize("order", ["pwa", "daa2", "vma"])
def test_look_ahead_carries_the_front(sphere216, order):
    """p_instant (the terms of p that follow the incident field at the output time alone) and
    p_instant_next (the same one step ahead) on the fixed sphere under a step wave:

    * NaN ahead before the first step; each step's p_instant_next is the next step's p_instant
      bit for bit (the same integrals, by the same formula);
    * pwa on a wall at rest is p_instant exactly (p = p_inc - rho c u_i), vma's is p_inc alone;
    * the remainder p - p_instant is continuous: its largest change in one step is a small part of
      p's, which the front makes jump by up to 2 P0 on the panels it reaches (measured, daa2 at
      dt = 0.01 a/c: 1.5e-2 of p's largest change; bound 0.05). vma's scattered part is a backward
      difference of u_s, a spike where the front arrives, so only its p_inc is known ahead."""
    mesh, op = sphere216
    f = DAAFluid(mesh, rho=RHO, c=C, order=order, wave=step_wave())
    f.assemble(operator=op).initialize(0.0)
    assert np.isnan(f.p_instant_next).all()
    dt, z = 0.01 * A_S / C, np.zeros((mesh.n_cells, 3))
    p, r, ahead = [f.p.copy()], [f.p - f.p_instant], None
    for n in range(150):
        f.step(n * dt, dt, z, z)
        if ahead is not None:
            np.testing.assert_array_equal(f.p_instant, ahead)
        ahead = f.p_instant_next.copy()
        p.append(f.p.copy())
        r.append(f.p - f.p_instant)
    jump_p = np.abs(np.diff(p, axis=0)).max()
    jump_r = np.abs(np.diff(r, axis=0)).max()
    print(order, jump_p / P0, jump_r / P0, jump_r / jump_p)
    assert jump_p > P0                          # the front did arrive within the run
    if order == "pwa":
        np.testing.assert_allclose(f.p, f.p_instant, rtol=1e-12, atol=1e-9 * P0)
    elif order == "vma":
        np.testing.assert_array_equal(f.p_instant, f.p_inc)
    else:
        assert jump_r < 0.05 * jump_p
