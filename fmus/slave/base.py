"""Common base of our pythonfmu slaves: contract variables backed by one numpy array.

Every Real variable of a slave lives in ``self.store`` at index == its value reference, so the FMI
``get_real``/``set_real`` calls are one numpy fancy-index each (they must return Python lists, see
docs/fmi.md §2). A field such as ``u[i,k]`` is a (n, 3) *view* into the store, so the unit reads
its inputs and writes its outputs without copies. Integer count variables get value references after
all Reals.

A unit subclass provides (docs/fmi.md §2):
  * ``role`` ("structure" | "fluid"), ``optional_fields`` (contract fields beyond the required ones),
  * ``parameters``: tuple of :class:`Param` (FMI parameters, causality parameter, variability fixed),
  * ``outputs``: {output field: solver attribute} copied by ``publish()`` after every step,
  * ``make_solver()`` -> the initialized solver, built from ``self.mesh``, ``self.config`` and
    ``self.param(name)`` / ``self.vector_param(name)``; the solver offers ``get_state()`` and
    ``set_state()`` (rollback) and the role's step (fluids ``step_normal(t, dt, un, vn)``,
    structures ``step(t, dt, pressure=, forces=)``);
  * optionally overridden: ``field_defaults``, ``geometry()`` -> dict of the constant fields (default:
    x0/n0/area of the mesh nodes or xc/nc/area of its cells), ``n_items()``, ``advance(t, dt)``,
    ``publish()``, ``experiment()`` -> (stopTime, stepSize) of the DefaultExperiment.

The concerns other than the variables live beside this module in ``fmus/slave/``:
``params`` (:class:`Param` declarations), ``channels`` (packed/memory field channels),
``lifecycle`` (parameter checks, initialization, steps, state) and ``xml`` (the model description).

Heavy work happens in ``exit_initialization_mode`` (pythonfmu instantiates the class once at build
time to write the XML, and the module top level runs at every instantiation).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, String
from pythonfmu.enums import Fmi2Initial

try:  # inside a built FMU the contract is bundled in the package above this one
    from .. import interface_contract as contract
except ImportError:  # in the source tree
    from interface import contract

from ..geometry.mesh import SurfaceMesh
from .channels import ChannelsMixin
from .lifecycle import LifecycleMixin
from .params import POSITIVE, Param
from .xml import XmlMixin


class UnitSlave(ChannelsMixin, LifecycleMixin, XmlMixin, Fmi2Slave):
    """Contract-conforming slave base; see the module docstring."""

    role: str = ""
    optional_fields: tuple[str, ...] = ()
    parameters: tuple[Param, ...] = ()
    field_defaults: dict = {"rho": 1025.0, "c": 1500.0}
    #: bounds of the contract's scalar parameter fields this unit has (see :class:`Param`)
    field_bounds: dict = {"rho": POSITIVE, "c": POSITIVE}

    author = "undex-cosim"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        res = Path(self.resources)
        self.config = json.loads((res / "unit.json").read_text())
        self.modelName = self.config["model_identifier"]
        self.description = self.config.get("description", "")
        self.mesh = SurfaceMesh.load(res / self.config["mesh"])
        self.solver = None
        self._t0 = None
        self._index_cache = {}
        self._input_error = None
        spec = contract.ROLES[self.role]
        self.fields = {}
        n, names = self.n_items(), []
        for f in spec.fields:
            if f.required or f.name in self.optional_fields:
                names.append(f)
        reals = [prm for prm in self.parameters if prm.kind == "Real"]
        size = sum(f.size(n) for f in names) + len(reals)
        self.store = np.zeros(size)
        #: contract 1.5: the per-item fields have no Real variables, only their channels (build
        #: option ``array_only``, fmus/build.py); they sit in the store after the Real variables
        self.array_only = bool(self.config.get("array_only", False))
        self._defs = []  # (name, causality, variability, unit, description) of the Real variables
        self.param_index = {}
        self.other = {prm.name: prm.start for prm in self.parameters if prm.kind != "Real"}
        pos = 0

        def place(f, declare):
            k = f.size(n)
            view = self.store[pos:pos + k]
            self.fields[f.name] = (view.reshape(n, 3) if f.shape == "vector" else
                                   view.reshape(3, 3) if f.shape == "tensor" else view)
            if declare:
                for vname in contract.variable_names(f, n):
                    self._defs.append((vname, f.causality, f.variability, f.unit, f.description))
            return pos + k

        for f in names:
            if not (self.array_only and f.per_item):
                pos = place(f, True)
        for prm in reals:
            self.param_index[prm.name] = pos
            self.store[pos] = prm.start
            self._defs.append((prm.name, "parameter", "fixed", prm.unit, prm.description))
            pos += 1
        for f in names:
            if self.array_only and f.per_item:
                pos = place(f, False)
        for name, value in self.field_defaults.items():
            if name in self.fields:
                self.fields[name][...] = value
        for name, value in self.geometry().items():
            self.fields[name][...] = value
        # The Real variables (value reference = store index, the first len(_defs) references) are
        # served by get_real/set_real from the store; their pythonfmu objects are needed only for the
        # model description, so they are created in to_xml (build time), not at every instantiation
        # (one Python object per variable). The other variables follow at their final references
        # (after the whole store: array-only fields occupy store indices beyond the Reals).
        vr = size
        for prm in self.parameters:
            if prm.kind == "Real":
                continue
            cls = {"Integer": Integer, "Boolean": Boolean, "String": String}[prm.kind]
            self._place(vr, cls(
                prm.name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                description=prm.description, getter=(lambda k=prm.name: self.other[k]),
                setter=(lambda x, k=prm.name: self.other.__setitem__(k, x))))
            vr += 1
        vr = self._add_channels(names, vr)
        self._n = n
        self._place(vr, Integer(
            spec.count, causality=Fmi2Causality.output, variability=Fmi2Variability.constant,
            initial=Fmi2Initial.exact, getter=lambda: self._n))

    def _place(self, vr, var):
        var.value_reference = vr
        self.vars[vr] = var

    # --- unit hooks -------------------------------------------------------------------------------
    def n_items(self) -> int:
        return self.mesh.n_points if self.role == "structure" else self.mesh.n_cells

    def geometry(self) -> dict:
        """Constant contract fields from the baked-in mesh: nodes for a structure, cells for a fluid."""
        m = self.mesh
        if self.role == "structure":
            return {"x0": m.points, "n0": m.node_normals(), "area": m.node_areas()}
        return {"xc": m.cell_centroids(), "nc": m.cell_normals(), "area": m.cell_areas()}

    def make_solver(self):
        raise NotImplementedError

    #: output field -> solver attribute that ``publish`` copies into it
    outputs: dict = {}

    def advance(self, t: float, dt: float) -> None:
        """One communication step with the current inputs, through the role's common solver API:
        fluids ``step_normal(t, dt, un, vn)``, structures ``step(t, dt, pressure=, forces=)``."""
        if self.role == "fluid":
            self.solver.step_normal(t, dt, *self.normal_motion())
        else:   # an all-zero input is no load (a master sends either pressures or forces)
            p, f = self.fields.get("p"), self.fields.get("f")
            self.solver.step(t, dt, pressure=p if p is not None and p.any() else None,
                             forces=f if f is not None and f.any() else None)

    def normal_motion(self):
        """Fluid role: the normal wall motion (un, vn) at the elements, u.nc + un and v.nc + vn over
        the motion inputs this slave has (contract 1.1: vectors, normal components, or both)."""
        f = self.fields
        out = []
        for vec, nrm in (("u", "un"), ("v", "vn")):
            x = f[nrm].copy() if nrm in f else np.zeros(self.n_items())
            if vec in f and f[vec].any():     # a master sending un, vn leaves u, v at zero
                x += np.einsum("ij,ij->i", f[vec], f["nc"])
            out.append(x)
        return out

    def publish(self) -> None:
        """Copy the solver's current results into the output fields (``outputs``)."""
        for name, attr in self.outputs.items():
            self.fields[name][...] = getattr(self.solver, attr)

    # --- helpers ------------------------------------------------------------------------------------
    def param(self, name: str):
        """Current value of parameter ``name`` (float for Real parameters)."""
        if name in self.other:
            return self.other[name]
        if name not in self.param_index:  # a scalar contract parameter such as rho or c
            return float(self.fields[name][0])
        return float(self.store[self.param_index[name]])

    def vector_param(self, name: str):
        """A 3-vector parameter registered as ``name[1..3]``."""
        return np.array([self.param(f"{name}[{k}]") for k in (1, 2, 3)])

    def _set(self, i, x):
        self.store[i] = x

    # --- FMI ------------------------------------------------------------------------------------------
    def _index(self, vrs):
        """Index into the store for a list of value references: a slice when the list is a
        contiguous run (a whole field, the master's usual request), cached by its first vr and length
        and verified by a C-level list comparison."""
        n = len(vrs)
        if n < 16:
            return vrs
        key = (vrs[0], n)
        hit = self._index_cache.get(key)
        if hit is not None and hit[0] == vrs:
            return hit[1]
        idx = slice(vrs[0], vrs[0] + n) if vrs == list(range(vrs[0], vrs[0] + n)) else np.array(vrs)
        self._index_cache[key] = (list(vrs), idx)
        return idx

    def get_real(self, vrs):
        return self.store[self._index(vrs)].tolist()

    def set_real(self, vrs, values):
        self.store[self._index(vrs)] = values
