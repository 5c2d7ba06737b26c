"""Stress points of the SPH shell on the reference geometry (the particles are the mesh nodes).

Every geometric quantity comes from the mesh (fmus/geometry/mesh.py SurfaceMesh): each cell
(m, 4) (a triangle repeats its last node) is the triangles (0,1,2) and (0,2,3) (right-hand rule:
area vectors point into the fluid). Stress-point layouts:
  "two_per_cell": one stress point at the centroid of each non-degenerate triangle (two per quad,
                  one per triangle cell, i.e. ~2 per particle) with weight = triangle area;
  "cell_centre":  one stress point per cell at its area-weighted centroid, weight = cell area
                  (the seed paper's layout; has checkerboard zero-energy modes unless hourglass
                  control is added).
"""
import numpy as np

LAYOUTS = ("two_per_cell", "cell_centre")


def cell_spacing(x, cells):
    """Mean length of the distinct edges of each cell (m,), m: the local particle spacing."""
    c = cells
    tri = c[:, 3] == c[:, 2]
    e = [np.linalg.norm(x[c[:, (i + 1) % 4]] - x[c[:, i]], axis=1) for i in range(4)]
    total = e[0] + e[1] + e[2] + e[3]
    return np.where(tri, (e[0] + e[1] + e[3]) / 3.0, total / 4.0)


def stress_points(mesh, layout):
    """Stress points of a layout on a SurfaceMesh: dict(x (k,3) m, normal (k,3) unit, weight (k,)
    m², cell (k,), spacing (k,) m). Normals are the unit normals of the owning cell
    (mesh.cell_normals(), which names a cell of zero area vector)."""
    if layout not in LAYOUTS:
        raise ValueError(f"stress_points: expected one of {LAYOUTS}, got {layout!r}")
    cell_n = mesh.cell_normals()
    h = cell_spacing(mesh.points, mesh.cells)
    m = mesh.n_cells
    if layout == "two_per_cell":
        a = np.linalg.norm(mesh.triangle_area_vectors(), axis=2)      # (m, 2)
        cen = mesh.triangle_centroids()
        has1 = a[:, 1] > 0.0
        cid = np.concatenate([np.arange(m), np.arange(m)[has1]])
        xs = np.concatenate([cen[:, 0], cen[has1, 1]])
        w = np.concatenate([a[:, 0], a[has1, 1]])
    else:
        cid = np.arange(m)
        xs = mesh.cell_centroids()
        w = mesh.cell_areas()
    return dict(x=xs, normal=cell_n[cid], weight=w, cell=cid, spacing=h[cid])
