"""Geometry convergence and timing study (not collected by pytest).

Run: python tests/benchmarks/bench_geometry.py
Prints area / enclosed-volume errors and observed orders for the sphere generators and
the capped cylinder, node-normal errors, cell quality, and generation/derived-array timings,
and the hull case's meshes (orchestrator/cases/hull_demo.toml: 201,136 and 49,434 nodes):
generation, every mesh check a run makes, the derived arrays (CPU time beside wall time).
"""

import time

import numpy as np

from fmus.geometry.checks import (check_closed, check_closed_oriented, check_manifold,
                                  check_oriented, check_outward)
from fmus.geometry.generators import capped_cylinder, cube_sphere, hull, hull_profile, icosphere


def quality(m):
    ar = m.cell_aspect_ratios()
    a = m.cell_areas()
    ang = np.degrees(m.cell_angles())
    return (f"AR {ar.min():.3f}..{ar.max():.3f}  area max/min {a.max() / a.min():.3f}  "
            f"area CV {a.std() / a.mean():.3f}  angles {np.nanmin(ang):.1f}..{np.nanmax(ang):.1f} deg")


def table(label, meshes, area, volume):
    print(f"\n{label}")
    print(f"{'nodes':>7} {'cells':>7} {'h':>9} {'area rel err':>13} {'order':>6} {'vol rel err':>13} {'order':>6} {'nrm err area':>12} {'nrm err max':>12}")
    prev = None
    for m in meshes:
        h = m.mean_edge_length()
        ea = (m.total_area() - area) / area
        ev = (m.signed_volume() - volume) / volume
        nn = m.node_normals()
        if label.startswith("sphere"):
            exact = m.points / np.linalg.norm(m.points, axis=1)[:, None]
        else:  # capped cylinder along x, centred at the origin, cylindrical part 1.2
            x = m.points[:, 0]
            exact = m.points.copy()
            exact[:, 0] = np.where(np.abs(x) <= 0.6, 0.0, x - np.sign(x) * 0.6)
            exact /= np.linalg.norm(exact, axis=1)[:, None]
        en = np.abs(nn - exact).max()
        em = np.abs(m.node_normals("max") - exact).max()
        if prev is None:
            oa = ov = float("nan")
        else:
            oa = np.log(abs(prev[1] / ea)) / np.log(prev[0] / h)
            ov = np.log(abs(prev[2] / ev)) / np.log(prev[0] / h)
        print(f"{m.n_points:7d} {m.n_cells:7d} {h:9.5f} {ea:13.4e} {oa:6.3f} {ev:13.4e} {ov:6.3f} {en:12.3e} {em:12.3e}")
        prev = (h, ea, ev)


def main():
    a = 1.0
    table("sphere, cube-sphere (quads), a = 1", [cube_sphere(a, n) for n in (4, 8, 16, 32, 64)],
          4 * np.pi * a**2, 4 / 3 * np.pi * a**3)
    table("sphere, icosphere (triangles), a = 1", [icosphere(a, k) for k in (1, 2, 3, 4, 5)],
          4 * np.pi * a**2, 4 / 3 * np.pi * a**3)
    L, r = 1.2, 0.1
    A = 2 * np.pi * r * L + 4 * np.pi * r**2
    V = np.pi * r**2 * L + 4 / 3 * np.pi * r**3
    table("capped cylinder L = 1.2, r = 0.1", [capped_cylinder(L, r, h) for h in (0.04, 0.02, 0.01, 0.005)], A, V)

    print("\ncapped cylinder quality")
    for h, nc in ((0.04, None), (0.021, None), (0.02, None), (0.024, 32), (0.01, None), (0.005, None)):
        m = capped_cylinder(L, r, h, n_circ=nc)
        print(f"h={h:<6} n_circ={nc!s:<5} nodes {m.n_points:6d} cells {m.n_cells:6d}  {quality(m)}")
    print("cube-sphere n=16  ", quality(cube_sphere(1, 16)))
    print("icosphere level 4 ", quality(icosphere(1, 4)))

    print("\ntimings (s)")
    for h in (0.024, 0.005):
        t0 = time.perf_counter()
        m = capped_cylinder(L, r, h, n_circ=32 if h == 0.024 else None)
        t1 = time.perf_counter()
        check_closed_oriented(m)
        t2 = time.perf_counter()
        m.cell_areas(), m.cell_centroids(), m.cell_normals(), m.node_areas(), m.node_normals(), m.edges()
        t3 = time.perf_counter()
        print(f"capped_cylinder {m.n_cells:6d} cells: generate+check {t1 - t0:.3f}, "
              f"check_closed_oriented {t2 - t1:.3f}, all derived arrays {t3 - t2:.3f}")

    hull_timings()


def hull_timings():
    """The hull case's two meshes: generation and the checks (CPU s; wall s in brackets)."""
    def timed(fn):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        return out, time.process_time() - c, time.perf_counter() - w

    _rho, V, A = hull_profile(60.0, 3.5, bow_length=7.0, stern_length=10.5)
    print("\nhull_demo meshes (60 m hull, radius 3.5 m), CPU s [wall s]")
    for h in (0.0825, 0.165):
        m, c0, w0 = timed(lambda: hull(60.0, 3.5, h, bow_length=7.0, stern_length=10.5))
        row = [f"h={h:<7} {m.n_points:7d} nodes: generate (with its closed/oriented check) {c0:.2f} [{w0:.2f}]"]
        for name, fn in (("check_manifold", check_manifold), ("check_oriented", check_oriented),
                         ("check_closed", check_closed), ("check_outward", check_outward),
                         ("check_closed_oriented", check_closed_oriented)):
            _, c, w = timed(lambda: fn(m))
            row.append(f"{name} {c:.2f} [{w:.2f}]")
        _, c, w = timed(lambda: (m.cell_areas(), m.cell_centroids(), m.cell_normals(),
                                 m.node_areas(), m.node_normals(), m.edges()))
        row.append(f"derived arrays {c:.2f} [{w:.2f}]")
        print(",\n    ".join(row))
        print(f"    area rel err {(m.total_area() - A) / A:.3e}, volume {(m.signed_volume() - V) / V:.3e}, "
              f"edges {m.edge_lengths().min() / h:.3f}..{m.edge_lengths().max() / h:.3f} h, "
              f"aspect ratio max {m.cell_aspect_ratios().max():.3f}")


if __name__ == "__main__":
    main()
