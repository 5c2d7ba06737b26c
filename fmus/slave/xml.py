"""The model description of our slaves (pythonfmu 0.7 writes no units, vendor annotations,
InitialUnknowns or DefaultExperiment of its own)."""
from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial

try:  # inside a built FMU the contract is bundled in the private package
    from .. import interface_contract as contract
except ImportError:  # in the source tree
    from interface import contract

#: contract causality/variability names -> pythonfmu's enums
CAUSALITY = {"input": Fmi2Causality.input, "output": Fmi2Causality.output,
             "parameter": Fmi2Causality.parameter,
             "calculatedParameter": Fmi2Causality.calculatedParameter}
VARIABILITY = {"constant": Fmi2Variability.constant, "continuous": Fmi2Variability.continuous,
               "fixed": Fmi2Variability.fixed, "tunable": Fmi2Variability.tunable,
               "discrete": Fmi2Variability.discrete}


class XmlMixin:
    """Real variables' pythonfmu objects (created at build time only), the DefaultExperiment and
    the additions to pythonfmu's model description."""

    def _register_reals(self):
        """Insert the Real variables' pythonfmu objects before the others (value-reference order)."""
        if 0 in self.vars:
            return
        others = list(self.vars.items())
        self.vars.clear()
        for vr, (vname, caus, var, _unit, _desc) in enumerate(self._defs):
            initial = None
            if caus == "output" and var == "constant":
                initial = Fmi2Initial.exact
            elif caus == "calculatedParameter":
                initial = Fmi2Initial.calculated
            self._place(vr, Real(
                vname, causality=CAUSALITY[caus], variability=VARIABILITY[var], initial=initial,
                description=None, getter=(lambda i=vr: float(self.store[i])),
                setter=(None if var == "constant" or caus == "calculatedParameter" else (lambda x, i=vr: self._set(i, x)))))
        for vr, v in others:
            self.vars[vr] = v

    def experiment(self) -> tuple[float, float]:
        """(stopTime, stepSize) s of the model description's DefaultExperiment (startTime 0), for
        hosts that run the FMU alone (``fmpy simulate``). Fluids: the incident wave crosses the
        body (bounding-box diagonal L at the sound speed c) and decays for five decay constants,
        stop = t0 + L/c + 5 theta, in steps of min(h/c, theta/100) (h = smallest cell's square
        root of area: the front crosses a cell in no less than a step). Structures override it."""
        m = self.mesh
        c = float(self.fields["c"][0]) if "c" in self.fields else self.field_defaults["c"]
        L = float(np.linalg.norm(np.ptp(m.points, axis=0)))
        h = float(np.sqrt(m.cell_areas().min()))
        theta = self.param("theta") if "theta" in self.param_index else 0.0
        t0 = self.param("t0") if "t0" in self.param_index else 0.0
        step = min(h / c, theta / 100.0) if theta > 0 else h / c
        return max(t0, 0.0) + L / c + 5.0 * theta, step

    def to_xml(self, model_options=dict()):
        self._register_reals()
        stop, step = self.experiment()
        step = float(f"{step:.2g}")
        stop = float(f"{max(1, round(stop / step)) * step:.6g}")     # a whole number of steps
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=stop, step_size=step)
        # pythonfmu writes an input's current value as its start value; a packed input's start
        # is "" (unchanged) by the contract, not the field's zeros as hex text (MBs on a big mesh)
        self._writing_xml = True
        try:
            root = super().to_xml(model_options)
        finally:
            self._writing_xml = False
        units = sorted({u for (_n, _c, _v, u, _d) in self._defs})
        ud = Element("UnitDefinitions")
        for u in units:
            e = SubElement(ud, "Unit", name=u)
            kg, m, s = contract.UNITS[u]
            attrs = {k: str(v) for k, v in (("kg", kg), ("m", m), ("s", s)) if v}
            SubElement(e, "BaseUnit", attrs)
        root.insert(list(root).index(root.find("CoSimulation")) + 1, ud)
        variables = root.find("ModelVariables")
        for sv, (_n, _c, _v, unit, desc) in zip(variables, self._defs):
            sv.find("Real").set("unit", unit)
        if self.config.get("describe_variables", True):    # not per item: a field's name says it
            for sv, (_n, caus, _v, unit, desc) in zip(variables, self._defs):
                if desc and ("[" not in sv.get("name") or caus == "parameter"):
                    sv.set("description", desc)
        vendor = Element("VendorAnnotations")      # FMI 2.0: just before ModelVariables
        tool = SubElement(SubElement(vendor, "Tool", name="undex-cosim"), "Unit",   # one element
                          contract=contract.CONTRACT_VERSION, role=self.role)
        for prm in self.declared_parameters():
            if prm.choices or prm.bounds:
                SubElement(tool, "Parameter", name=prm.name,
                           **({"allowed": "|".join(str(c) for c in prm.choices)} if prm.choices else {}),
                           **({"bounds": prm.bounds} if prm.bounds else {}))
        root.insert(list(root).index(variables), vendor)
        structure = root.find("ModelStructure")
        outputs = [i for i, sv in enumerate(variables, start=1)
                   if (sv.get("causality") == "output" and sv.get("variability") != "constant")
                   or sv.get("causality") == "calculatedParameter"]
        if outputs:
            iu = SubElement(structure, "InitialUnknowns")
            for i in outputs:
                SubElement(iu, "Unknown", index=str(i))
        return root
