"""BEM operator: self-terms, sphere modal spectrum and added mass, orientation checks."""
import functools

import numpy as np
import pytest

from fmus.daa_fluid.bem import added_mass_operator, polygon_inverse_r_integral
from fmus.daa_fluid.curvature import mean_curvature
from fmus.daa_fluid.daa import DAAFluid
from fmus.wave.incident import IncidentWave
from fmus.geometry.generators import capped_cylinder, plate, sphere


def test_self_term_exact_for_square_and_triangle():
    # int over the unit square from its centre = 4 asinh(1); equilateral triangle of side s from its
    # centroid = 6 r asinh(sqrt 3), r = s/(2 sqrt 3) the inradius (closed forms; round-off only)
    sq = np.array([[[-.5, -.5, 0], [.5, -.5, 0], [.5, .5, 0], [-.5, .5, 0]]])
    assert polygon_inverse_r_integral(sq, np.zeros((1, 3)), np.array([[0, 0, 1.0]]))[0] == pytest.approx(
        4 * np.arcsinh(1.0), rel=1e-13)
    s = 0.3
    tri = np.array([[[0, 0, 0], [s, 0, 0], [s / 2, s * np.sqrt(3) / 2, 0], [s / 2, s * np.sqrt(3) / 2, 0]]])
    g = tri[0, :3].mean(axis=0)[None]
    r = s / (2 * np.sqrt(3))
    assert polygon_inverse_r_integral(tri, g, np.array([[0, 0, 1.0]]))[0] == pytest.approx(
        6 * r * np.arcsinh(np.sqrt(3)), rel=1e-13)


@functools.lru_cache(maxsize=None)
def _sphere_operator(target):
    """(mesh, added-mass operator) of the quad sphere of about ``target`` panels, built once."""
    m = sphere(1.0, target, kind="quad")
    return m, added_mass_operator(m)


@pytest.fixture(scope="module")
def sphere_operators():
    return [_sphere_operator(target) for target in (216, 600, 1350)]


@pytest.mark.slow
def test_sphere_spectrum_and_added_mass_converge(sphere_operators):
    """Eigenvalues of L -> a/(n+1) with multiplicity 2n+1; rigid added mass -> 1/2 rho V.

    Measured (cube-sphere, a = 1): panels 216 / 600 / 1350 -> rigid-mass error -1.24e-2 / -4.47e-3 /
    -1.84e-3 (observed order in h 2.0, 2.2; 2400 panels: -9.2e-4, order 2.4); worst eigenvalue error of
    the groups n = 0..3: 1.05e-2 / 3.4e-3 / 1.6e-3. Tolerances: 2 % rigid mass at ~1300 panels (task),
    0.5 % per eigenvalue at 1350 (3x the measured 1.6e-3), order >= 1.5 (flat panels are first order at
    worst; measured 2)."""
    errs, hs = [], []
    for m, op in sphere_operators:
        n = m.cell_normals()
        m_rigid = np.einsum("id,ij,jd->d", n, op.S, n) / (2 / 3 * np.pi)      # / (1/2 (4/3) pi a^3)
        errs.append(np.abs(m_rigid - 1).max())
        hs.append(np.sqrt(4 * np.pi / m.n_cells))
        lam = op.lam[::-1]
        worst = max(np.abs(lam[k * k:(k + 1) ** 2] * (k + 1) - 1).max() for k in range(4))
        if m.n_cells > 1000:
            assert errs[-1] < 0.02
            assert worst < 5e-3
            # multiplicity 2n+1: group n (2n+1 values) stays far closer to a/(n+1) than to a/(n+2)
            for k in range(4):
                grp = lam[k * k:(k + 1) ** 2]
                assert np.all(np.abs(grp - 1 / (k + 1)) < 0.05 * (1 / (k + 1) - 1 / (k + 2)))
    order = np.log(errs[1] / errs[2]) / np.log(hs[1] / hs[2])
    order01 = np.log(errs[0] / errs[1]) / np.log(hs[0] / hs[1])
    assert errs[0] > errs[1] > errs[2]
    assert order > 1.5 and order01 > 1.5, (order01, order)


def test_operator_symmetric_and_closed_surface_identity():
    m, op = _sphere_operator(216)
    assert np.array_equal(op.S, op.S.T)
    # sum_j H_ij = 4 pi for outward normals; measured max relative deviation 1.09e-2 (median 1.8e-3) at
    # 216 warped quads, unchanged with near_level 4 (so from the warped panels, H_ii = 2 pi, not quadrature)
    assert np.abs(op.h_rowsum / (4 * np.pi) - 1).max() < 0.03
    assert np.all(op.lam > 0)
    np.testing.assert_allclose(op.Phi.T @ (op.A[:, None] * op.Phi), np.eye(m.n_cells), atol=1e-9)


def test_reversed_or_open_surface_raises():
    m = sphere(1.0, 96, kind="quad")
    with pytest.raises(ValueError, match="normals"):
        added_mass_operator(m.flipped())
    wave = IncidentWave.step([1, 0, 0], [-2, 0, 0], 1e5)
    with pytest.raises(ValueError, match="normals|orientation|reversed"):
        DAAFluid(m.flipped(), rho=1000.0, c=1500.0, wave=wave).assemble()
    with pytest.raises(ValueError, match="closed"):
        DAAFluid(plate(1.0, 1.0, 4, 4), rho=1000.0, c=1500.0, wave=wave).assemble()


def test_mean_curvature_sphere_and_capped_cylinder():
    # node-normal divergence estimate: sphere 1/a, cylinder 1/(2a), caps 1/a. Measured scatter on the
    # 1350-panel cube-sphere of radius 2: 0.442..0.515 (mean 0.5002); tube exactly 1/(2a) to round-off.
    k = mean_curvature(sphere(2.0, 1350, kind="quad"))
    assert k.mean() == pytest.approx(0.5, rel=2e-3)
    assert np.all(np.abs(k - 0.5) < 0.06)
    m = capped_cylinder(1.0, 0.1, 0.02)
    k = mean_curvature(m)
    x = m.cell_centroids()
    tube = np.abs(x[:, 0]) < 0.5 - 0.03            # axis along x, tube |x| < L/2 away from the seams
    np.testing.assert_allclose(k[tube], 5.0, rtol=1e-9)
    caps = np.abs(x[:, 0]) > 0.5 + 0.03
    # caps: area-weighted mean measured 10.27 / 10.035 / 10.011 for h = 0.04 / 0.02 / 0.01 (converging);
    # pointwise 8.4..11.3 at h = 0.02 (the valence-3 corners of the cube-face patch, not converging)
    A = m.cell_areas()
    assert (k[caps] * A[caps]).sum() / A[caps].sum() == pytest.approx(10.0, rel=1e-2)
    assert np.all(np.abs(k[caps] - 10.0) < 2.0)


def test_operator_cache_reuses_only_the_same_mesh(tmp_path):
    """cached_added_mass_operator: the stored operator is returned bit for bit; another mesh, a
    corrupted file or a truncated one is recomputed; the fluid gives the same pressures either way."""
    from fmus.daa_fluid.bem import cached_added_mass_operator
    m = sphere(1.0, 96)
    ref = added_mass_operator(m)
    first = cached_added_mass_operator(m, tmp_path)
    files = list(tmp_path.glob("bem-*.npz"))
    assert len(files) == 1
    again = cached_added_mass_operator(m, tmp_path)
    for k in ("A", "S", "lam", "Phi", "h_rowsum"):
        assert np.array_equal(getattr(first, k), getattr(ref, k))
        assert np.array_equal(getattr(again, k), getattr(ref, k))
    other = sphere(1.1, 96)                       # same topology, other points: a new entry
    assert not np.array_equal(cached_added_mass_operator(other, tmp_path).S, ref.S)
    assert len(list(tmp_path.glob("bem-*.npz"))) == 2
    size = files[0].stat().st_size                # a size cap keeps only the newest that fit
    cached_added_mass_operator(sphere(1.2, 96), tmp_path, max_total=int(1.5 * size))
    assert len(list(tmp_path.glob("bem-*.npz"))) == 1
    cached_added_mass_operator(m, tmp_path)
    files[0].write_bytes(files[0].read_bytes()[:1000])          # truncated: recomputed and rewritten
    assert np.array_equal(cached_added_mass_operator(m, tmp_path).Phi, ref.Phi)
    with np.load(files[0]) as z:
        assert np.array_equal(z["Phi"], ref.Phi)
    wave = IncidentWave.plane((1, 0, 0), (-1.05, 0, 0), 1e6, 1e-4, c=1500.0, rho=1000.0)
    p = []
    for cache in (None, tmp_path):
        f = DAAFluid(m, rho=1000.0, c=1500.0, wave=wave, operator_cache=cache)
        f.initialize(0.0)
        for k in range(20):
            f.step(k * 1e-5, 1e-5, np.zeros((m.n_cells, 3)), np.zeros((m.n_cells, 3)))
        p.append(f.p.copy())
    assert np.abs(p[0]).max() > 1e5 and np.array_equal(p[0], p[1])
