"""Run a case: build or locate the two FMUs, check them, couple them, write results and plots."""
from __future__ import annotations

import json
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

import interface.contract as contract_module

from .case import Case, CaseError, check_folder
from . import fmu as fmu_module
from .fmu import Unit, UnitError, default_cache
from .units import baked_mesh, build_case, check_units, fmi_parameters
from .master import Master
from .monitor import DivergenceError, DivergenceMonitor


# --- running ----------------------------------------------------------------------------------------

@dataclass
class Probe:
    name: str
    side: str
    field: str
    index: int
    direction: np.ndarray | None   # None -> scalar value or magnitude
    magnitude: bool


def nearest_index(x, point, rtol=1e-9) -> int:
    """Index of the point of ``x`` (n, 3) nearest ``point``; points whose distance is within
    ``rtol`` of the smallest count as equally near and the lowest index wins, so that a probe
    placed midway between mesh points (a structural tie) picks the same one on every machine."""
    d = np.linalg.norm(np.asarray(x, float) - np.asarray(point, float), axis=1)
    return int(np.flatnonzero(d <= d.min() * (1.0 + rtol) + 1e-300)[0])


def _probes(case: Case, master: Master) -> list[Probe]:
    out = []
    for p in case.probes:
        unit = master.s if p.unit == "structure" else master.f
        if not unit.has(p.field):
            raise CaseError(f"{case.path}: probe {p.name!r}: the {p.unit} FMU has no field "
                            f"{p.field!r} (it has: {', '.join(sorted(unit.fields))})")
        x = master.xs if p.unit == "structure" else master.xf
        n = master.ns if p.unit == "structure" else master.nf
        vec = unit.fields[p.field].ndim == 2
        per_item = unit.role.field(p.field).per_item > 0
        # a field with one value per item: the item nearest the point; a global scalar: its value
        i = nearest_index(x, p.point) if per_item else 0
        d = None
        if vec and p.component in "xyz":
            d = np.eye(3)["xyz".index(p.component)]
        elif vec and p.component == "normal":
            d = n[i].copy()
        out.append(Probe(p.name, p.unit, p.field, i, d, vec and p.component in ("magnitude", "value")))
    return out


def _probe_unit(p) -> str:
    """SI unit of a probe's field, from the contract ("" for a field the contract lacks)."""
    try:
        return contract_module.ROLES[p.unit].field(p.field).unit
    except KeyError:
        return ""


def _probe_value(pr: Probe, master: Master) -> float:
    unit = master.s if pr.side == "structure" else master.f
    a = unit.fields[pr.field][pr.index]
    if pr.direction is not None:
        return float(a @ pr.direction)
    if pr.magnitude:
        return float(np.linalg.norm(a))
    return float(a)


OPTIONAL_F = ("p_inc", "p_sca")


def run_case(case: Case, *, cache=None, progress=None, plots=None, paths=None,
             checkpoint_every: int | None = None, resume=None) -> dict:
    """Run ``case``; returns the summary. Results go to ``case.output_dir``.

    ``checkpoint_every``: write a checkpoint every N communication steps; ``resume``: a
    :class:`orchestrator.checkpoint.Checkpoint` of this output folder to continue from."""
    from .checkpoint import Checkpointer
    t_wall = time.perf_counter()
    check_folder(case.output_dir, f"{case.path}: [output] dir")    # before anything is built
    paths = paths or build_case(case, cache)
    t_build = time.perf_counter() - t_wall
    check_units(paths, cache=Path(cache) if cache else default_cache())
    s = Unit(paths["structure"], "structure", name="structure", channels=case.channels,
             step_timeout=case.step_timeout)
    f = Unit(paths["fluid"], "fluid", name="fluid", channels=case.channels,
             step_timeout=case.step_timeout)
    ps = fmi_parameters(s, case.structure.parameters, f"{case.path}: [structure.parameters]")
    pf = fmi_parameters(f, case.fluid.parameters, f"{case.path}: [fluid.parameters]")
    implicit = None
    if case.scheme == "implicit":
        from .implicit import ImplicitCoupling, ImplicitOptions
        implicit = ImplicitCoupling(ImplicitOptions.from_case(case.implicit))
    master = Master(s, f, loads=case.loads, support=case.support,
                    normal_cos_min=case.normal_cos_min, order=case.order, implicit=implicit)
    out = Path(case.output_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CaseError(f"{case.path}: output folder {out}: cannot be created "
                        f"({exc.strerror or exc})") from None
    ckpt = Checkpointer(out, checkpoint_every, resume)
    ckpt.check_units((s, f))
    h5 = out / "results.h5"
    writer = None
    status, message = "completed", ""
    stability = None
    monitor = None
    done = 0            # completed communication steps
    recorded = [-1]     # last step written to the results
    try:
        master.setup(ps, pf, case.start)
        stability = explicit_stability(case, master)
        probes = _probes(case, master)
        monitor = master.monitor = DivergenceMonitor(master)
        f_opt = [k for k in OPTIONAL_F if f.has(k)]
        series = {f"probes/{p.name}": () for p in probes}
        series.update({"balance/force_fluid": (3,), "balance/force_structure": (3,),
                       "energy/W_interface": ()})
        series.update({f"energy/{k.split('/')[1]}": () for k in monitor.energies})
        if case.fields:
            series.update({"structure/u": (s.n, 3), "structure/v": (s.n, 3), "fluid/p": (f.n,)})
            series.update({f"fluid/{k}": (f.n,) for k in f_opt})
        static = {"structure/x0": master.xs, "structure/n0": master.ns, "structure/area": master.As,
                  "fluid/xc": master.xf, "fluid/nc": master.nf, "fluid/area": master.Af}
        meshes = {role: baked_mesh(unit) for role, unit in (("structure", s), ("fluid", f))}
        if meshes["structure"] is not None:
            static["structure/cells"] = meshes["structure"][1]
        if meshes["fluid"] is not None:
            static["fluid/nodes"], static["fluid/cells"] = meshes["fluid"]
        same_mesh = (meshes["structure"] is not None and meshes["fluid"] is not None
                     and all(np.array_equal(a, b) for a, b in zip(meshes["structure"],
                                                                  meshes["fluid"])))
        overlays = {p.name: p.overlay for p in case.probes if p.overlay}
        attrs = {"case": case.text, "probe_overlays": json.dumps(overlays),
                 "probe_units": json.dumps({p.name: _probe_unit(p) for p in case.probes}),
                 "snapshots": json.dumps(list(case.snapshots)), "case_name": case.name, "case_path": str(case.path),
                 "structure_fmu": str(paths["structure"]), "structure_guid": s.guid,
                 "structure_model": s.md.modelName, "fluid_fmu": str(paths["fluid"]),
                 "fluid_guid": f.guid, "fluid_model": f.md.modelName, "dt": case.dt,
                 "coupling_order": case.order, "loads": case.loads, "same_mesh": same_mesh,
                 "scheme": case.scheme}
        writer = ckpt.results_writer(h5, series, static=static, attrs=attrs)
        s.on_long_call = f.on_long_call = writer.flush

        # output fields a probe reads that the master does not fetch every step (p_inc, p_sca):
        # fetched before the probes are evaluated, so they are of the recorded step
        stepped = {("fluid", "p"), ("structure", "u"), ("structure", "v")}
        fetch = sorted({(p.side, p.field) for p in probes
                        if (s if p.side == "structure" else f).role.field(p.field).causality
                        == "output" and (p.side, p.field) not in stepped})
        if case.fields:
            fetch = sorted(set(fetch) | {("fluid", k) for k in f_opt})

        def record():
            tic = time.perf_counter()
            for side, name in fetch:
                (s if side == "structure" else f).get(name)
            data = {f"probes/{p.name}": _probe_value(p, master) for p in probes}
            Ff, Fs = master.force_balance()
            data["balance/force_fluid"] = Ff
            data["balance/force_structure"] = Fs
            data["energy/W_interface"] = master.work_interface
            for key, value in monitor.energies.items():     # read by the monitor this step
                data[f"energy/{key.split('/')[1]}"] = value
            if case.fields:
                data["structure/u"] = master.u_s
                data["structure/v"] = master.v_s
                data["fluid/p"] = master.p_f
                for k in f_opt:
                    data[f"fluid/{k}"] = f.fields[k]         # fetched above
            writer.append(master.t, data)
            recorded[0] = done
            master.timers.output += time.perf_counter() - tic

        done = ckpt.restore(master)     # completed steps: 0 unless resumed from a checkpoint
        recorded[0] = done - done % case.every
        if done == 0:
            record()
        n = case.n_steps
        bar = _progress(n, case.name, progress)
        if bar is not None:
            bar.update(done)
        for step in range(done + 1, n + 1):
            master.step(case.dt)
            monitor.check(master, step, case.dt)   # DivergenceError: the bad step is not recorded
            done = step
            if step % case.every == 0 or step == n:
                record()
            stop = fmu_module.STOP.is_set()
            ckpt.after_step(step, master, writer, case, stopping=stop)    # a stop can be resumed
            if stop:
                raise KeyboardInterrupt
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
    except KeyboardInterrupt:
        status, message = "interrupted", f"interrupted after {done} steps"
        hung = s._hung or f._hung
        if hung:
            message += " (a unit was abandoned inside a call; results up to the last recorded step)"
        elif writer is not None and recorded[0] < done:
            record()          # the last completed step, whatever [output] every says
        raise
    except DivergenceError as exc:
        status, message = "diverged", str(exc)
        raise
    except UnitError as exc:
        status, message = "failed", str(exc)
        raise
    except ValueError as exc:     # bad input found once the units are up (CaseError, StabilityError, ...)
        status, message = "refused", str(exc)
        raise
    except Exception as exc:
        status, message = "failed", f"{type(exc).__name__}: {exc}"
        raise
    finally:
        summary = _summary(case, master, status, message, done, t_wall, t_build, h5)
        summary["stability"] = stability
        summary["divergence_check"] = monitor.summary() if monitor is not None else None
        summary["checkpoint"] = ckpt.info()
        if writer is not None:
            writer.close(summary)
        (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
        master.close()
        if writer is not None:
            from .report import analyse
            from .results import write_probes_csv
            from .vtkhdf import write_vtkhdf
            from .xdmf import write_xdmf
            summary.update(analyse(h5))
            summary["probes_csv"] = str(write_probes_csv(h5))
            v = write_vtkhdf(h5)
            summary["vtkhdf"] = str(v) if v else None
            if v is None:        # no fields recorded: drop an earlier run's viewer files
                for stale in (h5.with_suffix(".vtkhdf"), h5.with_suffix(".xdmf")):
                    stale.unlink(missing_ok=True)
            summary["xdmf"] = str(write_xdmf(v)) if v else None
            if status == "completed" and (case.plots if plots is None else plots):
                from .plots import plot_results
                summary["plots"] = [str(p) for p in plot_results(h5, out)]
            with h5py.File(h5, "r+") as fh:
                fh.attrs["summary"] = json.dumps(summary, default=float)
            (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
    return summary


class StabilityError(ValueError):
    """The explicit coupling is beyond its stability limit for this case."""


def explicit_stability(case: Case, master: Master) -> dict:
    """Estimate of the explicit-staggering limit from the units' exposed parameters.

    The velocity-form fluids feed back the radiation dashpot rho*c*v with a one-step lag; on a
    structure of mass per area m that is stable only for a = rho*c*dt/m < 2 (docs/coupling.md §3;
    the Taylor-plate amplification factor is |1 - a| for the lagged dashpot). Refuses (explicit,
    a >= 2) or warns (a >= 1), suggesting implicit coupling.
    """
    s, f = master.s, master.f
    info = {"dashpot_number": None}
    if not (s.has("m_area") and f.has("rho") and f.has("c")):
        missing = [n for u, n in ((s, "m_area"), (f, "rho"), (f, "c")) if not u.has(n)]
        info["note"] = f"not estimated: the FMUs do not expose {', '.join(missing)}"
        return info
    m = float(np.min(s.get("m_area")))
    rc = float(f.get("rho")[0] * f.get("c")[0])
    a = rc * case.dt / m if m > 0 else float("inf")
    info.update(dashpot_number=a, m_area_min=m, impedance=rc, dt_limit=2 * m / rc if rc else None)
    if case.scheme == "explicit" and case.check_stability:
        if a >= 2:
            raise StabilityError(
                f"{case.path}: [coupling] dt: explicit staggering is unstable here: "
                f"rho*c*dt/m = {a:.3g} >= 2 (rho*c = {rc:.4g} Pa s/m, lightest structure "
                f"m = {m:.4g} kg/m2); use dt < {2 * m / rc:.3g} s, or coupling.scheme = \"implicit\" "
                "(or check_stability = false to run anyway)")
        if a >= 1:
            print(f"warning: {case.path}: explicit coupling near its stability limit "
                  f"(rho*c*dt/m = {a:.3g}, limit 2); consider coupling.scheme = \"implicit\"",
                  file=sys.stderr)
    return info


def _progress(n, name, progress):
    if progress is False or (progress is None and not sys.stderr.isatty()):
        return None
    from tqdm import tqdm
    return tqdm(total=n, desc=name, unit="step", file=sys.stderr, mininterval=0.5)


def _summary(case, master, status, message, steps, t_wall, t_build, h5):
    summ = {"scheme": case.scheme, "case": case.name, "status": status, "message": message, "steps": steps,
            "dt": case.dt, "t_end": getattr(master, "t", case.start), "results": str(h5),
            "wall_time": time.perf_counter() - t_wall, "build_time": t_build,
            "timers": master.timers.as_dict(), "work_interface": master.work_interface,
            "channels": {role: {k: unit.channel(k) for k in sorted(unit.fields)
                                if contract_module.packable(unit.role.field(k))}
                         for role, unit in (("structure", master.s), ("fluid", master.f))}}
    if master.implicit is not None and master.implicit.iterations:
        it = np.array(master.implicit.iterations)
        summ["iterations"] = {"accelerator": master.implicit.options.accelerator,
                              "mean": float(it.mean()), "max": int(it.max()), "total": int(it.sum())}
    return summ


def install_stop_handlers():
    """SIGINT/SIGTERM request a stop (``fmu.STOP``) at the end of the current communication step.

    The units' long calls run in worker threads (``fmu.Unit``), so the handler runs at once even
    while a unit steps; a step still under way ``fmu.STOP_GRACE`` s after the request is abandoned.
    The handler never raises into a unit's code; a second signal raises KeyboardInterrupt in the
    master (which then only waits, records and writes)."""
    def handler(signum, frame):
        if fmu_module.STOP.is_set():       # a second Ctrl-C stops at once
            raise KeyboardInterrupt
        fmu_module.STOP.set()
    fmu_module.STOP.clear()
    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
