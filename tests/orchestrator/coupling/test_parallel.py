"""Parallel explicit coupling (orchestrator/coupling/parallel.py, ``sequence = "parallel"``): its
one-mode stability limits, second order with the predictor on the Taylor plate, its accuracy
against the serial scheme, the refusal beyond the guardrail and the plate on both sides of its
limit (docs/coupling.md §3.3).

Taylor plate m = 50 kg/m2, P0 = 2 MPa, theta = 0.3 ms (beta = 9), closed form in
tests/test_taylor_plate.py, as in tests/orchestrator/coupling/test_coupling_predictor.py.
"""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from test_taylor_plate import C, RHO, closed_form, peak, taylor_case  # noqa: E402  (the closed form)

from orchestrator.coupling.scheme import STABILITY_LIMIT
from orchestrator.outputs.results import open_results
from orchestrator.run.case import load_case
from orchestrator.run.monitor import DivergenceError
from orchestrator.run.runner import run_case

M, P0, THETA = 50.0, 2.0e6, 3.0e-4


def _polynomials(a):
    """The one-mode characteristic polynomials of docs/coupling.md §3.3: (predictor, structure) ->
    coefficients, highest power first."""
    sq = np.polymul([2.0, -1.0], [2.0, -1.0])                     # (2z - 1)^2
    return {("none", "hold"): [1.0, -1.0, a],
            ("none", "ramp"): [1.0, -1.0, a / 2, a / 2],
            ("linear", "hold"): np.polyadd([1.0, -1.0, 0.0, 0.0, 0.0], a * np.pad(sq, (2, 0))),
            ("linear", "ramp"): np.polyadd([1.0, -1.0, 0.0, 0.0, 0.0, 0.0],
                                           0.5 * a * np.pad(np.polymul([1.0, 1.0], sq), (2, 0)))}


def _radius(predictor, kind, a):
    return max(abs(np.roots(_polynomials(a)[predictor, kind])))


def _recursion_radius(predictor, kind, a):
    """The same from the scheme's recursion itself (state v_n, v_{n-1}, p_n, p_{n-1}, L_n)."""
    def step(x):
        vn, vm, pn, pm, ln = x
        pred = predictor == "linear"
        p1 = -(2 * vn - vm if pred else vn)                      # the fluid's dashpot, rho c = 1
        l1 = 2 * pn - pm if pred else pn                         # the structure's load
        v1 = vn + (a / 2 * (ln + l1) if kind == "ramp" else a * l1)
        return np.array([v1, vn, p1, pn, l1])
    return max(abs(np.linalg.eigvals(np.column_stack([step(e) for e in np.eye(5)]))))


@pytest.mark.parametrize("predictor", ["none", "linear"])
def test_limits_are_the_recursions(predictor):
    """The guardrail's limit is the stricter structure's: the polynomials' and the recursion's
    spectral radii agree, cross 1 at the tabulated limit (to 1e-5 relative), and the other kind of
    structure is stable a little beyond it."""
    limits = {"none": {"hold": 1.0, "ramp": 2 * math.sqrt(2) - 2},
              "linear": {"hold": 0.276742, "ramp": 0.386736}}[predictor]
    for kind, lim in limits.items():
        for a in (0.999 * lim, 1.001 * lim):
            assert _radius(predictor, kind, a) == pytest.approx(_recursion_radius(predictor, kind, a),
                                                                rel=1e-9)
        assert _radius(predictor, kind, lim * (1 - 1e-5)) < 1 < _radius(predictor, kind, lim * (1 + 1e-5))
    assert STABILITY_LIMIT["parallel", predictor] == pytest.approx(min(limits.values()), rel=1e-6)


def _run(write_case, fmu_cache, tmp_path, m, dt, sequence="parallel", **kw):
    tag = f"{sequence}_{m:.4g}_{dt:.3g}"
    path = write_case(taylor_case(m, dt, order=sequence, **kw), name=f"{tag}.toml")
    case = load_case(path, output_dir=tmp_path / f"out_{tag}")
    summary = run_case(case, cache=fmu_cache, progress=False)
    with open_results(summary["results"]) as f:
        return f["time"][:], f["probes/v"][:], summary


def _errors(write_case, fmu_cache, tmp_path, dt, sequence="parallel"):
    t, v, _ = _run(write_case, fmu_cache, tmp_path, M, dt, sequence, P0=P0, theta=THETA)
    _, t_star, v_star = closed_form(M, P0=P0, theta=THETA)
    vp, tp = peak(t, v)
    return abs(vp - v_star) / v_star, abs(tp - t_star) / t_star


def test_parallel_is_second_order(write_case, fmu_cache, tmp_path):
    """Peak velocity and its time at dt = 8e-7, 4e-7 against the closed form: errors 2.0e-4, 2.8e-4
    and 5.0e-5, 7.2e-5 (measured), observed order 2.01 and 1.98; bound 1.7, far from the
    unpredicted scheme's 1.0."""
    e1 = _errors(write_case, fmu_cache, tmp_path, 8e-7)
    e2 = _errors(write_case, fmu_cache, tmp_path, 4e-7)
    rates = [math.log2(a / b) for a, b in zip(e1, e2)]
    print("parallel errors", e1, e2, "orders", rates)
    assert min(rates) > 1.7, (e1, e2, rates)


@pytest.mark.slow
def test_parallel_matches_serial(write_case, fmu_cache, tmp_path):
    """The whole velocity history of the plate at dt = 2e-7, parallel against serial fluid first,
    relative to the peak: 7.6e-5 measured, within the bound asked of the default case, 2e-3."""
    _, v_par, s = _run(write_case, fmu_cache, tmp_path, M, 2e-7, P0=P0, theta=THETA)
    _, v_ser, _ = _run(write_case, fmu_cache, tmp_path, M, 2e-7, "fluid_first", P0=P0, theta=THETA)
    d = np.abs(v_par - v_ser).max() / np.abs(v_ser).max()
    print("parallel vs serial", d)
    assert s["coupling"] == {"scheme": "explicit", "sequence": "parallel", "predictor": "linear"}
    assert s["timers"]["parallel"] > 0 and d < 2e-3


@pytest.mark.slow
@pytest.mark.parametrize("a,stable", [(0.36, True), (0.42, False)])
def test_plate_on_both_sides_of_the_ramping_limit(write_case, fmu_cache, tmp_path, a, stable):
    """The rigid body ramps its load: one-mode limit 0.3867 with the predictor. Radius 0.969 at
    a = 0.36 (the run completes), 1.038 at a = 0.42 (grows, caught by the divergence check)."""
    assert (_radius("linear", "ramp", a) < 1) == stable
    m = 1.0
    dt = a * m / (RHO * C)
    free = dict(theta=2e-4, end=6e-4, check_stability=False)
    if stable:
        _, v, s = _run(write_case, fmu_cache, tmp_path, m, dt, **free)
        assert s["status"] == "completed" and np.all(np.isfinite(v))
    else:
        with pytest.raises(DivergenceError, match=r"diverged at step \d+"):
            _run(write_case, fmu_cache, tmp_path, m, dt, **free)


def test_guardrail_refuses_beyond_the_parallel_limit(write_case, fmu_cache, tmp_path):
    """a = 0.3 > 0.2767 (the holding structure's limit, the stricter) is refused with exit 2
    naming the scheme and the limit; the serial scheme runs the same dt (a < 2/3)."""
    m = 1.0
    dt = 0.3 * m / (RHO * C)
    path = write_case(taylor_case(m, dt, order="parallel", theta=2e-4), name="refuse.toml")
    out = subprocess.run([sys.executable, "-m", "orchestrator", "run", str(path), "--cache",
                          str(fmu_cache), "--out", str(tmp_path / "o"), "--no-plots"],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "parallel explicit coupling" in out.stderr, out.stderr
    assert "rho*c*dt/m = 0.3 >= 0.277" in out.stderr and "Traceback" not in out.stderr
    _, _, s = _run(write_case, fmu_cache, tmp_path, m, dt, "fluid_first", theta=2e-4, end=1e-4)
    assert s["status"] == "completed" and s["stability"]["limit"] == pytest.approx(2 / 3)


class _Unit:
    """A unit seen through ``has``/``get`` only (what choose_sequence reads)."""

    def __init__(self, **fields):
        self.fields = fields

    def has(self, name):
        return name in self.fields

    def get(self, name):
        return np.atleast_1d(self.fields[name])


def _spec(**kw):
    from orchestrator.run.case import CouplingSpec
    return CouplingSpec(**{"dt": 1e-6, "sequence": "auto", **kw})


@pytest.mark.parametrize("change, expected, why", [
    ({}, "parallel", "< 0.138, half the parallel scheme's limit"),
    ({"m": 1026 * 1528 * 1e-6 / 0.2}, "fluid_first", "0.2, not below half the parallel scheme's limit"),
    ({"look_ahead": False}, "fluid_first", "no look-ahead"),
    ({"m": None}, "fluid_first", "do not expose m_area"),
    ({"scheme": "implicit", "predictor": "none"}, "fluid_first", "implicit"),
    ({"predictor": "none"}, "fluid_first", "predictor = 'none'"),
    ({"sequence": "structure_first"}, "structure_first", "set in the case"),
])
def test_auto_runs_parallel_only_where_it_is_safe(change, expected, why):
    """sequence = "auto" (the default): parallel with the predictor, a fluid that offers the
    look-ahead and a = rho c dt / m below half the parallel limit (0.1384); else fluid first.
    The shipped cylinders: steel, h = 1 cm, a = 0.020."""
    from orchestrator.coupling.scheme import choose_sequence
    change = dict(change)
    m, look = change.pop("m", 7850 * 0.01), change.pop("look_ahead", True)
    s = _Unit(**({} if m is None else {"m_area": np.full(4, m)}))
    f = _Unit(rho=1026.0, c=1528.0, **({"p_instant": 0, "p_instant_next": 0} if look else {}))
    sequence, reason = choose_sequence(_spec(**change), s, f)
    assert sequence == expected and why in reason, reason


def test_auto_on_the_taylor_plate_is_serial(write_case, fmu_cache, tmp_path):
    """The plane-wave FMU has no look-ahead: "auto" runs fluid first, and says why."""
    path = write_case(taylor_case(M, 2e-7, order="auto", theta=THETA, end=2e-5), name="auto.toml")
    summary = run_case(load_case(path, output_dir=tmp_path / "auto"), cache=fmu_cache, progress=False)
    assert summary["status"] == "completed", summary["message"]
    assert summary["coupling"]["sequence"] == "fluid_first"
    assert "no look-ahead" in summary["stability"]["sequence_choice"]


@pytest.mark.filterwarnings("ignore:.*the incident front has already passed")
def test_with_the_look_ahead_the_first_step_is_fluid_first(fmu_cache, tmp_path):
    """A front already on the body at the start (on the coarse transverse cylinder, whose panel
    centroids lie 2.9 mm inside the standoff point, one that passed it 3 us before):
    with the look-ahead the later steps do not overshoot, so the first step runs fluid first
    (docs/coupling.md §3.3); it is then the serial scheme's first step bit for bit, and the
    second is the scheme's own (seen in the kinetic energy, a sum over the whole body). Without
    the start-up step the first step's probes differ (measured: 1.892e-3 against 1.881e-3)."""
    runs = {}
    for sequence in ("fluid_first", "parallel", "structure_first"):
        case = load_case("paper_5_2_transverse", output_dir=tmp_path / sequence).replace({
            "coupling.sequence": sequence, "time.end": 2e-6, "output.every": 1,
            "fluid.parameters.t0": -3e-6,     # the front 4.6 mm past the standoff point at t = 0
            "output.plots": False, "output.fields": False, "output.snapshots": [],
            "structure.mesh": {"generator": "capped_cylinder", "length": 1.2, "radius": 0.1,
                               "element_size": 0.05}})
        summary = run_case(case, cache=fmu_cache, progress=False)
        assert summary["status"] == "completed", summary["message"]
        with open_results(summary["results"]) as f:
            runs[sequence] = {k: f["probes"][k][:] for k in f["probes"] if "p_inc" not in k}
            runs[sequence]["E_kin"] = f["energy/E_kin"][:]
    serial = runs["fluid_first"]
    for sequence in ("parallel", "structure_first"):
        for k, y in runs[sequence].items():
            assert y[1] == serial[k][1], (sequence, k)
        assert runs[sequence]["E_kin"][1] == serial["E_kin"][1] > 0, sequence
        assert runs[sequence]["E_kin"][2] != serial["E_kin"][2], sequence


def test_a_non_finite_look_ahead_is_the_fluids_fault():
    """A fluid whose p_instant is not finite is named, with the element, before its NaN reaches
    the structure's loads (where the divergence check would blame the structure)."""
    from types import SimpleNamespace

    from orchestrator.coupling.exchange import LoadMap
    from orchestrator.errors import UnitError
    K = np.array([1.0, np.nan, 2.0])
    fluid = _Unit(p_instant=K, p_instant_next=np.full(3, np.nan))
    fluid.label = "fluid FMU f.fmu (daa)"
    structure = SimpleNamespace(has=lambda name: False, n=2)
    loads = LoadMap(structure, fluid, None, "conservative", np.ones(2), np.eye(3)[:2],
                    SimpleNamespace(exchange=0.0))
    with pytest.raises(UnitError, match=r"fluid FMU f.fmu \(daa\): output p_instant is not finite "
                                        r"\(NaN/inf\), first at element 1"):
        loads.look_ahead()
    fluid.fields["p_instant"] = np.array([1.0, 2.0, 3.0])
    K_now, K_next = loads.look_ahead()
    assert K_now.tolist() == [1.0, 2.0, 3.0] and np.isnan(K_next).all()   # NaN ahead is allowed
