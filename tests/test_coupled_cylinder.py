"""The paper's capped cylinder, SPH shell + DAA fluid FMUs coupled by the master.

The shipped cases (paper 5.1 longitudinal, 5.2 transverse) are run to 2 ms on coarse meshes
(element size 0.05 m: 356 particles / 354 panels; 0.04: 578; 0.03: 972) so that the default test
run stays short; the paper-resolution runs (1,986 particles) are in tests/benchmarks/bench_cylinder.py.

Figures measured while writing these tests (conservative loads, dt = 1 µs; with the default linear
predictor unless marked "earlier": DAA2c, predictor = "none"):
* interface work (the load the structure took x fluid-element displacement increments) vs the
  structure's E_kin + E_int: 1.4e-4 (5.1), 1.0e-4 (5.2) of the peak energy, in the default run
  (both units at once) and fluid first alike — exact up to the shell's own time-integration
  balance (its W_ext vs E_kin + E_int, the same figures);
* the fluid unit's own work count (its held pressure on the wall motion it was given, second order
  in dt, docs/coupling.md §3.1): 8.9e-5 / 7.4e-5 fluid first; 2.8e-3 / 8.9e-4 in the default run,
  where the structure takes the predicted loads instead of the fluid's own;
* late-time rigid displacement vs the long-wave momentum estimate (earlier): +0.4 % (5.1), +1.6 % (5.2);
* rigid displacement at 2 ms for h = 0.05 / 0.04 / 0.03: 1.0595e-4, 1.0743e-4, 1.0818e-4 (changes
  from the finest 2.1 % and 0.69 %; earlier 1.0622e-4, 1.0760e-4, 1.0808e-4);
* non-matching fluid meshes (structure h = 0.05): fluid h = 0.04 / 0.07 move the rigid displacement
  by 2.1 % / 6.3 % and the head-point history by 2.6 % / 7.1 % of its peak (earlier +1.9 % / -6.8 %
  and 2.5 % / 7.1 %): the difference is the fluid discretization itself (added mass of a coarser BEM
  mesh), not the mapping, which is why the coarser-fluid tolerance is wider.
"""
from __future__ import annotations

import numpy as np
import pytest

from fmus.daa_fluid.daa import DAAFluid
from fmus.wave.incident import IncidentWave
from fmus.geometry.generators import capped_cylinder
from orchestrator.run.case import load_case
from orchestrator.outputs.results import open_results
from orchestrator.run.runner import run_case

RHO, C, RHO_S, T_SHELL, P0, THETA = 1026.0, 1528.0, 7850.0, 0.01, 1.57e6, 1.715e-4


def _mesh(h):
    return {"generator": "capped_cylinder", "length": 1.2, "radius": 0.1, "element_size": h}


def run(tmp, cache, name, *, h=0.05, hf=None, loads="conservative", end=2e-3, tag="run",
        sequence=None):
    case = load_case(name, output_dir=tmp / f"{name}_{tag}")
    case = case.replace({"structure.mesh": _mesh(h), **({"fluid.mesh": _mesh(hf)} if hf else {}),
                         **({"coupling.sequence": sequence} if sequence else {}),
                         "coupling.loads": loads, "time.end": end, "output.plots": False})
    summary = run_case(case, cache=cache, progress=False)
    with open_results(summary["results"]) as f:
        t = f["time"][:]
        u = f["structure/u"][:]
        w = f["structure/area"][:] / f["structure/area"][:].sum()
        out = {"t": t, "mean_u": np.einsum("i,tik->tk", w, u),
               "probes": {k: f["probes"][k][:] for k in f["probes"]},
               "energy": {k: f["energy"][k][:] for k in f["energy"]}, "summary": summary}
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory, fmu_cache):
    tmp = tmp_path_factory.mktemp("cylinder")
    return {
        "5.1": run(tmp, fmu_cache, "paper_5_1_longitudinal"),
        "5.2": run(tmp, fmu_cache, "paper_5_2_transverse"),
        "tmp": tmp,
    }


def momentum_estimate(h, direction):
    """Long-wave estimate of the final rigid displacement: the fluid-particle displacement of the
    incident wave, P0 θ/(ρc), times (ρV + m_a)/(m + m_a), with the added mass m_a of the rigid
    translation from the BEM added-mass matrix of the same mesh."""
    mesh = capped_cylinder(1.2, 0.1, h)
    wave = IncidentWave.plane((1, 0, 0), (0, 0, 0), P0, THETA, c=C, rho=RHO)
    fluid = DAAFluid(mesh, rho=RHO, c=C, order="daa1", wave=wave)
    fluid.assemble()
    ne = mesh.cell_normals() @ np.asarray(direction, float)
    m_a = ne @ fluid.added_mass_matrix @ ne
    m = RHO_S * T_SHELL * mesh.total_area()
    rho_v = RHO * mesh.signed_volume()
    return P0 * THETA / (RHO * C) * (rho_v + m_a) / (m + m_a)


@pytest.mark.slow
@pytest.mark.parametrize("key", ["5.1", "5.2"])
def test_runs_to_2ms_without_growth(runs, key):
    r = runs[key]
    assert r["summary"]["status"] == "completed" and r["t"][-1] == pytest.approx(2e-3)
    e = r["energy"]["E_kin"] + r["energy"]["E_int"]
    assert np.all(np.isfinite(e))
    late = r["t"] > 1.5e-3
    # the structure only loses energy to radiation once the wave has passed: no growth
    assert e[late].max() < 0.5 * e.max()
    # the elastic (deformation) energy of the last 0.5 ms does not exceed that of the 0.5 ms before
    mid = (r["t"] > 1.0e-3) & ~late
    assert r["energy"]["E_int"][late].max() <= 1.05 * r["energy"]["E_int"][mid].max()


@pytest.mark.slow
@pytest.mark.parametrize("key", ["5.1", "5.2"])
def test_fluid_work_equals_structure_energy(runs, key, tmp_path, fmu_cache):
    """The master's interface work (the load the structure took on the fluid elements' motion)
    in the shipped cases' default run (both units at once), and the fluid unit's own count in the
    serial scheme, where the structure takes the fluid's own pressure (in the parallel one it
    takes the predicted loads, which the fluid cannot count: 2.8e-3 / 8.9e-4 of the peak)."""
    def gaps(r):
        e = r["energy"]
        es = e["E_kin"] + e["E_int"]
        scale = np.abs(es).max()
        return (np.abs(e["W_interface"] - es).max() / scale, np.abs(e["W_fluid"] - es).max() / scale)
    name = {"5.1": "paper_5_1_longitudinal", "5.2": "paper_5_2_transverse"}[key]
    interface, fluid = gaps(runs[key])
    serial = gaps(run(tmp_path, fmu_cache, name, sequence="fluid_first", tag="serial"))
    print(key, "parallel", interface, fluid, "serial", serial)
    assert runs[key]["summary"]["coupling"]["sequence"] == "parallel"
    assert interface < 0.01 and serial[0] < 0.01      # measured 1.4e-4 / 1.0e-4 (both schemes)
    # the fluid unit's own count (held p on the wall motion it was given, the default predictor's
    # extrapolated one; second order, docs/coupling.md §3.1): measured 8.9e-5 / 7.4e-5. 2e-3 fails
    # the former trapezoidal count (1.0e-1 / 2.5e-2 with the predictor, 3.6e-3 / 1.0e-2 without)
    assert serial[1] < 2e-3


@pytest.mark.slow
@pytest.mark.parametrize("key,axis", [("5.1", 0), ("5.2", 2)])
def test_late_rigid_displacement_matches_momentum_estimate(runs, key, axis):
    r = runs[key]
    direction = np.eye(3)[axis]
    est = momentum_estimate(0.05, direction)
    final = r["mean_u"][-1] @ direction
    assert abs(final - est) / est < 0.05                              # measured +0.4 % / +1.6 %


@pytest.mark.slow
def test_results_converge_with_the_mesh(runs, tmp_path_factory, fmu_cache):
    tmp = runs["tmp"]
    r05 = runs["5.1"]
    r04 = run(tmp, fmu_cache, "paper_5_1_longitudinal", h=0.04, tag="h04")
    r03 = run(tmp, fmu_cache, "paper_5_1_longitudinal", h=0.03, tag="h03")
    d = {k: r["mean_u"][-1, 0] for k, r in (("05", r05), ("04", r04), ("03", r03))}
    print("rigid displacement at 2 ms:", d)
    # the change between successive resolutions shrinks (convergence), and is small
    assert abs(d["04"] - d["03"]) < abs(d["05"] - d["03"])
    assert abs(d["04"] - d["03"]) / d["03"] < 0.02

    def hist_diff(a, b):
        yb = np.interp(a["t"], b["t"], b["mean_u"][:, 0])
        return np.abs(a["mean_u"][:, 0] - yb).max() / np.abs(yb).max()

    e1, e2 = hist_diff(r05, r03), hist_diff(r04, r03)
    print("rigid displacement history change vs h = 0.03:", e1, e2)
    assert e2 < e1
    # local, high-frequency responses (head point, mid-length radial) are not yet in the
    # asymptotic range at these coarse meshes (head_ux history: 6.8 % and 7.7 % from h = 0.03);
    # their convergence at the paper resolution is reported by tests/benchmarks/bench_cylinder.py


@pytest.mark.slow
@pytest.mark.parametrize("hf,tol_rigid,tol_head", [(0.04, 0.03, 0.04), (0.07, 0.10, 0.11)])
def test_non_matching_fluid_mesh(runs, fmu_cache, hf, tol_rigid, tol_head):
    """Structure h = 0.05, fluid finer (0.04) / coarser (0.07) than the structure: nodes, elements and
    irregular correspondences all go through the master's MLS maps. Tolerances: 1.5x the differences
    measured earlier (see the module docstring; now 1.4-1.6x), which come from the fluid mesh itself."""
    base = runs["5.1"]
    r = run(runs["tmp"], fmu_cache, "paper_5_1_longitudinal", hf=hf, tag=f"nm{hf}")
    assert r["summary"]["status"] == "completed"
    rigid = abs(r["mean_u"][-1, 0] - base["mean_u"][-1, 0]) / base["mean_u"][-1, 0]
    y = np.interp(base["t"], r["t"], r["probes"]["head_ux"])
    head = np.abs(y - base["probes"]["head_ux"]).max() / np.abs(base["probes"]["head_ux"]).max()
    print(f"fluid h = {hf}: rigid {rigid:.4f}, head history {head:.4f}")
    assert rigid < tol_rigid and head < tol_head
    # conservative loads keep the force balance exact on non-matching meshes too
    assert r["summary"]["force_balance"]["max_rel"] < 1e-10


@pytest.mark.slow
def test_consistent_and_conservative_loads_agree(runs, fmu_cache):
    r = run(runs["tmp"], fmu_cache, "paper_5_1_longitudinal", loads="consistent", tag="consistent")
    base = runs["5.1"]
    rigid = abs(r["mean_u"][-1, 0] - base["mean_u"][-1, 0]) / base["mean_u"][-1, 0]
    print("consistent vs conservative rigid displacement:", rigid,
          "force balance", r["summary"]["force_balance"])
    assert rigid < 0.03      # measured 1.2 % at h = 0.05 (the consistent map's net-force error)
