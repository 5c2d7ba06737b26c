"""FMI slave of the DAA boundary-element fluid unit (thin: maps contract fields to DAAFluid).

Bundled as ``<model_identifier>.py`` next to its private package ``<model_identifier>_pkg``.
The BEM assembly and eigen-decomposition happen in exitInitializationMode.

The incident-wave parameters and the wave they describe: fmus/slave/incident.py.
"""
import warnings
from importlib import import_module

import numpy as np
from pythonfmu.enums import Fmi2Status

_pkg = __name__ + "_pkg"
_base = import_module(_pkg + ".slave.base")
_params = import_module(_pkg + ".slave.params")
_cache = import_module(_pkg + ".slave.cache")
_daa = import_module(_pkg + ".daa_fluid.daa")
_fast = import_module(_pkg + ".daa_fluid.fast")
_bem = import_module(_pkg + ".daa_fluid.bem")
_incident_params = import_module(_pkg + ".slave.incident")
Param = _params.Param



class DAAFluidSlave(_base.UnitSlave):
    role = "fluid"
    optional_fields = ("u", "v", "un", "vn", "p_inc", "p_sca", "p_instant", "p_instant_next", "cavitating",
                       "W_fluid", "rho", "c",
                       "added_mass_tt", "added_mass_tr", "added_mass_rr", "operator_modes",
                       "bubble_radius", "bubble_x", "bubble_y", "bubble_z")
    outputs = {"p": "p", "p_inc": "p_inc", "p_sca": "p_sca", "p_instant": "p_instant",
               "p_instant_next": "p_instant_next", "cavitating": "cavitating", "W_fluid": "work"}
    parameters = (
        Param("order", "daa2", "", "fluid model: pwa (plane wave), vma (virtual mass), daa1, daa2 (paper eq. 20), "
              "cdaa2 (curvature-corrected DAA2, exact for the sphere's n = 0, 1), daa2d (curvature in the "
              "damping; called daa2c before 0.1)",
              kind="String", choices=_daa.ORDERS),
        Param("substeps", 1, "", "fluid sub-steps per communication step", kind="Integer",
              bounds="[1, inf)"),
        *_incident_params.INCIDENT_PARAMS,
        _params.flag("cavitation", False, "cavitation floor on the total absolute pressure"),
        Param("p_atm", 101325.0, "Pa", "atmospheric pressure"),
        Param("p_vapour", 2300.0, "Pa", "vapour pressure (cavitation floor)"),
        Param("gravity", 9.81, "m/s2", "gravity (hydrostatic pressure below the free surface)"),
        _params.flag("operator_cache", True, "reuse this mesh's BEM assembly from $UNDEX_CACHE/bem "
              "(default ~/.cache/undex-cosim/bem); false: always assemble"),
        Param("operator", "auto", "", "fluid operator: dense (all modes, bem.py; peak memory 32 N^2 "
              "bytes) | fast (FMM + the fast_modes largest modes by Rayleigh-Ritz, fast.py; the rest by "
              "the complement parameter under daa1/daa2, at the plane-wave limit under the other "
              "orders) | auto (dense up to dense_max_panels, fast beyond); docs/bem.md 8",
              kind="String", choices=("auto", "dense", "fast")),
        Param("dense_max_panels", _fast.DENSE_MAX_PANELS, "", "operator = auto: the dense operator up to "
              "this many panels (peak memory 32 N^2 bytes: 3.2 GB at 10,000), the fast one beyond",
              kind="Integer", bounds="[0, inf)"),
        Param("fast_modes", 400, "", "modes kept by operator = fast (at most; fewer where the count would "
              "split a degenerate set); results converge to the dense operator's as it grows (with "
              "complement = local the shipped cylinders' displacements, velocities and pressures are "
              "within 1e-3 of peak at 400 of their 1,984 panels; no rule predicts the count for "
              "another body or load: raise it until the results hold), docs/bem.md 8", kind="Integer"),
        Param("complement", "local", "", "operator = fast, daa1/daa2: the modes not kept follow the "
              "order under a sparse local inverse of the operator (local, complement.py) | at their mean "
              "eigenvalue (lam_c) | at the plane-wave limit (pwa); docs/bem.md 8",
              kind="String", choices=("local", "lam_c", "pwa")),
    )

    def publish(self):
        """The outputs, and the bubble's radius and centre at the step's end (NaN: no bubble)."""
        super().publish()
        _incident_params.publish_bubble(self, self.solver.wave, self.solver.time)

    def _operator_cache(self):
        """$UNDEX_CACHE/bem (default ~/.cache/undex-cosim/bem), or None when turned off."""
        if not self.param("operator_cache"):
            return None
        return _cache.cache_folder("bem")

    def make_solver(self):
        """The fluid, its operator assembled; the solvers' Python warnings (e.g. a reduced operator's
        complement kept at the plane-wave limit, FMM worker processes that failed) go to the FMI log
        as warnings, which the master prints and keeps in summary.json."""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            fluid = self._make_fluid()
        for w in caught:
            self.log(f"daa_fluid: {w.message}", status=Fmi2Status.warning)
        return fluid

    def _make_fluid(self):
        rho, c = self.param("rho"), self.param("c")
        fs = _incident_params.free_surface(self)
        fluid = _daa.DAAFluid(
            self.mesh, rho=rho, c=c, order=self.param("order"), wave=_incident_params.incident_wave(self, rho, c),
            substeps=int(self.param("substeps")),
            p_vapour=self.param("p_vapour") if self.param("cavitation") else None,
            p_atm=self.param("p_atm"), gravity=self.param("gravity"), free_surface=fs,
            operator_cache=self._operator_cache())
        choice, n = self.param("operator"), self.mesh.n_cells
        dense_max = int(self.param("dense_max_panels"))
        kind = _fast.choose_operator(choice, n, dense_max)
        if kind == "fast" and self.param("order") != "pwa":
            K = int(self.param("fast_modes"))
            if K > n - 2:     # "at most": a reduced basis holds at most N - 2 modes (fast.py)
                warnings.warn(f"fast_modes = {K}: this mesh of {n} panels has at most N - 2 = "
                              f"{n - 2} modes for the fast operator; {n - 2} kept", stacklevel=2)
                K = n - 2
            if choice == "auto":
                warnings.warn(f"operator = 'auto': {n} panels, more than dense_max_panels = {dense_max}, get the "
                              f"fast operator with its {K} largest modes (fast_modes), not the dense one: "
                              "raise fast_modes until the results hold (docs/bem.md 8)", stacklevel=2)
            cache, kw = self._operator_cache(), dict(modes=K, complement=self.param("complement"))
            fluid.assemble(operator=_fast.reduced_operator(self.mesh, **kw) if cache is None
                           else _fast.cached_reduced_operator(self.mesh, cache, **kw))
        else:
            try:
                fluid.assemble()
            except _bem.OperatorTooLarge as exc:
                raise ValueError(f"operator = {choice!r}: {exc}; use operator = 'fast' (fast_modes), "
                                 "docs/bem.md 8") from None
        fluid.initialize(0.0 if self._t0 is None else self._t0)
        # diagnostics (contract 1.4): NaN for pwa, which assembles no boundary-element operator
        M = np.full((6, 6), np.nan)
        if fluid.order != "pwa":
            M = fluid.rigid_added_mass()[0]
        self.fields["added_mass_tt"][...] = M[:3, :3]
        self.fields["added_mass_tr"][...] = M[:3, 3:]
        self.fields["added_mass_rr"][...] = M[3:, 3:]
        self.fields["operator_modes"][...] = np.nan if fluid.order == "pwa" else fluid.operator_modes
        return fluid
