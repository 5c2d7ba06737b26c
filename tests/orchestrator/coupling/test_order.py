"""Second order as a whole (docs/coupling.md §3.2, §3.3): the coarse longitudinal cylinder (element
size 0.05, 0.1 ms) self-converges at second order between dt = 1, 0.5, 0.25 us, with the shell taking
its load linearly over the step, the DAA fluid taking the wall on its path and its incident output
centred on the step end; in the schemes that extrapolate the loads (parallel, structure first) with
the fluid's look-ahead carrying the front's jumps.

Measured (this test's print), differences of the histories relative to the peak:

| sequence | head_ux | mid_radial |
|---|---|---|
| fluid_first | 1.3e-4, 2.5e-5 (order 2.41) | 1.5e-4, 4.4e-5 (1.80) |
| parallel | 3.4e-4, 7.1e-5 (2.24) | 2.9e-4, 6.0e-5 (2.26) |
| structure_first | 2.1e-4, 4.1e-5 (2.35) | 3.5e-4, 7.5e-5 (2.23) |

so the schemes that extrapolate the loads are within 1.6-2.5 times the fluid-first scheme's
difference at dt = 1 us; without the look-ahead (the loads of 2 p_n - p_{n-1}, front included) the
parallel scheme's head_ux was 7.7e-4 at dt = 1 us, where the front arrives: 5.8 times. To 0.2 ms
(tests/benchmarks/bench_coupling_order.py --self-convergence) the orders are 1.94 and 2.06 (fluid
first), 1.96 and 2.14 (parallel), where the shell holding its load gave 0.96 and 0.90. Bounds: order
> 1.6 for each probe, far from the first order the holding scheme had, and each scheme's difference
at dt = 1 us within 3.5 times the fluid-first scheme's (between the 2.5 measured and the 5.8
without the look-ahead).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from orchestrator.outputs.results import open_results
from orchestrator.run.case import load_case
from orchestrator.run.runner import run_case

SEQUENCES = ("fluid_first", "parallel", pytest.param("structure_first", marks=pytest.mark.slow))


def _probes(tmp_path, fmu_cache, dt, sequence):
    case = load_case("paper_5_1_longitudinal", output_dir=tmp_path / f"{sequence}{dt}")
    case = case.replace({"coupling.dt": dt, "coupling.sequence": sequence, "time.end": 1e-4, "output.plots": False,
                         "output.fields": False, "output.snapshots": [],
                         "output.every": int(round(1e-6 / dt)),
                         "structure.mesh": {"generator": "capped_cylinder", "length": 1.2,
                                            "radius": 0.1, "element_size": 0.05}})
    summary = run_case(case, cache=fmu_cache, progress=False)
    assert summary["status"] == "completed", summary["message"]
    with open_results(summary["results"]) as f:
        return {k: f["probes"][k][:] for k in ("head_ux", "mid_radial")} | {
            "sequence": summary["coupling"]["sequence"]}


@pytest.fixture(scope="module")
def differences(tmp_path_factory, fmu_cache):
    """sequence -> {probe: (difference dt/dt/2, difference dt/2/dt/4)} relative to the peak, run once."""
    tmp, cache = tmp_path_factory.mktemp("order"), {}

    def of(sequence):
        if sequence not in cache:
            runs = [_probes(tmp, fmu_cache, dt, sequence) for dt in (1e-6, 5e-7, 2.5e-7)]
            cache[sequence] = {"runs": runs}
            for k in ("head_ux", "mid_radial"):
                pk = np.abs(runs[2][k]).max()
                cache[sequence][k] = (np.abs(runs[0][k] - runs[1][k]).max() / pk,
                                      np.abs(runs[1][k] - runs[2][k]).max() / pk)
        return cache[sequence]
    return of


@pytest.mark.parametrize("sequence", SEQUENCES)
def test_cylinder_self_converges_at_second_order(differences, sequence):
    d = {k: v for k, v in differences(sequence).items() if k != "runs"}
    serial = differences("fluid_first")
    for k, (d1, d2) in d.items():
        print(sequence, k, d1, d2, math.log2(d1 / d2))
        assert math.log2(d1 / d2) > 1.6, (k, d1, d2)
        assert d1 <= 3.5 * serial[k][0], (k, d1, serial[k][0])


def test_the_shipped_cylinder_runs_parallel_by_default(differences, tmp_path, fmu_cache):
    """The shipped cases' sequence = "auto" chooses the parallel scheme here (a = 0.020, the DAA
    fluid offers the look-ahead), and runs it bit for bit."""
    auto = _probes(tmp_path, fmu_cache, 1e-6, "auto")
    parallel = differences("parallel")["runs"][0]
    assert auto["sequence"] == "parallel"
    for k in ("head_ux", "mid_radial"):
        np.testing.assert_array_equal(auto[k], parallel[k])
