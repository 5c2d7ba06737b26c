"""The command line tells what it can do: ``undex --version``, ``undex params``, ``undex
generators``; ``undex build`` rejects misspelt parameters and generator keys; our FMUs describe
themselves (documentation/index.html, DefaultExperiment) and ``undex check`` warns when an FMU
does not."""
from __future__ import annotations

import inspect
import json
import os
import re
import subprocess
import sys
import zipfile
from importlib.metadata import version
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest

from fmus.build import UNITS
from fmus.geometry import generators
from fmus.geometry.generators import plate
from interface import contract
from interface.check import check_fmu

ROOT = Path(__file__).parents[2]


def _cli(*args, cwd=ROOT):
    """``python -m orchestrator ARGS`` on this source tree (also from another folder)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    return subprocess.run([sys.executable, "-m", "orchestrator", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=600, env=env)


def _cli_here(*args):
    """``undex ARGS`` called in this process (``orchestrator.cli.main``, no interpreter to start):
    its exit code and printed output as a CompletedProcess would hold them; the signal handlers
    that ``run`` and ``build`` install are put back."""
    import io
    import signal
    from contextlib import redirect_stderr, redirect_stdout
    from types import SimpleNamespace

    from orchestrator.cli import main
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    out, err = io.StringIO(), io.StringIO()
    try:
        with redirect_stdout(out), redirect_stderr(err):
            code = main([str(a) for a in args])
    finally:
        for s, h in saved.items():
            signal.signal(s, h)
    return SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())


def _md(path) -> ElementTree.Element:
    with zipfile.ZipFile(path) as z:
        return ElementTree.fromstring(z.read("modelDescription.xml"))


def _parameters(root) -> dict:
    """name -> (type, unit, start) of the causality-parameter variables, read directly."""
    out = {}
    for sv in root.iter("ScalarVariable"):
        if sv.get("causality") == "parameter":
            t = next(iter(sv))
            out[sv.get("name")] = (t.tag, t.get("unit", ""), t.get("start"))
    return out


@pytest.fixture(scope="module")
def unit_fmus(fmu_cache):
    """Our four units as ``undex params`` builds them (the same cache, so the same files)."""
    from orchestrator.run.units import unit_reference_fmu
    return {u: unit_reference_fmu(u, fmu_cache) for u in UNITS}


def test_version():
    out = _cli("--version")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == f"undex {version('undex-cosim')}"


@pytest.mark.slow
@pytest.mark.parametrize("unit", list(UNITS))
def test_params_lists_every_parameter_with_its_unit_and_default(unit, unit_fmus, fmu_cache):
    out = _cli("params", unit, "--json", "--cache", fmu_cache)
    assert out.returncode == 0, out.stderr
    listed = {p["name"]: p for p in json.loads(out.stdout)["parameters"]}
    declared = _parameters(_md(unit_fmus[unit]))
    assert declared
    for name, (typ, unit_, start) in declared.items():
        base, _, k = name.partition("[")
        p = listed[base]
        assert p["type"] == typ and p["unit"] == unit_
        default = p["default"][int(k[:-1]) - 1] if k else p["default"]
        if typ == "String":
            assert str(default) == start, name
        elif typ == "Boolean":
            assert default is (start == "true"), name
        else:
            assert float(default) == float(start), name
        assert p["description"], name            # every parameter says what it is
    assert set(listed) == {n.split("[")[0] for n in declared}
    table = _cli("params", unit, "--cache", fmu_cache)
    assert table.returncode == 0, table.stderr
    for name in listed:
        assert re.search(rf"^{re.escape(name)}(\[\d\])? ", table.stdout, re.M), name


@pytest.mark.slow
def test_params_shows_allowed_values_and_vectors(fmu_cache):
    out = _cli("params", "daa_fluid", "--cache", fmu_cache)
    assert out.returncode == 0, out.stderr
    line = lambda name: next(ln for ln in out.stdout.splitlines() if ln.startswith(name + " "))
    assert "pwa | vma | daa1 | daa2 | cdaa2 | daa2d" in line("order")
    assert "plane | spherical" in line("front")
    assert "true | false" in line("cavitation")
    assert re.search(r"Real\s+1\s+\[1, 0, 0\]", line("direction[3]"))
    assert re.search(r"Real\s+Pa\s+1e\+06", line("P0"))
    assert "contract " + contract.CONTRACT_VERSION in out.stdout
    shell = _cli("params", "sph_shell", "--cache", fmu_cache)
    assert re.search(r"^E\s+Real\s+Pa\s+2\.1e\+11\s+\(0, inf\)\s+Young's modulus", shell.stdout, re.M)
    assert "two_per_cell | cell_centre" in shell.stdout
    # declared bounds (slave.params.Param.bounds) in the allowed column
    assert re.search(r"^nu\s+Real\s+1\s+0\.3\s+\[0, 0\.5\)\s", shell.stdout, re.M), shell.stdout
    assert re.search(r"^sigma_y\s+Real\s+Pa\s+0\s+\[0, inf\)\s", shell.stdout, re.M), shell.stdout


def test_params_of_an_fmu_file(unit_fmus, tmp_path):
    ours = _cli("params", unit_fmus["plane_wave"], "--json")
    assert ours.returncode == 0, ours.stderr
    assert json.loads(ours.stdout)["role"] == "fluid"
    from thirdparty.build import build_tp

    m = plate(1.0, 1.0, 2, 1, normal=(-1.0, 0.0, 0.0))
    tp = build_tp("fluid", m.cell_centroids(), m.cell_normals(), m.cell_areas(), tmp_path, "cli")
    out = _cli("params", tp, "--json")
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout)
    assert info["role"] is None                       # not one of ours: no vendor annotation
    assert {p["name"] for p in info["parameters"]} == {
        n.split("[")[0] for n in _parameters(_md(tp))}


@pytest.mark.parametrize("arg,expected", [
    ("bubble", "unknown unit 'bubble'; ours are: rigid_body"),
    ("nowhere/x.fmu", "nowhere/x.fmu: no such FMU"),
    ("NOTZIP", "not an FMU (not a zip archive)"),
])
def test_params_bad_argument(arg, expected, tmp_path):
    if arg == "NOTZIP":
        arg = tmp_path / "broken.fmu"
        arg.write_text("not a zip")
    out = _cli("params", arg, "--cache", tmp_path / "cache", cwd=tmp_path)
    assert out.returncode == 2
    assert expected in out.stderr and "Traceback" not in out.stderr


def test_generators_lists_every_key():
    out = _cli("generators", "--json")
    assert out.returncode == 0, out.stderr
    listed = json.loads(out.stdout)
    assert list(listed) == list(generators.CASE_GENERATORS)
    for name, info in listed.items():
        sig = inspect.signature(getattr(generators, name)).parameters
        assert list(info["keys"]) == list(sig)
        for key, p in sig.items():
            k = info["keys"][key]
            assert k["required"] == (p.default is inspect.Parameter.empty)
            if not k["required"]:
                d = list(p.default) if isinstance(p.default, tuple) else p.default
                assert k["default"] == d
            assert k["description"], (name, key)      # every key is documented
    assert "cylindrical part" in listed["capped_cylinder"]["keys"]["length"]["description"]
    table = _cli("generators")
    assert table.returncode == 0
    assert re.search(r"^  n_cells_target\s+\(required\)", table.stdout, re.M)
    assert re.search(r"^  kind\s+\"quad\"", table.stdout, re.M)


sys.path.insert(0, str(ROOT / "tests" / "orchestrator" / "run"))
from test_robustness import GOOD                      # noqa: E402  (a valid case file)

CASE = GOOD.replace("theta = 1.0e-4 }", "theta = 1.0e-4, direction = [1.0, 0.0, 0.0] }")


@pytest.mark.parametrize("edit,expected", [
    (("theta = 1.0e-4", "tehta = 1.0e-4"),
     ["[fluid.parameters]: tehta:", "has no parameter 'tehta'", "P0", "theta", "direction"]),
    (("surface_density = 100.0", "surface_density = 100.0, damping = 1.0"),
     ["[structure.parameters]: damping:", "has no parameter 'damping'", "surface_density"]),
    (("direction = [1.0, 0.0, 0.0]", "direction = [1.0, 0.0, 0.0, 0.0]"),
     ["[fluid.parameters]: direction:", "declares the vector parameter direction[1..3]: expected a list of 3 numbers"]),
    (("P0 = 1.0e6", 'P0 = "big"'), ["[fluid.parameters]: P0: expected a Real value"]),
    (("nx = 2, ny = 2", "n = 2, ny = 2"),
     ["[structure.mesh]: generator 'plate': unknown key 'n'", "missing key 'nx'",
      "its keys: lx, ly, nx, ny, center, normal, name"]),
])
def test_build_rejects_bad_parameters_and_keys(edit, expected, write_case, fmu_cache):
    # in this process (test_build_accepts_a_good_case runs the command line in its own)
    case = write_case(CASE.replace(*edit))
    out = _cli_here("build", case, "--cache", fmu_cache)
    assert out.returncode == 2, out.stdout + out.stderr
    assert "Traceback" not in out.stderr
    assert str(case) in out.stderr
    for text in expected:
        assert text in out.stderr, out.stderr


def test_build_accepts_a_good_case(write_case, fmu_cache):
    out = _cli("build", write_case(CASE), "--cache", fmu_cache)
    assert out.returncode == 0, out.stderr
    assert "structure:" in out.stdout and "fluid:" in out.stdout


@pytest.mark.parametrize("unit", list(UNITS))
def test_fmu_carries_documentation_and_default_experiment(unit, unit_fmus):
    path = unit_fmus[unit]
    root = _md(path)
    de = root.find("DefaultExperiment")
    assert de is not None
    start, stop, step = (float(de.get(k)) for k in ("startTime", "stopTime", "stepSize"))
    assert start == 0.0 and stop > step > 0.0
    assert 1 <= round(stop / step) <= 100_000
    with zipfile.ZipFile(path) as z:
        doc = z.read("documentation/index.html").decode()
    assert f"version <b>{contract.CONTRACT_VERSION}</b>" in doc
    for name, (_typ, unit_, _start) in _parameters(root).items():
        assert f"<td>{name.split('[')[0]}" in doc, name
    assert "numpy" in doc and "scipy" in doc and "pythonfmu" in doc
    assert ("numba" in doc) == (unit == "sph_shell")
    for host in ("fmpy simulate", "libcosimpy", "FMI4j"):
        assert host in doc
    assert f"--stop-time {stop:g}" in doc
    assert check_fmu(path, UNITS[unit].role).text().count("warning: no ") == 0     # undex check's report


def test_fmpy_simulate_uses_the_default_experiment(unit_fmus):
    """fmpy alone on the plane-wave fluid (rigid wall, no inputs): runs the default experiment,
    and the wall pressure is the rigid-wall doubling 2 P0 exp(-(t - t_a)/theta) (t_a = 0 at the
    standoff point, the plate at x = 0 faces the wave head on): peak 2 P0 at the first output
    point, and the exact history at every output point to 1e-9."""
    from fmpy import simulate_fmu

    path = unit_fmus["plane_wave"]
    de = _md(path).find("DefaultExperiment")
    stop, step = float(de.get("stopTime")), float(de.get("stepSize"))
    res = simulate_fmu(str(path), output=["p[1]"])
    t = res["time"]
    assert t[0] == 0.0 and abs(t[-1] - stop) <= 1e-9 * stop
    assert len(t) > 100           # not fmpy's fallback 0-1 s: the default experiment's times
    assert np.allclose(np.diff(t) / step, np.round(np.diff(t) / step), atol=1e-6)
    P0, theta = 1.0e6, 1.0e-4                          # the unit's defaults
    exact = 2.0 * P0 * np.exp(-t / theta)
    assert np.abs(res["p[1]"] - exact).max() <= 1e-9 * 2.0 * P0


@pytest.mark.slow
def test_check_warns_without_default_experiment_or_documentation(unit_fmus, tmp_path):
    src = unit_fmus["rigid_body"]
    bare = tmp_path / "bare.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bare, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if item.filename.startswith("documentation/"):
                continue
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = re.sub(rb"<DefaultExperiment[^>]*/>", b"", data)
            zout.writestr(item.filename, data)
    out = _cli("check", bare, "--role", "structure")
    assert out.returncode == 0, out.stdout          # warnings: the contract is still fulfilled
    assert "fulfils the structure role" in out.stdout
    assert "warning: no <DefaultExperiment>" in out.stdout
    assert "warning: no documentation/index.html" in out.stdout
    good = _cli("check", src, "--role", "structure")
    assert good.returncode == 0 and "warning: no " not in good.stdout
