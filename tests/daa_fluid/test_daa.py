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
    "daa2c": ([1, NU, 0], [1, NU + 1, NU * NU]),       # beta = 1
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


@pytest.mark.parametrize("order", ["pwa", "daa1", "daa2", "daa2c"])
def test_fixed_rigid_sphere_step_wave(sphere600, order):
    """Peak force within 2 % of the order's own modal prediction and within that prediction's error of
    the exact 4 pi a^2 P0 e^-tau sin tau.

    Measured (600 quads, dt = 10 us = 0.015 a/c): peak vs modal -0.44 % (pwa), +0.76 % (daa1),
    +0.37 % (daa2), +0.49 % (daa2c); the modal peaks are 0.4167, 0.2988, 0.3390, 0.3143 against the exact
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


@pytest.mark.parametrize("order", ["daa1", "daa2", "daa2c"])
@pytest.mark.parametrize("ratio, dt_a, tau_end", [(1.0, 0.005, 8.0), (7.85, 0.01, 12.0)])
def test_free_rigid_sphere_late_velocity(sphere600, order, ratio, dt_a, tau_end):
    """Late-time velocity 3 P0 / [rho c (1 + 2 rho_s/rho)] within 1 %.

    Error budget measured (daa1, rho_s/rho = 7.85, dt = 0.005 a/c): 96 / 216 / 600 panels -> +1.19 % /
    +0.54 % / +0.25 %: the polyhedral body's added mass M_a/(rho V_h) = 0.520 / 0.509 / 0.503 instead of
    1/2. Plus the lag of the staggered step, O(rho c dt / ((rho_s + rho/2) a)). Measured at 600 panels:
    rho_s/rho = 1 (dt = 0.005 a/c): daa1 +0.21 %, daa2 +0.21 %, daa2c +0.33 %; rho_s/rho = 7.85
    (dt = 0.01 a/c): +0.24 %, +0.24 %, +0.35 %; first order in dt (daa1, ratio 1: +0.34 / +0.21 / +0.09 %
    at dt = 0.01 / 0.005 / 0.0025 a/c, daa2c +0.59 / +0.33 / +0.15 %). The velocity is converged (to 1e-4) by tau = 8 (ratio 1)
    and tau = 12 (ratio 7.85)."""
    mesh, op = sphere600
    vs, _, _ = run_free(mesh, op, order, ratio * RHO, dt_a * A_S / C, tau_end)
    v_inf = 3 * P0 / (RHO * C * (1 + 2 * ratio))
    assert vs[-1] == pytest.approx(v_inf, rel=0.01)
