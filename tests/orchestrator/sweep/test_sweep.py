"""``undex sweep`` on dask.distributed: members against the Taylor-plate closed form on a
LocalCluster and on a real ``dask scheduler`` + ``dask worker``; a member failing alone; validation
before anything runs; resume after an interrupt; one BEM assembly shared by every member.

Taylor-plate tolerance: each member runs with dt = t*/1000 (t* the closed-form peak time), the step
of tests/test_taylor_plate.py, whose peaks are within 0.5 % for β = 3, 10, 30. The staggering lag is
first order: measured while writing this test at dt = t*/500, the peak-time error was 0.6 % at β = 30
(0.2 % at β = 3), so about 0.3 % at t*/1000; sweep.csv reports the largest sample (no
interpolation), which moves the peak time by at most dt/2 = 0.05 % of t* more and the flat peak value
by far less. Hence 0.5 % for both.
"""
from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from orchestrator.cli import main
from orchestrator.sweep.charge import charge_geometry, shock_factors
from orchestrator.sweep.prepare import prepare
from orchestrator.sweep.runner import local_cluster, run_sweep
from orchestrator.sweep.spec import load_sweep
from test_taylor_plate import taylor  # closed form: mass per area, t*, v*

REPO = Path(__file__).resolve().parents[3]
BETAS = (3, 10, 30)

TAYLOR_CASE = """
[case]
name = "taylor_sweep"
[structure]
unit = "rigid_body"
mesh = { generator = "plate", lx = 1.0, ly = 1.0, nx = 3, ny = 3, normal = [-1.0, 0.0, 0.0] }
parameters = { surface_density = 100.0 }
[fluid]
unit = "plane_wave"
parameters = { rho = 1000.0, c = 1500.0, P0 = 1.0e6, theta = 2.0e-4, direction = [1.0, 0.0, 0.0] }
[coupling]
dt = 2.0e-7
[time]
end = 3.0e-4
[[probes]]
name = "v"
field = "v"
point = [0.0, 0.0, 0.0]
component = "x"
[output]
plots = false
fields = false
"""


def _write(folder: Path, name: str, text: str) -> Path:
    p = folder / name
    p.write_text(textwrap.dedent(text))
    return p


def taylor_sweep(folder: Path) -> Path:
    """A zip sweep of three Taylor plates, β = 3, 10, 30, each with dt = t*/1000 and end = 2 t*
    (results in ``folder/taylor_beta``)."""
    ms, dts, ends = zip(*((m, t_star / 1000, 2 * t_star)
                          for m, t_star, _ in (taylor(b) for b in BETAS)))
    return sweep_of_taylor(folder, "taylor_beta", {"structure.parameters.surface_density": ms,
                                                   "coupling.dt": dts, "time.end": ends}, mode="zip")


def sweep_of_taylor(folder: Path, name: str, vary: dict, mode="grid") -> Path:
    """A sweep file over the Taylor case (TAYLOR_CASE, written beside it): ``vary`` key -> values,
    results in ``folder/name`` (``[output] dir = name``, relative to the sweep file)."""
    _write(folder, "taylor.toml", TAYLOR_CASE)
    tables = "".join(f"""
        [[sweep.vary]]
        key = "{k}"
        values = {json.dumps(v)}""" for k, v in vary.items())
    return _write(folder, f"{name}.toml", f"""
        [sweep]
        name = "{name}"
        case = "taylor.toml"
        mode = "{mode}"{tables}
        [output]
        dir = "{name}"
        """)


def _rows(csv_path) -> list[dict]:
    with open(csv_path, newline="") as fh:
        return list(csv.DictReader(fh))


def check_taylor(result):
    rows = _rows(result["csv"])
    assert [r["member"] for r in rows] == ["m000", "m001", "m002"]
    for r, b in zip(rows, BETAS):
        m, t_star, v_star = taylor(b)
        assert r["status"] == "completed", r
        assert float(r["structure.parameters.surface_density"]) == m
        assert abs(float(r["v.peak"]) - v_star) / v_star < 0.005, (b, r)
        assert abs(float(r["v.t_peak"]) - t_star) / t_star < 0.005, (b, r)
        assert float(r["wall_time_s"]) > 0
    for mem in result["members"]:
        assert (Path(mem["dir"]) / "results.h5").is_file()
        assert json.loads((Path(mem["dir"]) / "summary.json").read_text())["status"] == "completed"


@pytest.fixture(scope="module")
def cluster():
    """One LocalCluster (2 single-threaded workers, 1 BLAS thread) shared by this module's tests."""
    c = local_cluster(2, 1, retries=2)
    yield c
    c.close()


@pytest.mark.slow
def test_taylor_sweep_local_cluster(tmp_path, fmu_cache):
    res = run_sweep(load_sweep(taylor_sweep(tmp_path)), workers=2, cache=fmu_cache)
    check_taylor(res)
    assert res["cluster"]["workers"] == 2
    assert (tmp_path / "taylor_beta" / "sweep_v.png").is_file()
    assert json.loads((tmp_path / "taylor_beta" / "sweep.json").read_text())["status"] == {"completed": 3}


def test_worker_threads_set_before_numpy(cluster):
    from distributed import Client

    def threads():
        import numba
        return {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                               "MKL_NUM_THREADS")}, numba.config.NUMBA_NUM_THREADS
    with Client(cluster) as client:
        got = client.run(threads)
    assert len(got) == 2
    for env, numba_threads in got.values():
        assert env == {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        assert numba_threads == 1        # read by numba at import: the variable was set before


def test_worker_restart_leaves_this_process_numba_alone(cluster):
    """The nanny copies its pre-spawn environment into this process at every worker (re)start;
    NUMBA_NUM_THREADS must not be in it (numba here would refuse to compile the shell's kernels
    with a thread count other than the one its threads were launched with)."""
    from distributed import Client

    before = os.environ.get("NUMBA_NUM_THREADS")
    with Client(cluster) as client:
        client.restart()
        got = client.run(lambda: __import__("numba").config.NUMBA_NUM_THREADS)
    assert os.environ.get("NUMBA_NUM_THREADS") == before
    assert set(got.values()) == {1}


@pytest.mark.slow
def test_taylor_sweep_external_scheduler_and_worker(tmp_path, fmu_cache):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    sched_file = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
             "--no-dashboard", "--scheduler-file", str(sched_file)],
            cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert sched_file.exists(), "dask scheduler did not start within 60 s"
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "worker", "--scheduler-file", str(sched_file),
             "--nthreads", "1", "--nworkers", "1", "--no-dashboard", "--local-directory",
             str(tmp_path / "dask-worker")],
            cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        from distributed import Client
        with Client(address, timeout="30s") as c:
            c.wait_for_workers(1, timeout=60)
        res = run_sweep(load_sweep(taylor_sweep(tmp_path)), scheduler=address, cache=fmu_cache)
        check_taylor(res)
        assert res["cluster"] == {"scheduler": address}
        assert {m["pid"] for m in res["members"]} - {os.getpid()}     # ran in the worker process
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


@pytest.mark.slow
def test_member_with_a_bad_value_fails_alone(tmp_path, fmu_cache, cluster):
    # 0.01 kg/m2 passes the case checks but is far beyond the explicit limit (rho c dt/m = 30):
    # the run refuses it, the other members go on.
    s = sweep_of_taylor(tmp_path, "bad", {"structure.parameters.surface_density": [100.0, 0.01, 30.0]})
    res = run_sweep(load_sweep(s), scheduler=cluster.scheduler_address, cache=fmu_cache)
    rows = _rows(res["csv"])
    assert [r["status"] for r in rows] == ["completed", "failed", "completed"]
    assert "StabilityError" in rows[1]["message"] and "dt" in rows[1]["message"]
    assert rows[1]["v.peak"] == ""
    assert float(rows[0]["v.peak"]) > 0 and float(rows[2]["v.peak"]) > 0
    summ = json.loads((tmp_path / "bad" / "m001" / "summary.json").read_text())
    assert summ["status"] == "failed"            # so that --resume runs it again


@pytest.mark.parametrize("key, value, named", [
    # a value out of the range the unit declares (rigid_body: surface_density > 0)
    ("structure.parameters.surface_density", -1.0,
     "[structure.parameters] surface_density: expected a finite number > 0"),
    ("coupling.sequence", "backwards", "[coupling] sequence"),
    ("fluid.parameters.no_such_parameter", 1.0, "no parameter 'no_such_parameter'"),
])
def test_bad_key_or_value_exits_2_before_anything_runs(tmp_path, capsys, fmu_cache, key, value,
                                                       named):
    s = sweep_of_taylor(tmp_path, "o", {key: [value]})
    assert main(["sweep", str(s), "--cache", str(fmu_cache)]) == 2
    err = capsys.readouterr().err
    assert "member m000" in err and named in err and "Traceback" not in err
    assert not (tmp_path / "o" / "m000").exists()


@pytest.mark.slow
def test_resume_after_interrupt(tmp_path, fmu_cache, cluster):
    # run from the repository's folder, resumed from the tests' (the sweep's case and output
    # folder are relative to the sweep file, so both find the same members)
    # five members of 6,000 steps on one worker, one after the other: interrupted after the first
    # (with three of 1,500 the rest could finish before the interrupt landed: seen once)
    s = sweep_of_taylor(tmp_path, "long", {"fluid.parameters.P0": [1.0e6, 2.0e6, 3.0e6, 4.0e6, 5.0e6],
                                           "time.end": [1.2e-3]})
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.Popen([sys.executable, "-m", "orchestrator", "sweep", str(s), "--workers", "1",
                          "--cache", str(fmu_cache), "--no-plots"], cwd=REPO, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = tmp_path / "long" / "m000" / "summary.json"
    try:
        # the interrupt must land after the first member: wait for it however loaded the machine
        # is (the deadline only guards against a hang)
        deadline = time.monotonic() + 1200
        while time.monotonic() < deadline and p.poll() is None:
            try:
                if json.loads(first.read_text())["status"] == "completed":
                    break
            except (OSError, ValueError, KeyError):
                pass
            time.sleep(0.05)
        assert p.poll() is None, "the sweep ended before it could be interrupted"
        assert json.loads(first.read_text())["status"] == "completed", "m000 did not complete"
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, err
    assert "cancelled" in out and "m000" in out     # the table of what finished
    rows = {r["member"]: r for r in _rows(tmp_path / "long" / "sweep.csv")}
    done = {k for k, r in rows.items() if r["status"] == "completed"}
    assert "m000" in done and len(done) < 5           # the others cancelled
    assert {r["status"] for r in rows.values()} == {"completed", "cancelled"}
    h5 = {k: (tmp_path / "long" / k / "results.h5").stat().st_mtime_ns for k in done}
    res = run_sweep(load_sweep(s), resume=True, scheduler=cluster.scheduler_address,
                    cache=fmu_cache, plots=False)
    assert res["status"] == {"completed": 5}
    # the members completed before the interrupt were not run again, the others were
    assert {k: (tmp_path / "long" / k / "results.h5").stat().st_mtime_ns for k in done} == h5
    assert {m["member"] for m in res["members"] if m.get("resumed")} == done
    peaks = [float(_rows(res["csv"])[i]["v.peak"]) for i in range(5)]
    assert peaks == pytest.approx(peaks[0] * np.arange(1, 6), rel=1e-9)   # linear in P0


_SPHERE_CASE = """
        [structure]
        unit = "rigid_body"
        mesh = { generator = "sphere", radius = 1.0, n_cells_target = 150 }
        parameters = { mass = 4000.0 }
        [fluid]
        unit = "daa_fluid"
        parameters = { rho = 1000.0, c = 1500.0, order = "daa2", theta = 1.0e-4, P0 = 1.0e6, direction = [1.0, 0.0, 0.0], standoff = [-1.0, 0.0, 0.0] }
        [coupling]
        dt = 2.0e-5
        loads = "conservative"
        [time]
        end = 1.0e-3
        [[probes]]
        name = "vx"
        field = "v"
        point = [1.0, 0.0, 0.0]
        component = "x"
        [output]
        plots = false
        fields = false
        """


@pytest.mark.slow
def test_members_share_one_bem_assembly(tmp_path, fmu_cache, cluster, monkeypatch):
    """The client sets the fluid FMU up once through FMI (which assembles its operator into the
    unit's cache, $UNDEX_CACHE/bem); the members then read that file and none assembles it again."""
    monkeypatch.setenv("UNDEX_CACHE", str(tmp_path / "undex_cache"))
    _write(tmp_path, "sphere.toml", _SPHERE_CASE)
    s = _write(tmp_path, "s.toml", f"""
        [sweep]
        case = "sphere.toml"
        [[sweep.vary]]
        key = "fluid.parameters.P0"
        values = [1.0e6, 2.0e6, 3.0e6]
        [output]
        dir = "{tmp_path / 'o'}"
        """)
    sweep = load_sweep(s)
    bem = tmp_path / "undex_cache" / "bem"
    assert not bem.exists()
    prep = prepare(sweep, sweep.members, fmu_cache, log=lambda *a: None)
    (warm,) = prep["warm_up"]             # one distinct fluid FMU: one set-up, in the client
    assert warm["role"] == "fluid" and warm["member"] == "m000" and warm["members"] == 3
    (f,) = bem.glob("bem-*.npz")
    st0 = f.stat()
    res = run_sweep(sweep, scheduler=cluster.scheduler_address, cache=fmu_cache)
    assert res["status"] == {"completed": 3}
    assert len(res["warm_up"]) == 1
    assert list(bem.glob("bem-*.npz")) == [f]
    st = f.stat()
    # a member that assembled would have replaced the file (os.replace: a new inode); the members
    # (and the second set-up) did read it (a cache hit touches the file)
    assert st.st_ino == st0.st_ino
    assert st.st_mtime_ns > st0.st_mtime_ns
    assert {m["pid"] for m in res["members"]} - {os.getpid()}


def test_dense_operator_too_large_for_the_machine_stops_the_sweep(tmp_path, capsys, fmu_cache, monkeypatch):
    """A member asking for operator = dense on a machine without the memory for it: exit 2 before any
    member runs, the message naming the member, the parameter and the memory (bem.check_dense_fits;
    psutil patched to report 0.1 MB available), no traceback."""
    import psutil
    monkeypatch.setenv("UNDEX_CACHE", str(tmp_path / "undex_cache"))
    _write(tmp_path, "sphere.toml", _SPHERE_CASE.replace('order = "daa2",', 'order = "daa2", operator = "dense",'))
    s = _write(tmp_path, "s.toml", f"""
        [sweep]
        case = "sphere.toml"
        [[sweep.vary]]
        key = "fluid.parameters.P0"
        values = [1.0e6, 2.0e6]
        [output]
        dir = "{tmp_path / 'o'}"
        """)
    real = psutil.virtual_memory()
    monkeypatch.setattr(psutil, "virtual_memory", lambda: real._replace(available=10**5))
    assert main(["sweep", str(s), "--cache", str(fmu_cache)]) == 2
    err = capsys.readouterr().err
    assert "sphere.toml: member m000: [fluid.parameters]: " in err, err
    assert "operator = 'dense'" in err and "GB" in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "o" / "m000").exists()


def test_charge_geometry_and_shock_factors():
    xc, e = charge_geometry([1.0, 2.0, 3.0], 4.0, angle=0.0)
    assert np.allclose(e, [1, 0, 0]) and np.allclose(xc, [-3.0, 2.0, 3.0])
    xc, e = charge_geometry([0.0, 0.0, 0.0], 2.0, angle=90.0, axis=[1, 0, 0], toward=[1, 0, 1])
    assert np.allclose(e, [0, 0, 1]) and np.allclose(xc, [0, 0, -2.0])   # right under the target
    xc, e = charge_geometry([0.0, 0.0, 0.0], 2.0, angle=30.0)
    assert np.allclose(e, [math.cos(math.pi / 6), 0, 0.5])
    # W = 100 kg at 5 m straight below: √W/R = 2, KSF = SF (1 + sin 90°)/2 = SF
    sf = shock_factors(100.0, [0, 0, -5.0], [0, 0, 0], structure_points=[[0, 0, -1.0], [0, 0, 0]])
    assert sf["shock_factor"] == pytest.approx(2.0)
    assert sf["keel_shock_factor"] == pytest.approx(2.0)
    assert sf["hull_shock_factor"] == pytest.approx(10 / 4)           # nearest hull point at 4 m
    side = shock_factors(100.0, [-5.0, 0, 0], [0, 0, 0])              # level with the target
    assert side["keel_shock_factor"] == pytest.approx(1.0)            # (1 + sin 0)/2 = 1/2
    with pytest.raises(ValueError, match="distance"):
        charge_geometry([0, 0, 0], -1.0)


def test_shipped_example_sweep_loads():
    sw = load_sweep("paper_5_1_standoff")
    assert [m.values["charge.distance"] for m in sw.members] == [22.29, 15.0, 10.0, 7.0]
    p = sw.members[0].case.fluid.parameters
    assert p["history"] == "charge" and p["charge"] == pytest.approx([-22.99, 0.0, 0.0])
    # members side by side on the cores: each steps its units in turn, not both at once
    assert {m.case.coupling.sequence for m in sw.members} == {"fluid_first"}


def test_charge_sweep_sets_the_fluid(tmp_path):
    s = _write(tmp_path, "c.toml", """
        [sweep]
        case = "paper_5_1_longitudinal"
        [sweep.charge]
        target = [-0.7, 0.0, 0.0]
        distance = 5.0
        W = 1.0
        [[sweep.vary]]
        key = "charge.angle"
        values = [0.0, 90.0]
        [[sweep.vary]]
        key = "charge.W"
        values = [1.0, 4.0]
        """)
    sw = load_sweep(s)
    assert [m.values for m in sw.members] == [{"charge.angle": a, "charge.W": w}
                                             for a in (0.0, 90.0) for w in (1.0, 4.0)]
    p = sw.members[3].case.fluid.parameters
    assert p["W"] == 4.0 and p["standoff"] == [-0.7, 0.0, 0.0]
    assert np.allclose(p["direction"], [0, 0, 1]) and np.allclose(p["charge"], [-0.7, 0, -5.0])
    assert "charge.angle = 90.0" in sw.members[3].case.text


@pytest.mark.slow
def test_lost_worker_member_runs_again(tmp_path, fmu_cache, cluster):
    """A worker process killed while it runs a member: Dask runs the member again elsewhere."""
    import threading

    from distributed import Client

    s = sweep_of_taylor(tmp_path, "lost", {"fluid.parameters.P0": [1.0e6, 2.0e6],
                                           "time.end": [1.0e-3]})
    out = {}
    th = threading.Thread(target=lambda: out.update(res=run_sweep(
        load_sweep(s), scheduler=cluster.scheduler_address, cache=fmu_cache, plots=False,
        log=lambda *a: None)))
    killed = None
    with Client(cluster.scheduler_address) as client:
        pids = client.run(os.getpid)
        th.start()
        deadline = time.monotonic() + 600      # a hang guard, not a timing
        while killed is None and time.monotonic() < deadline and th.is_alive():
            busy = [w for w, keys in client.processing().items()
                    if any("undex-lost-m000" in str(k) for k in keys)]
            if busy and (tmp_path / "lost" / "m000" / "results.h5").exists():
                killed = pids[busy[0]]
                os.kill(killed, signal.SIGKILL)
            time.sleep(0.05)
        th.join(timeout=1200)
    assert killed is not None, "m000 was never seen running"
    res = out["res"]
    assert res["status"] == {"completed": 2}
    m0 = next(m for m in res["members"] if m["member"] == "m000")
    assert m0["pid"] != killed
    # sweep.json records the lost attempt and the retry on another worker
    lost, retry = m0["attempts"]
    assert lost["pid"] == killed and lost["status"] == "lost" and "ended" not in lost
    assert retry["pid"] == m0["pid"] and retry["status"] == "completed"
    assert retry["worker"] != lost["worker"]
    saved = json.loads((tmp_path / "lost" / "sweep.json").read_text())
    assert next(m for m in saved["members"] if m["member"] == "m000")["attempts"] == m0["attempts"]
    assert json.loads((tmp_path / "lost" / "m000" / "summary.json").read_text())["status"] == "completed"
