"""Nothing lost when runs collide: one run per output folder (the folder lock), a cache path with
non-ASCII characters, a disk that fills, a resume after the case file changed, and the smaller
guards (a probe far from the body, a refused unit's status).

The subprocess tests run the CLI as a user would (``python -m orchestrator``), so that a crash
(a segmentation fault) is a failed assertion and not the end of the test session.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest
import tomli_w

from orchestrator.run.case import shipped_cases
from orchestrator.cli import main
from orchestrator.lock import NAME as LOCK, FolderInUse, FolderLock

DT = 2.0e-7       # taylor_plate's communication step, s


def taylor(tmp_path, steps: int, every: int = 10, name="case.toml", **probe) -> Path:
    """taylor_plate (rigid plate, plane wave: 49 points, 36 elements) ending after ``steps``."""
    data = tomllib.loads(shipped_cases()["taylor_plate"].read_text())
    data["time"]["end"] = steps * DT
    data["output"]["every"] = every
    if probe:
        data["probes"].append({"name": "far", "unit": "structure", "field": "v",
                               "component": "x", **probe})
    p = tmp_path / name
    p.write_text(tomli_w.dumps(data))
    return p


def cli(*args, env=None, **kw) -> subprocess.Popen:
    env = dict(os.environ if env is None else env, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "orchestrator", *map(str, args)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def complete(out: Path, steps: int, every: int) -> None:
    """The folder holds one whole run: summary completed, every recorded step, real geometry."""
    summ = json.loads((out / "summary.json").read_text())
    assert summ["status"] == "completed" and summ["steps"] == steps, summ
    with h5py.File(out / "results.h5", "r") as f:
        assert f["time"].shape[0] == steps // every + 1
        assert np.ptp(f["structure/x0"][()], axis=0).max() > 0.5       # the 1 m plate, not zeros
        assert f["structure/u"].shape[0] == f["time"].shape[0]
    with h5py.File(out / "results.vtkhdf", "r") as f:
        assert "VTKHDF" in f
    assert not (out / LOCK).exists()


# --- one run per output folder ------------------------------------------------------------------

def test_second_run_into_a_held_folder_is_refused(tmp_path, fmu_cache, capsys):
    """A folder held by a running run (here: this process holds its lock): a second run exits 2
    naming the folder and the holder, before it writes anything (and before it says whose
    results the folder holds)."""
    case = taylor(tmp_path, 20)
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.h5").write_bytes(b"the running run's results")
    (out / "summary.json").write_text('{"case": "another_case"}')   # said before whose results
    with FolderLock(out, what="undex run first.toml"):
        rc = main(["run", str(case), "--out", str(out), "--cache", str(fmu_cache), "--no-plots"])
        err = capsys.readouterr().err
        assert rc == 2, err
        assert f"output folder {out} is in use by another run (pid {os.getpid()} on host" in err, err
        assert "undex run first.toml" in err and "Traceback" not in err
        assert (out / "results.h5").read_bytes() == b"the running run's results"
    assert not (out / LOCK).exists()


@pytest.mark.slow
def test_resume_obeys_the_lock_and_warns_of_an_edited_case(tmp_path, fmu_cache, capsys):
    """--resume into a held folder exits 2; resumed after the case file's end time was edited, the
    run warns naming the key and says where it resumed (the stored case is the one run)."""
    case = taylor(tmp_path, 100)
    out = tmp_path / "out"
    assert main(["run", str(case), "--out", str(out), "--cache", str(fmu_cache), "--no-plots",
                 "--checkpoint-every", "40"]) == 0
    capsys.readouterr()
    with FolderLock(out):
        assert main(["run", "--resume", str(out), "--no-plots"]) == 2
        assert f"output folder {out} is in use by another run" in capsys.readouterr().err
    text = case.read_text()
    case.write_text(text.replace(f"end = {100 * DT!r}", f"end = {300 * DT!r}").replace(
        "every = 10", "every = 5"))
    assert main(["run", "--resume", str(out), "--no-plots"]) == 0
    cap = capsys.readouterr()
    assert (f"warning: {case} changed since the checkpoint was written (output.every, time.end "
            "differ): the run resumes with the case stored in the checkpoint") in cap.err, cap.err
    assert "resumed at step 80 (t = 1.6e-05 s), 20 steps to step 100" in cap.out, cap.out
    complete(out, 100, 10)


def test_stale_lock_of_a_killed_run_is_taken_over(tmp_path, capsys):
    """A run killed with SIGKILL leaves its lock file; the next run takes it over and says whose."""
    out = tmp_path / "out"
    code = (f"import os, signal; from orchestrator.lock import FolderLock; "
            f"FolderLock({str(out)!r}, what='killed run').acquire(); "
            "os.kill(os.getpid(), signal.SIGKILL)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True)
    assert p.returncode == -signal.SIGKILL
    owner = json.loads((out / LOCK).read_text())
    assert owner["what"] == "killed run"
    with FolderLock(out) as lock:
        assert lock.stale["pid"] == owner["pid"]
        with pytest.raises(FolderInUse, match="in use by another run"):
            FolderLock(out).acquire()     # a second descriptor, even in this process
    assert not (out / LOCK).exists()


@pytest.mark.slow
def test_two_runs_started_together(tmp_path, fmu_cache):
    """Two `undex run` into one folder at once: one runs to a complete result, the other exits 2
    naming the folder and the run holding it, without a traceback (or, if the first had finished
    before the second started, both complete). tests/benchmarks/bench_collide.py repeats it."""
    steps = 300
    case = taylor(tmp_path, steps)
    out = tmp_path / "out"
    runs = [cli("run", case, "--out", out, "--cache", fmu_cache, "--no-plots") for _ in range(2)]
    res = [(p.wait(120), p.stderr.read()) for p in runs]
    rcs = [rc for rc, _ in res]
    assert sorted(rcs) in ([0, 2], [0, 0]), res
    assert not any("Traceback" in err for _, err in res), res
    if 2 in rcs:
        err = res[rcs.index(2)][1]
        assert f"output folder {out} is in use by another run (pid {runs[rcs.index(0)].pid}" in err
    complete(out, steps, 10)


# --- a cache path with non-ASCII characters -----------------------------------------------------

@pytest.mark.slow
def test_non_ascii_cache_path(tmp_path, fmu_cache):
    """UNDEX_CACHE=/…/cacheü: the FMUs are unpacked there and run (pythonfmu reads only "%20" of
    the file URI fmpy writes: given as such it found no slave and crashed in fmi2Instantiate)."""
    case = taylor(tmp_path, 20)
    env = dict(os.environ, UNDEX_CACHE=str(tmp_path / "cacheü hömé"))
    p = cli("run", case, "--out", tmp_path / "out", "--cache", fmu_cache, "--no-plots", env=env)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    assert list((tmp_path / "cacheü hömé" / "unpacked").iterdir())
    complete(tmp_path / "out", 20, 10)


def test_resource_uri_for_pythonfmu(tmp_path):
    from orchestrator.fmu.pythonfmu import ResourcePathError, pythonfmu_decoded, resource_uri
    d = tmp_path / "cacheü a#b%41"
    (d / "resources").mkdir(parents=True)
    assert resource_uri(d) == (d / "resources").as_uri()          # not pythonfmu: RFC 8089
    with pytest.raises(ResourcePathError, match="no slave to load"):
        resource_uri(d, pythonfmu=True)   # a pythonfmu binary without its slave: refused
    (d / "resources" / "slavemodule.txt").write_text("m")
    with pytest.raises(ResourcePathError, match="no slave to load"):
        resource_uri(d)                   # names a module that is not there: refused, not called
    (d / "resources" / "m.py").write_text("")
    uri = resource_uri(d)
    assert uri.startswith("file://") and pythonfmu_decoded(uri) == str(d / "resources")
    bad = tmp_path / "x%20y"
    (bad / "resources").mkdir(parents=True)
    (bad / "resources" / "slavemodule.txt").write_text("m")
    (bad / "resources" / "m.py").write_text("")
    with pytest.raises(ResourcePathError, match="%20"):
        resource_uri(bad)


# --- a disk that fills --------------------------------------------------------------------------

@pytest.fixture
def small_disk(tmp_path):
    """mount(size) -> a tmpfs of that size (skipped where this process may not mount one)."""
    mounted = []

    def mount(size: str) -> Path:
        d = tmp_path / f"disk{len(mounted)}"
        d.mkdir()
        if os.geteuid() != 0:
            pytest.skip("mounting a small tmpfs needs root")
        p = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(d)],
                           capture_output=True, text=True)
        if p.returncode:
            pytest.skip(f"cannot mount a tmpfs here: {p.stderr.strip()}")
        mounted.append(d)
        return d
    yield mount
    for d in mounted:
        subprocess.run(["umount", "-l", str(d)], check=False)


@pytest.mark.slow
@pytest.mark.parametrize("size, every, where", [("1m", 1, "results.h5"),
                                                 ("1m", 5, "results.vtkhdf")])
def test_full_disk(tmp_path, fmu_cache, small_disk, size, every, where):
    """The output folder on a 1 MB tmpfs: the results fill it while recording (every step
    recorded) or the viewer file does (every fifth): exit 1 with one message naming the file and
    the space, no traceback, summary.json valid and failed, every step recorded readable, no file
    left cut short. (Before: a traceback blaming the unit, a 0-byte summary.json, exit 139.)"""
    disk = small_disk(size)
    case = taylor(tmp_path, 300 if every == 1 else 600, every=every)
    out = disk / "out"
    p = cli("run", case, "--out", out, "--cache", fmu_cache, "--no-plots")
    _, err = p.communicate(timeout=180)
    assert p.returncode == 1, err
    assert "Traceback" not in err and err.count("error:") == 1, err
    assert f"error: no space left on device for {out / where}" in err and " MB free" in err, err
    summ = json.loads((out / "summary.json").read_text())
    assert summ["status"] == "failed" and "no space left on device" in summ["message"]
    with h5py.File(out / "results.h5", "r") as f:
        n = f["time"].shape[0]
        t = f["time"][()]
        assert n > 10 and np.all(np.diff(t) > 0)
        assert all(f[k].shape[0] >= n for k in ("structure/u", "fluid/p", "probes/velocity_x"))
        assert np.all(np.isfinite(f["structure/u"][:n]))
    csv = out / "probes.csv"
    if csv.exists():
        assert len(csv.read_text().splitlines()) == n + 1
    else:
        # how full the results left the disk depends on when the recorder flushed, which a long
        # unit call (a loaded machine) brings forward: the CSV may not fit, and then says so
        assert f"no space left on device for {csv}" in summ.get("output_error", ""), summ
    assert not list(out.glob("*.part")) and not list(out.glob("*.tmp"))


# --- smaller guards -----------------------------------------------------------------------------

def test_probe_far_from_the_body_warns_and_records_where_it_reads(tmp_path, fmu_cache, capsys):
    case = taylor(tmp_path, 10, point=[100.0, 0.0, 0.0])
    out = tmp_path / "out"
    assert main(["run", str(case), "--out", str(out), "--cache", str(fmu_cache), "--no-plots"]) == 0
    err = capsys.readouterr().err
    assert f"warning: {case}: probe 'far' at [100.0, 0.0, 0.0] is 100 m from the nearest structure " \
           "point (#24 at [0.0, 0.0, 0.0], 600 element sizes away)" in err, err
    assert "probe 'velocity_x'" not in err
    with h5py.File(out / "results.h5", "r") as f:
        loc = json.loads(f.attrs["probe_locations"])
    assert loc["far"]["index"] == 24 and loc["far"]["distance"] == pytest.approx(100.0)
    assert loc["velocity_x"]["distance"] == 0.0 and loc["far"]["point"] == [0.0, 0.0, 0.0]


def test_refused_dense_operator_is_recorded_as_refused(tmp_path, fmu_cache, capsys, monkeypatch):
    """The fluid unit refuses operator = "dense" on a machine without the memory for it (psutil
    patched to report 0.1 MB available): exit 2, and summary.json says "refused", not "failed"."""
    import psutil
    data = {"structure": {"unit": "rigid_body", "parameters": {"mass": 4000.0},
                          "mesh": {"generator": "sphere", "radius": 1.0, "n_cells_target": 150}},
            "fluid": {"unit": "daa_fluid", "parameters": {
                "rho": 1000.0, "c": 1500.0, "order": "daa2", "operator": "dense", "theta": 1.0e-4,
                "P0": 1.0e6, "direction": [1.0, 0.0, 0.0], "standoff": [-1.0, 0.0, 0.0]}},
            "coupling": {"dt": 2.0e-5, "loads": "conservative"}, "time": {"end": 1.0e-4},
            "output": {"plots": False, "fields": False}}
    case = tmp_path / "sphere.toml"
    case.write_text(tomli_w.dumps(data))
    real = psutil.virtual_memory()
    monkeypatch.setattr(psutil, "virtual_memory", lambda: real._replace(available=10**5))
    out = tmp_path / "out"
    assert main(["run", str(case), "--out", str(out), "--cache", str(fmu_cache)]) == 2
    err = capsys.readouterr().err
    assert "operator = 'dense'" in err and "GB" in err and "Traceback" not in err, err
    summ = json.loads((out / "summary.json").read_text())
    assert summ["status"] == "refused" and "operator = 'dense'" in summ["message"], summ


# --- stop requests before the time loop -----------------------------------------------------------

def _catches_sigterm(pid: int) -> bool:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    return False


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="reads /proc (Linux)")
def test_sigterm_handler_is_installed_before_the_heavy_imports(tmp_path, fmu_cache):
    """By the time `undex run` has loaded numpy it already catches SIGTERM (it used to install the
    handler once the case was loaded: SIGTERM in the first ~0.5 s killed it, exit 143); a SIGTERM
    then stops it with exit 130."""
    case = taylor(tmp_path, 20)
    p = cli("run", case, "--out", tmp_path / "out", "--cache", fmu_cache, "--no-plots")
    deadline = time.monotonic() + 60
    while "numpy" not in Path(f"/proc/{p.pid}/maps").read_text() and time.monotonic() < deadline:
        time.sleep(0.002)
    caught = _catches_sigterm(p.pid)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert caught, "numpy was loaded before the SIGTERM handler was installed"
    assert p.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err


def test_sigterm_during_a_build_stops_at_once(tmp_path):
    """SIGTERM while an FMU is being built (in the cache's build/ folder, not /tmp): exit 130 well
    before the build would have ended, nothing left in the system's temporary folder, and what the
    abandoned build left in build/ is removed as stale by the next build."""
    from orchestrator.fmu.builds import clean_stale_builds
    case = taylor(tmp_path, 20)
    cache, tmp = tmp_path / "cache", tmp_path / "tmp"
    tmp.mkdir()
    env = dict(os.environ, UNDEX_CACHE=str(cache), TMPDIR=str(tmp))
    p = cli("build", case, "--cache", tmp_path / "fmus", env=env)
    deadline = time.monotonic() + 60
    while not list((cache / "build").glob("build-*/stage")) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert p.poll() is None, p.communicate()
    tic = time.monotonic()
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    stopped = time.monotonic() - tic
    assert p.returncode == 130, err
    assert stopped < 5.0, f"took {stopped:.1f} s to stop (a build takes several)"
    assert not list(tmp.iterdir())
    assert not list((tmp_path / "fmus").glob("*.fmu"))
    clean_stale_builds(cache / "build")
    assert not list((cache / "build").iterdir())


def test_sweep_into_a_held_folder_is_refused(tmp_path, capsys):
    """A second sweep into a sweep's output folder exits 2 before it touches a member folder."""
    taylor(tmp_path, 20)
    out = tmp_path / "sweep_out"
    s = tmp_path / "s.toml"
    s.write_text(tomli_w.dumps({"sweep": {"case": "case.toml", "vary": [
        {"key": "fluid.parameters.P0", "values": [1.0e6, 2.0e6]}]}, "output": {"dir": str(out)}}))
    with FolderLock(out, what="undex sweep s.toml"):
        assert main(["sweep", str(s)]) == 2
    err = capsys.readouterr().err
    assert f"output folder {out} is in use by another run" in err and "undex sweep s.toml" in err
    assert sorted(p.name for p in out.iterdir()) == []
