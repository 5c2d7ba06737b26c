"""Co-simulation regressions: short runs of both paper cases, both coupling orders, against the
stored reference results in tests/regression/reference.npz.

Tolerance: 3e-6 of each series' peak, set by the spread measured across arithmetic variants of
one machine (AMD EPYC, AVX2 + FMA), which is the spread another x86-64 machine adds:

* OpenBLAS kernel families (OPENBLAS_CORETYPE = Prescott, Nehalem, Sandybridge vs the default
  Haswell/Zen kernels: different SIMD widths, with and without FMA, so a different summation order
  in every BLAS product): at most 2.6e-7 of peak (longitudinal mid-length radial, Prescott;
  transverse 4.7e-8; the structure-first series, whose loads take the fluid's look-ahead: 1.6e-7,
  Nehalem);
* the mesh moved by 2e-16 x N(0, 1) relative per coordinate (a different last bit in the
  generator's arithmetic): at most 1.3e-9;
* one vs two BLAS threads, NUMBA_CPU_NAME=generic vs host: bit-identical.

3e-6 keeps a factor 11 on the largest of these (an AVX-512 machine sums in yet another order),
while any change of the physics fails: a 0.1 % change of Young's modulus moves the probe
histories by 8.8e-4 of their peaks and more (``test_a_physics_change_fails``, which asserts at
least 100x the tolerance). The references need the set-up to be continuous in round-off
(tests/test_reproducibility.py): before the MLS radius rule was made continuous, one machine's
last bits chose among equidistant mesh points and the histories differed by 1.7e-3 of peak
between machines.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from regression.cylinder import CASES, ORDERS, REFERENCE, run  # noqa: E402

RTOL = 3e-6


def _deviation(new, ref):
    return np.abs(new - ref).max() / max(np.abs(ref).max(), 1e-300)


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("name", CASES)
def test_matches_stored_reference(name, order, fmu_cache, tmp_path):
    ref = np.load(REFERENCE)
    new = run(name, order, fmu_cache, tmp_path)
    keys = [k for k in ref.files if k.startswith(f"{name}/{order}/")]
    assert keys
    for k in keys:
        series = k.split("/", 2)[2]
        assert new[series].shape == ref[k].shape, k
        assert _deviation(new[series], ref[k]) <= RTOL, (k, _deviation(new[series], ref[k]))


def test_a_physics_change_fails(fmu_cache, tmp_path):
    ref = np.load(REFERENCE)
    name, order = CASES[0], ORDERS[0]
    new = run(name, order, fmu_cache, tmp_path, structure_params={"E": 210.0e9 * 1.001})
    devs = {k: _deviation(new[k.split("/", 2)[2]], ref[k]) for k in ref.files
            if k.startswith(f"{name}/{order}/probe/") and "_p_inc" not in k}
    print(devs)
    assert all(np.isfinite(list(devs.values())))
    assert min(devs.values()) > 100 * RTOL
