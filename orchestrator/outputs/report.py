"""Run figures: the units' diagnostics (rotary inertia, stable step, added mass), the structure's
rigid-body (mass-weighted) motion per recorded step, and the post-run figures of a results file
(probe peaks, energy and force balance, final rigid-body motion)."""
from __future__ import annotations

import sys

import numpy as np

from .results import completed_steps, open_results


#: warn when the rotary-inertia scaling lowers the mesh's shortest flexural waves by more than this
ROTARY_SHIFT_WARN = 0.01

def rigid_weights(master) -> tuple[np.ndarray, str]:
    """Mass weights (n,) of the structure's points, summing to 1, and what they are: the points'
    mass m_area * area (kg) where the structure exposes a finite m_area, else the area (a uniform
    surface density; a fixed body's m_area is infinite, and it does not move)."""
    area = np.asarray(master.As, float)
    if master.structure.has("m_area"):
        m = np.asarray(master.structure.get("m_area"), float) * area
        if np.all(np.isfinite(m)) and m.sum() > 0:
            return m / m.sum(), "m_area*area"
    return area / area.sum(), "area"


def rigid_motion(master, weights) -> dict:
    """This step's rigid-body motion: the mass-weighted mean displacement and velocity (m, m/s,
    global frame) of the structure's points, i.e. of its centre of mass (the ``rigid/`` series of results.series_layout)."""
    return {"rigid/u": weights @ master.u_s, "rigid/v": weights @ master.v_s}


def _scalar(unit, name):
    return float(unit.get(name)[0]) if unit.has(name) else None


def unit_diagnostics(master, dt: float, *, stream=sys.stderr) -> dict:
    """The optional diagnostics of the units (contract 1.4) for summary.json, after setup.

    ``structure``: rotary_inertia_factor, dt_stable (s), substeps_per_step = ceil(dt / dt_stable),
    rotary_frequency_shift; ``fluid``: added_mass (6 x 6, translations then rotations about
    ``added_mass_origin``, the wet surface's area centroid; kg, kg m, kg m2) and its translational
    diagonal, operator_modes (contract 1.5); None for what a unit does not expose. ``warnings``: the
    units' own (FMI log status warning, "<unit label>: <text>", printed when logged) and the
    report's, printed to ``stream`` here."""
    s, f = master.structure, master.fluid
    st = {"rotary_inertia_factor": _scalar(s, "rotary_inertia_factor"),
          "dt_stable": _scalar(s, "dt_stable"), "rotary_frequency_shift":
          _scalar(s, "rotary_frequency_shift"), "substeps_per_step": None}
    if st["dt_stable"] and st["dt_stable"] > 0:
        st["substeps_per_step"] = max(1, int(np.ceil(dt / st["dt_stable"] - 1e-12)))
    fl = {"added_mass": None, "added_mass_origin": None, "added_mass_translational": None,
          "operator_modes": None}
    modes = _scalar(f, "operator_modes")
    if modes is not None and np.isfinite(modes):
        fl["operator_modes"] = int(modes)
    if all(f.has(k) for k in ("added_mass_tt", "added_mass_tr", "added_mass_rr")):
        tt, tr, rr = (np.array(f.get(k)) for k in ("added_mass_tt", "added_mass_tr", "added_mass_rr"))
        M = np.block([[tt, tr], [tr.T, rr]])
        if np.all(np.isfinite(M)):
            fl["added_mass"] = M.tolist()
            fl["added_mass_translational"] = np.diag(tt).tolist()
            area = np.asarray(master.Af, float)
            fl["added_mass_origin"] = (area @ np.asarray(master.xf, float) / area.sum()).tolist()
        else:
            fl["note"] = "the fluid unit reports no added mass (NaN: no boundary-element operator)"
    warnings = []
    shift = st["rotary_frequency_shift"]
    if shift is not None and shift > ROTARY_SHIFT_WARN:
        factor = st["rotary_inertia_factor"]
        warnings.append(
            "the structure's rotary-inertia scaling"
            + (f" (factor {factor:.3g})" if factor is not None else "") + " "
            f"lowers the flexural frequency of the body's lowest bending modes by "
            f"{100 * shift:.1f} % (> {100 * ROTARY_SHIFT_WARN:.0f} %; shorter waves more, "
            "docs/shell.md §9); sph_shell: set the structure parameter rotary_scaling = 1 for the "
            "physical rotary inertia (a smaller stable step)")
    if fl["operator_modes"] is not None and fl["operator_modes"] < len(master.Af):
        warnings.append(
            f"the fluid's reduced operator integrates {fl['operator_modes']} of its {len(master.Af)} modes one "
            "by one, the rest by its complement: its results converge to the dense operator's with the "
            "modes kept "
            "(daa_fluid: fast_modes; docs/bem.md §8)")
    for w in warnings:
        print(f"warning: {w}", file=stream)
    # the units' own warnings (FMI log status warning), printed when logged (fmu.Unit._log)
    logged = [f"{u.label}: {m.split('] ', 1)[1]}" for u in (s, f) for m in getattr(u, "messages", ())
              if m.startswith("[WARNING] ")]
    return {"structure": st, "fluid": fl, "warnings": logged + warnings}


def final_diagnostics(master, diagnostics, steps: int):
    """``diagnostics`` completed at the end of a run, before the units are closed: the sub-steps
    the structure took in its last step (``substeps_last_step``; None without steps or without
    the contract's n_substeps)."""
    if diagnostics is None:
        return None
    st = diagnostics["structure"]
    st["substeps_last_step"] = None
    if steps > 0 and master.structure.has("n_substeps"):
        try:     # a unit that failed may refuse further calls; the run reports that failure
            st["substeps_last_step"] = int(master.structure.get("n_substeps")[0])
        except Exception as exc:
            st["note"] = f"n_substeps not read: {type(exc).__name__}: {exc}"
    return diagnostics


def format_diagnostics(summary: dict) -> str:
    """The lines `undex run` prints after a run: the coupling, structure step and scaling,
    rigid-body motion, translational added mass, warnings."""
    d = summary.get("diagnostics") or {}
    st, fl = d.get("structure") or {}, d.get("fluid") or {}
    out = []
    c, why = summary.get("coupling") or {}, (summary.get("stability") or {}).get("sequence_choice", "")
    if c.get("scheme"):
        out.append(f"  coupling: {c['scheme']}, sequence {c.get('sequence')}, predictor {c.get('predictor')}"
                   + (f" ({why})" if why.startswith("auto") else ""))
    parts = []
    if st.get("dt_stable"):
        parts.append(f"stable step {st['dt_stable']:.3g} s, {st['substeps_per_step']} sub-steps per "
                     "communication step")
    if st.get("rotary_inertia_factor") is not None:
        parts.append(f"rotary-inertia factor {st['rotary_inertia_factor']:.3g}")
    if st.get("rotary_frequency_shift") is not None:
        parts.append(f"lowest bending frequencies shifted {100 * st['rotary_frequency_shift']:.2g} %")
    if parts:
        out.append("  structure: " + ", ".join(parts))
    rb = summary.get("rigid_body")
    if rb:
        out.append("  rigid body (centre of mass) at the end: u = [" + ", ".join(
            f"{x:.4g}" for x in rb["u_final"]) + "] m, v = [" + ", ".join(
            f"{x:.4g}" for x in rb["v_final"]) + "] m/s")
    if fl.get("added_mass_translational"):
        out.append("  fluid added mass (translations x, y, z): " + ", ".join(
            f"{x:.4g}" for x in fl["added_mass_translational"]) + " kg")
    out += [f"  warning: {w}" for w in d.get("warnings", [])]
    return "\n".join(out)


def analyse(h5path) -> dict:
    """Summary figures of a run (all in SI units).

    * ``probes``: per probe, the extreme value (largest |value|), its time, and the final value.
    * ``energy``: the work done by the fluid on the structure — W_fluid, the fluid unit's own count,
      and W_interface, the master's (fluid pressure x fluid-element displacement increments) — against
      the structure's energy change E_kin + E_int (from the structure unit; E_int = 0 for a unit
      without one, a rigid body), and the structure's own
      balance W_ext vs E_kin + E_int; each as max_t |difference| / max_t |energy| (``*_rel``).
    * ``force_balance``: max_t |F_fluid - F_structure| / max_t |F_fluid| and the rms ratio over time.
    * ``rigid_body``: the final rigid-body (centre-of-mass) displacement and velocity, global frame.
    """
    out = {}
    with open_results(h5path) as f:
        n = completed_steps(f)
        t = f["time"][:n]
        probes = {}
        for name in f.get("probes", {}):
            y = f["probes"][name][:n]
            i = int(np.argmax(np.abs(y))) if n else 0
            probes[name] = {"peak": float(y[i]) if n else None, "t_peak": float(t[i]) if n else None,
                            "final": float(y[-1]) if n else None}
        out["probes"] = probes
        e = {k: f["energy"][k][:n] for k in f.get("energy", {})}
        en = {}
        if "E_kin" in e:          # a rigid body has no E_int: its energy is all kinetic
            es = e["E_kin"] + e.get("E_int", 0.0)
            scale = max(float(np.abs(es).max()), 1e-300)
            en["E_structure_final"] = float(es[-1])
            en["E_structure_max"] = float(np.abs(es).max())
            if "W_fluid" in e:
                d = np.abs(e["W_fluid"] - es)
                en["W_fluid_final"] = float(e["W_fluid"][-1])
                en["fluid_work_vs_structure_energy_rel"] = float(d.max() / scale)
            if "W_interface" in e:
                d = np.abs(e["W_interface"] - es)
                en["W_interface_final"] = float(e["W_interface"][-1])
                en["interface_work_vs_structure_energy_rel"] = float(d.max() / scale)
            if "W_ext" in e:
                en["structure_balance_rel"] = float(np.abs(e["W_ext"] - es).max() / scale)
        out["energy"] = en
        if "rigid/u" in f and n:
            out["rigid_body"] = {"u_final": f["rigid/u"][n - 1].tolist(),
                                 "v_final": f["rigid/v"][n - 1].tolist(),
                                 "weights": str(f.attrs.get("rigid_weights", ""))}
        if "balance/force_fluid" in f:
            Ff = f["balance/force_fluid"][:n]
            Fs = f["balance/force_structure"][:n]
            d = np.linalg.norm(Ff - Fs, axis=1)
            mag = np.linalg.norm(Ff, axis=1)
            out["force_balance"] = {
                "max_rel": float(d.max() / max(mag.max(), 1e-300)),
                "rms_rel": float(np.sqrt(np.mean(d ** 2)) / max(np.sqrt(np.mean(mag ** 2)), 1e-300)),
                "F_fluid_max": float(mag.max())}
    return out
