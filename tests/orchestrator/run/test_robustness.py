"""Bad input gets a clear error (exit code 2, no traceback); a killed run leaves a readable file."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from orchestrator.outputs.results import completed_steps, open_results

from runwatch import wait_for_recorded_steps  # noqa: E402

GOOD = """
[case]
name = "ok"
[structure]
unit = "rigid_body"
mesh = { generator = "plate", lx = 1.0, ly = 1.0, nx = 2, ny = 2, normal = [-1.0, 0.0, 0.0] }
parameters = { surface_density = 100.0 }
[fluid]
unit = "plane_wave"
parameters = { rho = 1000.0, c = 1500.0, P0 = 1.0e6, theta = 1.0e-4 }
[coupling]
dt = 1.0e-6
[time]
end = 1.0e-4
[[probes]]
name = "v"
field = "v"
point = [0.0, 0.0, 0.0]
component = "x"
"""

# (description, edit of GOOD, text expected in the error message)
BAD = [
    ("unknown top-level key", lambda s: s + "\n[solver]\nx = 1\n", "[top level] solver: unknown key"),
    ("unknown coupling key", lambda s: s.replace("dt = 1.0e-6", "dt = 1.0e-6\nstep = 2"),
     "[coupling] step: unknown key"),
    ("wrong type", lambda s: s.replace("dt = 1.0e-6", 'dt = "small"'), "[coupling] dt: expected a number"),
    ("negative density", lambda s: s.replace("rho = 1000.0", "rho = -1000.0"),
     "[fluid.parameters] rho: expected a finite number > 0"),
    ("zero surface density", lambda s: s.replace("surface_density = 100.0", "surface_density = 0.0"),
     "[structure.parameters] surface_density"),
    ("end time <= 0", lambda s: s.replace("end = 1.0e-4", "end = 0.0"), "[time] end: expected an end time > start"),
    ("missing end", lambda s: s.replace("end = 1.0e-4", ""), "[time] end: missing"),
    ("missing FMU", lambda s: s.replace('unit = "plane_wave"', 'fmu = "nowhere/fluid.fmu"'),
     "[fluid] fmu: FMU file"),
    ("unknown unit", lambda s: s.replace('unit = "plane_wave"', 'unit = "bubble"'), "unknown fluid unit 'bubble'"),
    ("unit and fmu", lambda s: s.replace('unit = "plane_wave"', 'unit = "plane_wave"\nfmu = "x.fmu"'),
     "give exactly one of 'unit'"),
    ("unknown generator", lambda s: s.replace('generator = "plate"', 'generator = "torus"'),
     "unknown generator 'torus'"),
    ("bad generator argument", lambda s: s.replace("nx = 2", "nq = 2"), "generator 'plate'"),
    ("missing mesh file", lambda s: s.replace(
        'mesh = { generator = "plate", lx = 1.0, ly = 1.0, nx = 2, ny = 2, normal = [-1.0, 0.0, 0.0] }',
        'mesh = { file = "hull.msh" }'), "mesh file"),
    ("unknown parameter", lambda s: s.replace("theta = 1.0e-4", "theta = 1.0e-4, tau = 3.0"),
     "has no parameter 'tau'"),
    ("bad sequence", lambda s: s.replace("dt = 1.0e-6", 'dt = 1.0e-6\nsequence = "sideways"'),
     "[coupling] sequence: expected one of 'auto', 'fluid_first', 'structure_first', 'parallel', "
     "got 'sideways'"),
    ("bad channels", lambda s: s.replace("dt = 1.0e-6", 'dt = 1.0e-6\nchannels = "shared"'),
     "[coupling] channels: expected one of 'memory', 'packed', 'real', got 'shared'"),
    ("dt longer than run", lambda s: s.replace("dt = 1.0e-6", "dt = 1.0"), "longer than the run"),
    ("probe on missing field", lambda s: s.replace('field = "v"', 'field = "temperature"'),
     "no field 'temperature'"),
    ("probe point not a vector", lambda s: s.replace("point = [0.0, 0.0, 0.0]", "point = [0.0, 0.0]"),
     "[probes[0]] point: expected a list of 3 numbers"),
    ("not TOML", lambda s: s.replace("[coupling]", "[coupling"), "not valid TOML"),
    ("conservative without force input", lambda s: s.replace(
        "dt = 1.0e-6", 'dt = 1.0e-6\nloads = "conservative"').replace(
        'unit = "rigid_body"', 'fmu = "STRUCT_NO_F"'), None),
]


def _run_cli(args, cwd, env=None):
    return subprocess.run([sys.executable, "-m", "orchestrator", *args], cwd=cwd,
                          capture_output=True, text=True, env=env, timeout=300)


@pytest.mark.slow
@pytest.mark.parametrize("desc,edit,expected", [b for b in BAD if b[2] is not None],
                         ids=[b[0] for b in BAD if b[2] is not None])
def test_malformed_case_gives_clear_error(tmp_path, fmu_cache, desc, edit, expected):
    case = tmp_path / "bad.toml"
    case.write_text(edit(textwrap.dedent(GOOD)))
    out = _run_cli(["run", str(case), "--cache", str(fmu_cache), "--out", str(tmp_path / "o"),
                    "--no-plots"], tmp_path)
    assert out.returncode == 2, out.stdout + out.stderr
    assert "Traceback" not in out.stderr
    assert expected in out.stderr, out.stderr
    assert str(case) in out.stderr or "bad.toml" in out.stderr or "has no parameter" in out.stderr


@pytest.mark.slow
def test_missing_case_file(tmp_path):
    out = _run_cli(["run", str(tmp_path / "nope.toml")], tmp_path)
    assert out.returncode == 2 and "nope.toml: case file not found" in out.stderr
    out = _run_cli(["run", "no_such_case"], tmp_path)
    assert out.returncode == 2 and "neither a case file nor a shipped case" in out.stderr


@pytest.mark.slow
def test_killed_run_leaves_readable_file(tmp_path, fmu_cache):
    case = tmp_path / "long.toml"
    case.write_text(textwrap.dedent(GOOD).replace("end = 1.0e-4", "end = 1.0").replace(
        "dt = 1.0e-6", "dt = 1.0e-5"))
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator", "run", str(case), "--cache",
                             str(fmu_cache), "--out", str(tmp_path / "o"), "--no-plots"],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    h5 = tmp_path / "o" / "results.h5"
    wait_for_recorded_steps(proc, h5, 200, timeout=240, poll=0.5)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    with open_results(h5) as f:
        k = completed_steps(f)
        assert k >= 200
        assert f["structure/u"].shape[0] >= k and f["probes/v"].shape[0] >= k
        t = f["time"][:k]
        assert (t[1:] > t[:-1]).all() and t[0] == 0.0
        assert f.attrs["case_name"] == "ok"


@pytest.mark.slow
def test_interrupted_run_keeps_completed_steps(tmp_path, fmu_cache):
    """SIGTERM between steps: exit 130, and with [output] every = 7 the last completed step is
    recorded too (after the multiples of 7)."""
    case = tmp_path / "long.toml"
    case.write_text(textwrap.dedent(GOOD).replace("end = 1.0e-4", "end = 1.0").replace(
        "dt = 1.0e-6", "dt = 1.0e-5") + "[output]\nevery = 7\n")
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator", "run", str(case), "--cache",
                             str(fmu_cache), "--out", str(tmp_path / "o"), "--no-plots"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    h5 = tmp_path / "o" / "results.h5"
    deadline = time.time() + 240
    while time.time() < deadline and not h5.exists():
        time.sleep(0.5)
    time.sleep(3.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()
    assert b"Traceback" not in err
    import json
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    steps = summary["steps"]
    with open_results(h5) as f:
        t = f["time"][:completed_steps(f)]
    # the initial state, every 7th step, and the last completed one
    assert len(t) == steps // 7 + 1 + (steps % 7 > 0)
    assert t[-1] == pytest.approx(steps * 1e-5, rel=1e-9)


@pytest.mark.parametrize("defect", ["flipped cell", "open fluid surface", "reversed fluid surface"])
def test_bad_mesh_file_is_named(tmp_path, fmu_cache, defect):
    """A user's mesh file (read through meshio) that is inconsistently oriented, open (for the
    boundary-element fluid) or turned inside out gives exit 2 with the file and the defect named."""
    from fmus.geometry.generators import sphere
    from fmus.geometry.io import write_mesh
    from fmus.geometry.mesh import SurfaceMesh

    m = sphere(1.0, 96)
    cells = m.cells.copy()
    if defect == "flipped cell":
        cells[5] = cells[5][[0, 3, 2, 1]]
    elif defect == "open fluid surface":
        cells = cells[1:]
    else:
        cells = cells[:, [0, 3, 2, 1]]
    path = tmp_path / "hull.vtk"
    write_mesh(SurfaceMesh(m.points, cells, name="hull"), path)
    case = tmp_path / "mesh.toml"
    case.write_text(textwrap.dedent(GOOD).replace(
        'mesh = { generator = "plate", lx = 1.0, ly = 1.0, nx = 2, ny = 2, normal = [-1.0, 0.0, 0.0] }',
        'mesh = { file = "hull.vtk" }').replace('unit = "plane_wave"', 'unit = "daa_fluid"'))
    out = _run_cli(["run", str(case), "--cache", str(fmu_cache), "--out", str(tmp_path / "o"),
                    "--no-plots"], tmp_path)
    assert out.returncode == 2, out.stdout + out.stderr
    assert "hull.vtk" in out.stderr and "Traceback" not in out.stderr
    print(out.stderr)


_PLAIN_FMPY = """
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from orchestrator.fmu.pythonfmu import release_pythonfmu_state
path = sys.argv[1]
md = read_model_description(path)
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName="fluid")
fmu.instantiate()
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
for k in range(3):
    fmu.doStep(currentCommunicationPoint=k * 1e-6, communicationStepSize=1e-6)
fmu.terminate()
fmu.fmi2FreeInstance(fmu.component)     # fmpy's freeInstance() is this + freeLibrary()
release_pythonfmu_state(fmu)
fmu.freeLibrary()
print("done")
"""


@pytest.mark.slow
def test_daa_fluid_plain_fmpy_exits_cleanly(tmp_path, fmu_cache):
    """The daa_fluid FMU driven by plain fmpy (instantiate, 3 doStep, terminate, fmi2FreeInstance,
    ``release_pythonfmu_state``, freeLibrary, as Unit.close does) exits 0 in fresh processes. Without the release,
    pythonfmu's library destructor releases a static shared_ptr already destroyed at exit (found
    with valgrind) and 2 of 17 runs with the paper-mesh fluid aborted with 'corrupted double-linked
    list'; the abort is random (heap layout, load), so this test can only catch it by chance: it
    runs the sequence on a coarse sphere in 3 processes."""
    from fmus.build import build_fmu
    from fmus.geometry.generators import sphere

    fmu = build_fmu("daa_fluid", sphere(1.0, 96), fmu_cache)
    script = tmp_path / "plain.py"
    script.write_text(_PLAIN_FMPY)
    env = {**os.environ, "UNDEX_CACHE": str(tmp_path / "c"),
           "PYTHONPATH": str(Path(__file__).resolve().parents[3])}
    for _ in range(3):
        out = subprocess.run([sys.executable, str(script), str(fmu)], capture_output=True, text=True,
                             timeout=300, env=env)
        assert out.returncode == 0 and out.stdout.strip() == "done", out.stderr[-2000:]
