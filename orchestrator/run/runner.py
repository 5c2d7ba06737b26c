"""Run a case: build or locate the two FMUs, check them, couple them, write results and plots.

:func:`run_case` puts the pieces together: the units (``orchestrator.units``: build, check, open),
the master and its coupling, the recorder (``orchestrator.recorder``), the time loop
(:func:`time_loop`), the post-processing (:func:`post_process`) and the summary, written once at
the end (also when the run fails or is interrupted).
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import h5py

import interface.contract as contract_module

from ..coupling.scheme import choose_sequence, make_scheme, stability
from ..errors import StabilityError, UnitError, UnitInputError
from ..fmu import worker
from ..fmu.cache import cache_root
from ..outputs import report
from ..outputs.diskspace import OutputError, disk_full, is_disk_full, remove_partial, write_text_atomic
from .case import Case, CaseError, check_folder
from ..lock import FolderInUse, FolderLock, describe
from .master import Master
from .monitor import DivergenceError, DivergenceMonitor
from .units import build_case, check_units, open_units


@dataclass
class RunState:
    """How far a run got: ``status`` (completed | interrupted | diverged | failed | refused),
    its ``message``, the completed communication steps and the stability estimate."""

    status: str = "completed"
    message: str = ""
    done: int = 0
    stability: dict | None = None


def make_master(case: Case, s, f) -> Master:
    """The master coupling structure ``s`` and fluid ``f`` by the scheme ``case.coupling`` names
    (``sequence = "auto"``: fluid first until :func:`choose_sequence` has seen the units)."""
    c = case.coupling
    if c.sequence == "auto":
        c = dataclasses.replace(c, sequence="fluid_first")
    return Master(s, f, scheme=make_scheme(c), loads=c.loads, support=c.support_radius,
                  normal_cos_min=c.normal_cos_min)


def choose_case_sequence(case: Case, master: Master) -> tuple[Case, str]:
    """``[coupling] sequence = "auto"`` chosen once the units are set up (their m_area, rho, c and
    look-ahead outputs known): the case with the sequence it runs, the master's scheme made for it,
    and why (``coupling.scheme.choose_sequence``). A case naming its sequence comes back as it is."""
    c = case.coupling
    sequence, why = choose_sequence(c, master.structure, master.fluid, dt=case.max_dt)
    if c.sequence != "auto":
        return case, why
    case = dataclasses.replace(case, coupling=dataclasses.replace(c, sequence=sequence))
    if sequence != "fluid_first":                       # make_master's provisional scheme otherwise
        master.scheme = make_scheme(case.coupling)     # no memory yet: nothing has stepped
    return case, f"auto: {why}"


def check_stability(case: Case, master: Master) -> dict:
    """The explicit coupling's stability estimate (``coupling.scheme.stability``); refuses a case
    beyond the limit (StabilityError, unless ``[coupling] check_stability = false``) and warns near
    it."""
    info = stability(case.coupling, master.structure, master.fluid, case.path, dt=case.max_dt)
    if case.coupling.check_stability:
        if info["status"] == "unstable":
            raise StabilityError(info["message"])
        if info["status"] == "warning":
            print(f"warning: {info['message']}", file=sys.stderr)
    return info


#: BLAS threads while the units step: OpenBLAS's idle threads spin after each call (a mat-vec of
#: the DAA fluid) and take the cores from the shell's kernels and from other jobs; with one, the
#: default case's time loop runs several times faster on a loaded machine, and at about the same
#: wall time on half the CPU on an idle one (docs/performance.md). The environment's own choice
#: (``THREAD_VARS``) is kept.
LOOP_BLAS_THREADS = 1
THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def loop_threads():
    """BLAS limited to ``LOOP_BLAS_THREADS`` inside (threadpoolctl), unless one of ``THREAD_VARS``
    is set."""
    if any(os.environ.get(k) for k in THREAD_VARS):
        yield
        return
    from threadpoolctl import threadpool_limits
    with threadpool_limits(LOOP_BLAS_THREADS, user_api="blas"):
        yield


def time_loop(case: Case, master: Master, monitor, recorder, ckpt, state: RunState, progress) -> None:
    """Step from the checkpoint (or the start) to the end, checking each step for divergence,
    recording every ``[output] every``-th and the last, checkpointing; a stop request (SIGINT,
    SIGTERM: ``fmu.STOP``) ends it after the current step with KeyboardInterrupt."""
    every, n = case.output.every, case.n_steps
    dts = case.step_sizes()             # [time] schedule: the step of every step
    state.done = ckpt.restore(master)   # completed steps: 0 unless resumed from a checkpoint
    recorder.last = state.done - state.done % every
    if state.done == 0:
        recorder.record(0)
    _stop_check()
    bar = _progress(n, case.name, progress)
    if bar is not None:
        bar.update(state.done)
    with loop_threads():
        for step in range(state.done + 1, n + 1):
            dt = float(dts[step - 1])
            master.step(dt)
            monitor.check(master, step, dt)     # DivergenceError: the bad step is not recorded
            state.done = step
            if step % every == 0 or step == n:
                recorder.record(step)
            stop = worker.STOP.is_set()
            ckpt.after_step(step, master, recorder.writer, case, stopping=stop)  # a stop can be resumed
            if stop:
                raise KeyboardInterrupt
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()


def run_case(case: Case, *, cache=None, progress=None, plots=None, paths=None,
             checkpoint_every: int | None = None, resume=None, run_as: str = "") -> dict:
    """Run ``case``; returns the summary. Results go to ``case.output.dir``.

    ``checkpoint_every``: write a checkpoint every N communication steps; ``resume``: a
    :class:`orchestrator.run.checkpoint.Checkpoint` of this output folder to continue from. The
    folder is locked for the whole run (``orchestrator.lock``: FolderInUse if another run holds it);
    ``run_as`` names this run to the others (default: its command line)."""
    t_wall = time.perf_counter()
    check_folder(case.output.dir, f"{case.path}: [output] dir")    # before anything is built
    try:
        lock = FolderLock(case.output.dir, what=run_as).acquire()   # one run per folder, to the end
    except FolderInUse:
        raise
    except CaseError as exc:
        raise CaseError(f"{case.path}: {exc}") from None
    if lock.stale:
        print(f"warning: {case.output.dir}: took over the lock of a run that is gone "
              f"({describe(lock.stale)})", file=sys.stderr)
    try:
        return _run_locked(case, t_wall, cache=cache, progress=progress, plots=plots, paths=paths,
                           checkpoint_every=checkpoint_every, resume=resume)
    finally:
        lock.release()


def _stop_check() -> None:
    """KeyboardInterrupt if a stop was requested (SIGINT/SIGTERM) while the run was preparing."""
    if worker.STOP.is_set():
        raise KeyboardInterrupt("stop requested before the time loop")


def _run_locked(case: Case, t_wall: float, *, cache, progress, plots, paths, checkpoint_every,
                resume) -> dict:
    """:func:`run_case` once its output folder is locked."""
    from .checkpoint import Checkpointer
    paths = paths or build_case(case, cache)
    t_build = time.perf_counter() - t_wall
    _stop_check()
    check_units(paths, cache=cache_root())
    s, f, ps, pf = open_units(case, paths)
    master = make_master(case, s, f)
    out = Path(case.output.dir)
    ckpt = Checkpointer(out, checkpoint_every, resume)
    ckpt.check_units((s, f))
    h5 = out / "results.h5"
    state, recorder, monitor, diagnostics = RunState(), None, None, None
    try:
        _stop_check()
        master.setup(ps, pf, case.time.start)
        case, why = choose_case_sequence(case, master)
        state.stability = check_stability(case, master)
        state.stability["sequence_choice"] = why
        diagnostics = report.unit_diagnostics(master, case.coupling.dt)
        monitor = master.monitor = DivergenceMonitor(master)
        from ..outputs.recorder import Recorder
        recorder = Recorder(case, master, monitor, paths, ckpt, h5)
        time_loop(case, master, monitor, recorder, ckpt, state, progress)
    except KeyboardInterrupt:
        state.status, state.message = "interrupted", f"interrupted after {state.done} steps"
        if s._hung or f._hung:
            state.message += (" (a unit was abandoned inside a call; results up to the last "
                              "recorded step)")
        elif recorder is not None and recorder.last < state.done:
            recorder.record(state.done)    # the last completed step, whatever [output] every says
        raise
    except DivergenceError as exc:
        state.status, state.message = "diverged", str(exc)
        raise
    except UnitInputError as exc:      # the unit refused its input (exit 2)
        state.status, state.message = "refused", str(exc)
        raise
    except (UnitError, OutputError) as exc:
        state.status, state.message = "failed", str(exc)
        raise
    except ValueError as exc:     # bad input found once the units are up (CaseError, StabilityError, ...)
        state.status, state.message = "refused", str(exc)
        raise
    except Exception as exc:
        state.status, state.message = "failed", f"{type(exc).__name__}: {exc}"
        raise
    finally:
        summary = summarize(case, master, state, t_wall, t_build, h5)
        summary["diagnostics"] = report.final_diagnostics(master, diagnostics, state.done)
        summary["divergence_check"] = monitor.summary() if monitor is not None else None
        summary["checkpoint"] = ckpt.info()
        master.close()
        make_plots = state.status == "completed" and (case.output.plots if plots is None else plots)
        full = None
        try:
            full = _write_outputs(summary, state, recorder, h5, out, make_plots)
        finally:
            write_text_atomic(out / "summary.json", json.dumps(summary, indent=1, default=float))
    if full is not None:         # the run completed, its viewer files did not fit
        raise full
    return summary


def _write_outputs(summary: dict, state: RunState, recorder, h5: Path, out: Path,
                   plots: bool) -> OutputError | None:
    """Close the results file, post-process it and store the summary in it. A full disk on the
    way stops there: recorded in ``summary`` (and ``state``, whose status becomes failed) and
    returned; the files written before it stay."""
    if recorder is None:
        return None
    try:
        recorder.close()
        summary.update(post_process(h5, out, plots=plots))
        try:
            with h5py.File(h5, "r+") as fh:
                fh.attrs["summary"] = json.dumps(summary, default=float)
        except (OSError, RuntimeError) as exc:
            if not is_disk_full(exc):
                raise
            raise disk_full(h5, what=" (its summary attribute)") from None
    except OutputError as exc:
        if state.status == "completed":
            state.status, state.message = "failed", str(exc)
        summary.update(status=state.status, message=state.message, output_error=str(exc))
        return exc
    return None


def _output(path: Path, write, what: str = ""):
    """``write()`` (which writes ``path``); a full disk removes what it left of the file and
    raises OutputError naming it (``what``: for what, e.g. a folder's plots)."""
    try:
        return write()
    except (OSError, RuntimeError) as exc:
        if not is_disk_full(exc):
            raise
        remove_partial(path, path.with_name(path.name + ".part"))
        raise disk_full(path, what=what) from None


def post_process(h5: Path, out: Path, *, plots: bool) -> dict:
    """Figures of a results file (``report.analyse``), probes.csv, the VTKHDF/XDMF views (removed
    when no fields were recorded) and, if ``plots``, the PNG plots; their summary entries. A full
    disk: OutputError naming the file that did not fit (see :func:`_output`)."""
    from ..outputs.report import analyse
    from ..outputs.results import write_probes_csv
    from ..outputs.vtkhdf import write_vtkhdf
    from ..outputs.xdmf import write_xdmf
    summary = analyse(h5)
    summary["probes_csv"] = str(_output(out / "probes.csv", lambda: write_probes_csv(h5)))
    v = _output(h5.with_suffix(".vtkhdf"), lambda: write_vtkhdf(h5))
    summary["vtkhdf"] = str(v) if v else None
    if v is None:        # no fields recorded: drop an earlier run's viewer files
        for stale in (h5.with_suffix(".vtkhdf"), h5.with_suffix(".xdmf")):
            stale.unlink(missing_ok=True)
    summary["xdmf"] = str(_output(h5.with_suffix(".xdmf"), lambda: write_xdmf(v))) if v else None
    if plots:
        from ..outputs.plots import plot_results
        summary["plots"] = [str(p) for p in _output(out, lambda: plot_results(h5, out),
                                                    " (the PNG plots)")]
    return summary


def summarize(case: Case, master: Master, state: RunState, t_wall: float, t_build: float, h5) -> dict:
    """The run's summary.json (before post-processing): status, steps, times, timers, work,
    channels used, stability estimate and implicit iterations."""
    c = case.coupling
    summ = {"scheme": c.scheme, "case": case.name, "status": state.status, "message": state.message,
            "steps": state.done, "dt": c.dt, "t_end": getattr(master, "t", case.time.start),
            "results": str(h5), "wall_time": time.perf_counter() - t_wall, "build_time": t_build,
            "timers": master.timers.as_dict(), "work_interface": master.work_interface,
            "channels": {role: {k: unit.channel(k) for k in sorted(unit.fields)
                                if contract_module.packable(unit.role.field(k))}
                         for role, unit in (("structure", master.structure),
                                                 ("fluid", master.fluid))},
            "stability": state.stability}
    summ["coupling"] = master.scheme.diagnostics()
    if "mean" in summ["coupling"]:        # implicit: the iterations per step
        summ["iterations"] = {k: summ["coupling"][k] for k in ("accelerator", "mean", "max", "total")}
    return summ


def _progress(n, name, progress):
    if progress is False or (progress is None and not sys.stderr.isatty()):
        return None
    from tqdm import tqdm
    return tqdm(total=n, desc=name, unit="step", file=sys.stderr, mininterval=0.5)
