"""Fast fluid operator (fmus/daa_fluid/fast.py) against the dense bem.py operator on a small sphere.

Tolerances come from the convergence study in the FMM precision eps (216-panel cube-sphere, K = 16
modes = the groups n = 0..3; printed by tests/benchmarks/bench_fast_fluid.py --study): largest
eigenvalue error / lam_max 6.7e-5 (eps 1e-4), 2.7e-6 (1e-5), 4.3e-7 (1e-6), i.e. <= 0.3 eps/1e-5 at
eps = 1e-5; the tests use eps = 1e-5 and allow 10 eps = 1e-4 (ARPACK tol = 100 eps, GMRES rtol 10 eps).
"""
import numpy as np
import pytest

from fmus.daa_fluid import bem, fast
from fmus.daa_fluid.daa import DAAFluid
from fmus.wave.incident import IncidentWave
from fmus.geometry.generators import sphere

EPS = 1e-5
K = 16                     # sphere groups n = 0..3 (1 + 3 + 5 + 7 modes)


@pytest.fixture(scope="module")
def small_sphere():
    m = sphere(1.0, 216, kind="quad")
    G, H = bem.assemble_GH(m)
    dense = bem.added_mass_operator(m)
    red = fast.reduced_operator(m, modes=K, eps=EPS)
    return m, G, H, dense, red


def test_fmm_matvecs_match_dense_G_H(small_sphere):
    """G, H, G^T, H^T and L = H^-1 G applied by FMM + near correction equal the dense matrices' products
    to the FMM precision (relative l2 error <= 10 eps; the near field and self terms are the same code)."""
    m, G, H, _, _ = small_sphere
    op = fast.FastGH(m, eps=1e-7)
    q = np.random.default_rng(0).normal(size=m.n_cells)
    for name, ref, got in (("G", G @ q, op.G(q)), ("H", H @ q, op.H(q)),
                           ("G^T", G.T @ q, op.GT(q)), ("H^T", H.T @ q, op.HT(q))):
        assert np.linalg.norm(got - ref) / np.linalg.norm(ref) < 1e-6, name
    L = np.linalg.solve(H, G)
    assert np.linalg.norm(op.L(q) - L @ q) / np.linalg.norm(L @ q) < 1e-5
    assert np.linalg.norm(op.LT(q) - L.T @ q) / np.linalg.norm(L.T @ q) < 1e-5
    assert np.abs(op.h_rowsum() - H.sum(axis=1)).max() < 1e-5 * 4 * np.pi


def test_reduced_spectrum_matches_dense_and_sphere_law(small_sphere):
    """The K largest eigenvalues of L_s equal the dense ones to 10 eps of lam_max and keep the dense
    operator's distance to a/(n+1) (multiplicity 2n+1) to the same figures; Phi is A-orthonormal and
    S Phi = A Phi Lam holds against the dense S."""
    m, _, _, dense, red = small_sphere
    assert red.lam.shape == (K,) and red.Phi.shape == (m.n_cells, K)
    lam_d = dense.lam[-K:]
    assert np.abs(red.lam - lam_d).max() < 10 * EPS * lam_d.max()
    law = np.concatenate([np.full(2 * n + 1, 1.0 / (n + 1)) for n in range(4)])[::-1]   # ascending
    assert np.abs(np.abs(red.lam - law) - np.abs(lam_d - law)).max() < 10 * EPS
    A = red.A
    assert np.abs(red.Phi.T @ (A[:, None] * red.Phi) - np.eye(K)).max() < 1e-8
    resid = dense.S @ red.Phi - (A[:, None] * red.Phi) * red.lam
    assert np.abs(resid).max() < 10 * EPS * np.abs(dense.S @ red.Phi).max()


def test_rigid_added_masses_unchanged(small_sphere):
    """n_d^T S n_d from the K retained modes (sum_k lam_k (Phi_k^T A n_d)^2) equals the dense value to
    1e-4 (the translations are the n = 1 group, retained; the dense value itself is 1.24 % below 1/2 rho V
    at 216 panels, test_bem)."""
    m, _, _, dense, red = small_sphere
    n = m.cell_normals()
    md = np.einsum("id,ij,jd->d", n, dense.S, n)
    mr = np.sum(red.lam[:, None] * (red.Phi.T @ (red.A[:, None] * n)) ** 2, axis=0)
    assert np.abs(mr / md - 1).max() < 1e-4


@pytest.mark.parametrize("order", ["daa1", "daa2", "daa2d"])
def test_daa_on_reduced_basis_equals_dense_truncation(small_sphere, order):
    """daa.py integrates the K fast modes exactly as the K largest dense modes: a rigid-translation step
    response (wave far away) from the fast operator equals the one from the dense eigenbasis truncated to
    the same K modes to 1e-4 of peak (eigenvector error ~ eps). The truncation itself (complement at its
    plane-wave limit) is measured, not asserted: vs the full dense operator, over 300 steps of the same
    motion, 0.9-1.0 % of peak for daa1/daa2 and 5.6 % for daa2d (docs/bem.md §8)."""
    m, _, _, dense, red = small_sphere
    trunc = bem.BEMResult(dense.A, None, dense.lam[-K:], dense.Phi[:, -K:], dense.h_rowsum)
    wave = IncidentWave.plane([1.0, 0, 0], [-100.0, 0, 0], 1e6, 1e-4, c=1500.0, rho=1000.0)
    N = m.n_cells

    def run(op):
        f = DAAFluid(m, rho=1000.0, c=1500.0, order=order, wave=wave).assemble(operator=op).initialize(0.0)
        u, v, out = np.zeros((N, 3)), np.zeros((N, 3)), []
        for i in range(150):
            v[:, 0] = 0.2 if i >= 5 else 0.0
            f.step(i * 2e-6, 2e-6, u, v)
            u += v * 2e-6
            out.append(f.p_sca.copy())
        return np.array(out)

    a, b = run(trunc), run(red)
    assert np.abs(a).max() > 0
    assert np.abs(b - a).max() < 1e-4 * np.abs(a).max()


def test_bad_input_named():
    m = sphere(1.0, 96, kind="quad")
    with pytest.raises(ValueError, match="modes"):
        fast.reduced_operator(m, modes=m.n_cells, eps=1e-4)
    with pytest.raises(ValueError, match="normals"):
        fast.reduced_operator(m.flipped(), modes=4, eps=1e-4)
    with pytest.raises(ValueError, match="eps"):
        fast.FastGH(m, eps=0.0)


def test_cache_reuses_same_mesh_and_parameters(tmp_path):
    m = sphere(1.0, 96, kind="quad")
    a = fast.cached_reduced_operator(m, tmp_path, modes=4, eps=1e-4)
    assert len(list(tmp_path.glob("fast-*.npz"))) == 1
    b = fast.cached_reduced_operator(m, tmp_path, modes=4, eps=1e-4)
    assert "cached" in b.info and np.array_equal(a.Phi, b.Phi) and np.array_equal(a.lam, b.lam)
    c = fast.cached_reduced_operator(m, tmp_path, modes=5, eps=1e-4)
    assert c.lam.size == 5 and len(list(tmp_path.glob("fast-*.npz"))) == 2
