"""SPH shell benchmark: cost per particle-step, stable step vs membrane CFL, convergence studies.

    python tests/benchmarks/bench_shell.py [timing] [dt] [convergence] [cantilever] [fallback]

(default: timing dt). Prints tables; nothing is asserted. The convergence studies are the
evidence behind the tolerances of tests/sph_shell/*.py.
"""
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "fmus", "sph_shell"))

from fmus.geometry.generators import capped_cylinder, cube_sphere, plate  # noqa: E402
from fmus.sph_shell import SPHShell                                       # noqa: E402
from shell_cases import (cantilever_exact, cantilever_strip, linear_static,  # noqa: E402
                         lowest_omega, newton_path, pinched_hemisphere, plate_lambda11, relax,
                         ring_frequency,
                         scordelis_lo, section, sphere_breathing, ss_plate)


def _best_times(sh, n_steps, **step_kw):
    """Best of 3 wall times and best of 3 CPU times (s, all threads of the process) of n_steps
    sub-steps in one sub-cycled step (on a shared machine the CPU time is the steadier figure)."""
    dt = sh.safety * sh.stable_dt
    el = cpu = math.inf
    for _ in range(3):
        t0, c0 = time.perf_counter(), time.process_time()
        sh.step(sh.t, n_steps * dt, **step_kw)
        el, cpu = min(el, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    return el, cpu


def timing():
    """Cost per particle-step, elastic and elastoplastic (numba kernels on numba's default
    threads, their serial form below kernels.PARALLEL_MIN_PARTICLES; the first row's build includes loading
    the compiled kernels from the cache)."""
    print("== cost per step (steel plate, t = 10 mm, no loads; two_per_cell, support 2; "
          "plastic: sigma_y 250 MPa, H 1 GPa, 5 layers, stretched at 30 1/s, yielding) ==")
    print(f"{'particles':>9} {'stress pts':>10} {'nnz(N)':>9} {'build s':>8} {'ms/step':>8} "
          f"{'us/particle-step':>17} {'Mparticle-steps/s':>18} {'plastic ms/step':>16} "
          f"{'plastic Mp-s/s':>15} {'yielded':>8} {'CPU Mp-s/s':>11} {'plastic CPU Mp-s/s':>19}")
    for nx in (22, 45, 71, 100, 141):
        m = plate(1.0, 1.0, nx, nx)
        t0 = time.perf_counter()
        sh = SPHShell(m, section(t=0.01))
        tb = time.perf_counter() - t0
        sh.v[:, 2] = 1e-3 * np.sin(np.pi * (sh.X[:, 0] + 0.5))
        sh.step(0.0, sh.safety * sh.stable_dt)
        n_steps = max(20, int(1e6 / sh.n))
        el, ec = _best_times(sh, n_steps)
        sp = SPHShell(m, section(t=0.01, sigma_y=250e6, H=1e9))
        sp.v[:, 0] = 30.0 * sp.X[:, 0]                   # stretching at 30 1/s: yields
        sp.step(0.0, 1e-4)                               # into the plastic range (3e-3 strain)
        n_pl = max(10, n_steps // 4)
        ep, pc = _best_times(sp, n_pl)
        yielded = np.mean(sp.section_state["alpha"].max(axis=1) > 0)
        print(f"{sh.n:9d} {sh.n_stress:10d} {sh.Nop.nnz:9d} {tb:8.2f} {1e3 * el / n_steps:8.3f} "
              f"{1e6 * el / n_steps / sh.n:17.3f} {n_steps * sh.n / el / 1e6:18.3f} "
              f"{1e3 * ep / n_pl:16.3f} {n_pl * sp.n / ep / 1e6:15.3f} {100 * yielded:7.0f}% "
              f"{n_steps * sh.n / ec / 1e6:11.3f} {n_pl * sp.n / pc / 1e6:19.3f}")
    # the coupled use case: capped cylinder (bench_cylinder mesh), t = 5 mm, follower pressure
    sh = SPHShell(capped_cylinder(1.2, 0.1, 0.024, n_circ=32), section(t=0.005))
    n_steps = 300
    el, ec = _best_times(sh, n_steps, pressure=1e5 * np.ones(sh.n))
    print(f"capped cylinder with pressure: {sh.n} particles, {1e3 * el / n_steps:.3f} ms/step, "
          f"{n_steps * sh.n / el / 1e6:.3f} Mparticle-steps/s (CPU: {n_steps * sh.n / ec / 1e6:.3f})")


def fallback():
    """The numba kernels against their numpy/scipy form (kernels_numpy.py, used where numba is
    missing) on the capped cylinder under a follower pressure: wall and CPU time per step,
    elastic and elastoplastic (best of 3; CPU time is the fairer figure on a shared machine)."""
    from fmus.sph_shell import kernels_numpy
    from fmus.sph_shell import shell as shell_module

    print("== numba kernels vs numpy/scipy fallback (capped cylinder, t = 10 mm, pressure 1 MPa; "
          "plastic: sigma_y 200 MPa, H 1 GPa, 5 layers) ==")
    numba_kernels = shell_module.kernels
    mesh = capped_cylinder(1.2, 0.1, 0.024, n_circ=32)
    for plastic in (False, True):
        for kernels in (numba_kernels, kernels_numpy):
            shell_module.kernels = kernels
            kw = dict(sigma_y=2e8, H=1e9) if plastic else {}
            sh = SPHShell(mesh, section(t=0.01, **kw))
            p = 1e6 * (1.0 + np.sin(np.arange(sh.n)))
            h = sh.safety * sh.stable_dt
            sh.step(0.0, h, pressure=p)                   # warm-up: kernels loaded
            wall = cpu = math.inf
            for _ in range(3):
                t0, c0 = time.perf_counter(), time.process_time()
                sh.step(sh.t, 20 * h, pressure=p)
                wall = min(wall, time.perf_counter() - t0)
                cpu = min(cpu, time.process_time() - c0)
            print(f"{kernels.BACKEND:>6} {'elastoplastic' if plastic else 'elastic':>13}: {sh.n} "
                  f"particles, wall {1e3 * wall / 20:.2f} ms/step, CPU {1e3 * cpu / 20:.2f} ms/step")
    shell_module.kernels = numba_kernels


def stable_dt():
    print("== stable step (from the linearised operator, Lanczos) vs membrane CFL h/c, "
          "c = sqrt(E/(rho(1-nu^2))) ==")
    c = math.sqrt(210e9 / (7850 * (1 - 0.09)))
    print(f"{'mesh':>24} {'t/h':>6} {'rot. factor':>11} {'dt_stable s':>12} {'dt/(h/c)':>9}")
    for name, mesh, t, kw in (
            ("plate 16x16", plate(1.0, 1.0, 16, 16), 0.01, {}),
            ("plate 32x32", plate(1.0, 1.0, 32, 32), 0.01, {}),
            ("plate 32x32 unscaled", plate(1.0, 1.0, 32, 32), 0.01, dict(rotary_scaling=1.0)),
            ("plate 32x32 cell_centre", plate(1.0, 1.0, 32, 32), 0.01,
             dict(stress_points="cell_centre", hourglass=0.05)),
            ("plate 64x64", plate(1.0, 1.0, 64, 64), 0.01, {}),
            ("cube-sphere n=12", cube_sphere(1.0, 12), 0.01, {})):
        sh = SPHShell(mesh, section(t=t), **kw)
        h = sh.spacing
        print(f"{name:>24} {t / h:6.3f} {sh.rotary_inertia_factor:11.2f} {sh.stable_dt:12.4e} "
              f"{sh.stable_dt / (h / c):9.3f}")


def convergence():
    print("== SS plate lambda11 (Mindlin 19.732, t/a = 0.01), dynamic, auto rotary scaling ==")
    for nx in (8, 16, 32, 64):
        lam, sh = plate_lambda11(nx)
        print(f"  nx {nx:3d}: {lam:.4f} ({100 * (lam / 19.732 - 1):+.2f} %), rot. factor {sh.rotary_inertia_factor:.1f}")
    print("== SS plate lambda11, linearised eigen-analysis, rotary inertia unscaled ==")
    D = 210e9 * 1e-6 / (12 * 0.91)
    for nx in (8, 16, 24):
        lam = lowest_omega(ss_plate(nx, rotary_scaling=1.0)) * math.sqrt(7850 * 0.01 / D)
        print(f"  nx {nx:3d}: {lam:.4f} ({100 * (lam / 19.732 - 1):+.2f} %)")
    print("== sphere breathing (1391.43 Hz) ==")
    for n in (4, 6, 8, 12):
        f, f0, sh, _, _ = sphere_breathing(n)
        print(f"  n {n:3d} ({sh.n} particles): {f:.2f} Hz ({100 * (f / f0 - 1):+.2f} %)")
    print("== ring modes (plane strain) ==")
    for nc in (16, 32, 64):
        for mode in (0, 2):
            f, f0, sh = ring_frequency(nc, mode, periods=2.2 if mode == 0 else 1.6)
            print(f"  n_circ {nc:3d} mode {mode}: {f:.3f} Hz vs {f0:.3f} ({100 * (f / f0 - 1):+.2f} %)")
    print("== Scordelis-Lo (0.3024), linearised direct solve ==")
    for sup in (2.0, 2.5, 3.0):
        for n in (8, 16, 24):
            sh, f, p = scordelis_lo(n, support=sup)
            w = -linear_static(sh, f)[p, 2]
            print(f"  support {sup}: n {n:3d}: {w:.4f} ({100 * (w / 0.3024 - 1):+.2f} %)")
    print("== pinched hemisphere, 18 deg hole (0.093), linearised direct solve ==")
    for sup, alpha in ((2.0, 0.0), (2.5, 0.0), (3.0, 0.0), (2.0, 0.1), (2.0, 0.2)):
        for n in (8, 16, 24, 32) if alpha else (8, 16, 24):
            sh, f, (a, b) = pinched_hemisphere(n, support=sup, shear_stabilization=alpha)
            u = linear_static(sh, f)
            print(f"  support {sup}, shear_stabilization {alpha}: n {n:3d}: {u[a, 0]:.4f} "
                  f"({100 * (u[a, 0] / 0.093 - 1):+.2f} %), {-u[b, 1]:.4f}")


def cantilever():
    print("== cantilever strip under end moment (Sze et al. 2004), static Newton path ==")
    for nx, ny in ((24, 2), (48, 4)):
        sh, m, tip = cantilever_strip(nx, ny)
        Mmax = 2 * np.pi * 100 / 12
        zero = np.zeros((sh.n, 3))
        try:
            out = newton_path(sh, lambda lam: (zero, lam * Mmax * m), [0.25, 0.5, 0.75, 1.0])
        except RuntimeError as err:
            print(f"  {nx}x{ny}: {err}")
            continue
        for ratio, (x, d, n_it) in out.items():
            u = (x - sh.X)[tip].mean(axis=0)
            ue, we = cantilever_exact(ratio)
            print(f"  {nx}x{ny} M/Mmax {ratio}: -u {-u[0]:.4f} ({ue:.4f}), w {u[2]:.4f} ({we:.4f}), "
                  f"|err|/|u| {100 * np.hypot(-u[0] - ue, u[2] - we) / np.hypot(ue, we):.2f} %")
    print("== cantilever strip under end moment (Sze et al. 2004), dynamic relaxation ==")
    for nx, ny in ((24, 2), (48, 4)):
        t0 = time.perf_counter()
        sh, m, tip = cantilever_strip(nx, ny)
        sh.damping = 2 * lowest_omega(sh)
        Mmax = 2 * np.pi * 100 / 12
        level = 0.0
        for target in (0.25, 0.5, 1.0):
            k = relax(sh, 200000, moments=target * Mmax * m, ramp=3000, tol=1e-8, start=level / target)
            level = target
            u = sh.u[tip].mean(axis=0)
            ue, we = cantilever_exact(target)
            print(f"  {nx}x{ny} M/Mmax {target}: -u {-u[0]:.3f} ({ue:.3f}), w {u[2]:.3f} ({we:.3f}), "
                  f"{k} steps, {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    parts = sys.argv[1:] or ["timing", "dt"]
    for p in parts:
        {"timing": timing, "dt": stable_dt, "convergence": convergence, "cantilever": cantilever,
         "fallback": fallback}[p]()
