"""Implicit coupling with rollback (constant, Aitken, IQN-ILS) and the explicit stability guardrail.

The case: Taylor's plate made very light (m = 1 kg/m², ρc = 1.5e6 Pa s/m), so the explicit
staggered scheme's dashpot number a = ρc·dt/m is 3 at dt = 2 µs: beyond the explicit limit, a < 2/3
with the default linear predictor and a < 2 without (docs/coupling.md §3). Reference: explicit (the
default predictor) at dt = 20 ns (a = 0.03). Measured (this file, 2026-12): every accelerator
converges (mean iterations per step: constant ω=0.5 17.0, Aitken 10.6, IQN-ILS 5.0) and the velocity
history matches the reference to 1.1e-4 (relative to its peak) after the first 5 steps (t > 10 µs; the
initial jump of the wave is not resolved by a 2 µs step, which is the point of the test: the step is
25× larger than the plate's own time scale m/ρc = 0.67 µs). The 1 % tolerance of issue 6 is met with
a margin of ~90; a 0.2 % bound is asserted.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest

from orchestrator.case import load_case
from orchestrator.results import open_results
from orchestrator.run import run_case

CASE = """
[case]
name = "light_plate"
[structure]
{structure}
[fluid]
unit = "plane_wave"
parameters = {{ rho = 1000.0, c = 1500.0, P0 = 1.0e6, theta = 2.0e-4 }}
[coupling]
dt = {dt!r}
scheme = "{scheme}"
check_stability = {check}
implicit = {{ accelerator = "{acc}" }}
[time]
end = 2.0e-4
[[probes]]
name = "v"
field = "v"
point = [0.0, 0.0, 0.0]
component = "x"
[output]
plots = false
fields = false
"""
OURS = ('unit = "rigid_body"\nmesh = { generator = "plate", lx = 1.0, ly = 1.0, nx = 3, ny = 3, '
        'normal = [-1.0, 0.0, 0.0] }\nparameters = { surface_density = 1.0 }')


def _case(tmp_path, dt, scheme="explicit", acc="iqn-ils", check="true", structure=OURS, tag="c",
          predictor=None):
    p = tmp_path / f"{tag}.toml"
    text = CASE.format(dt=dt, scheme=scheme, acc=acc, check=check, structure=structure)
    if predictor is not None:
        text = text.replace("[coupling]\n", f'[coupling]\npredictor = "{predictor}"\n')
    p.write_text(textwrap.dedent(text))
    return p


def _run(tmp_path, fmu_cache, **kw):
    tag = kw.get("tag", "c")
    case = load_case(_case(tmp_path, **kw), output_dir=tmp_path / f"out_{tag}")
    s = run_case(case, cache=fmu_cache, progress=False)
    with open_results(s["results"]) as f:
        return f["time"][:], f["probes/v"][:], s


@pytest.fixture(scope="module")
def reference(tmp_path_factory, fmu_cache):
    return _run(tmp_path_factory.mktemp("ref"), fmu_cache, dt=2e-8, tag="ref")


@pytest.mark.parametrize("acc,max_mean", [("constant", 25), ("aitken", 15), ("iqn-ils", 7)])
def test_implicit_converges_where_explicit_diverges(tmp_path, fmu_cache, reference, acc, max_mean):
    t0, v0, _ = reference
    t, v, s = _run(tmp_path, fmu_cache, dt=2e-6, scheme="implicit", acc=acc, tag=acc)
    assert s["stability"]["dashpot_number"] == pytest.approx(3.0)
    vr = np.interp(t, t0, v0)
    late = t > 10e-6
    err = np.abs(v[late] - vr[late]).max() / np.abs(v0).max()
    print(acc, s["iterations"], err)
    assert err < 2e-3
    assert s["iterations"]["mean"] < max_mean      # measured 17.0 / 10.6 / 5.0
    # IQN-ILS is the fastest of the three
    if acc == "iqn-ils":
        assert s["iterations"]["max"] <= 6


def test_explicit_beyond_the_limit_is_refused(tmp_path, fmu_cache):
    """The default (linear predictor) names its limit 2/3 on the command line (exit 2); without the
    predictor the limit is 2 (in-process: the same StabilityError)."""
    out = subprocess.run([sys.executable, "-m", "orchestrator", "run",
                          str(_case(tmp_path, dt=2e-6, tag="refuse")), "--cache", str(fmu_cache),
                          "--out", str(tmp_path / "o"), "--no-plots"], capture_output=True, text=True)
    assert out.returncode == 2 and "rho*c*dt/m = 3 >= 0.667" in out.stderr, out.stderr
    assert "with predictor = 'linear'" in out.stderr
    assert 'coupling.scheme = "implicit"' in out.stderr and "Traceback" not in out.stderr
    from orchestrator.errors import StabilityError
    with pytest.raises(StabilityError, match=r"staggering is unstable here: rho\*c\*dt/m = 3 >= 2 "):
        _run(tmp_path, fmu_cache, dt=2e-6, tag="refuse_none", predictor="none")


def test_explicit_beyond_the_limit_diverges(tmp_path, fmu_cache):
    # forced to run anyway, the explicit scheme grows without bound (the trapezoidal rigid body with
    # the predicted dashpot: spectral radius 1.68 at a = 3, docs/coupling.md §3.1): the divergence
    # check stops it (orchestrator.monitor) long before overflow, and says so
    from orchestrator.monitor import DivergenceError
    with pytest.raises(DivergenceError, match=r"diverged at step \d+ .*exceeds 10 x the incident"):
        _run(tmp_path, fmu_cache, dt=2e-6, check="false", tag="forced")
    summary = json.loads((tmp_path / "out_forced" / "summary.json").read_text())
    assert summary["status"] == "diverged" and 0 < summary["steps"] < 100


def test_implicit_refuses_unit_without_rollback(tmp_path, fmu_cache):
    from fmus.build import build_fmu
    from fmus.geometry.generators import plate
    good = build_fmu("rigid_body", plate(1.0, 1.0, 3, 3, normal=(-1.0, 0.0, 0.0)), fmu_cache)
    bad = tmp_path / "no_state.fmu"
    with zipfile.ZipFile(good) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = re.sub(rb'canGetAndSetFMUstate="true"', b'canGetAndSetFMUstate="false"', data)
            zout.writestr(item, data)
    structure = f'fmu = "{bad}"\nparameters = {{ surface_density = 1.0 }}'
    p = _case(tmp_path, dt=2e-6, scheme="implicit", structure=structure, tag="nostate")
    text = p.read_text().replace('unit = "plane_wave"', 'unit = "plane_wave"\nmesh = { generator = '
                                 '"plate", lx = 1.0, ly = 1.0, nx = 3, ny = 3, normal = [-1.0, 0.0, 0.0] }')
    p.write_text(text)
    out = subprocess.run([sys.executable, "-m", "orchestrator", "run", str(p), "--cache",
                          str(fmu_cache), "--out", str(tmp_path / "o2"), "--no-plots"],
                         capture_output=True, text=True)
    assert out.returncode == 2, out.stderr
    assert "cannot save and restore its state" in out.stderr and "no_state.fmu" in out.stderr
    assert "Traceback" not in out.stderr
