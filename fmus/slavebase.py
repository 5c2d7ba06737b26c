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

Heavy work happens in ``exit_initialization_mode`` (pythonfmu instantiates the class once at build
time to write the XML, and the module top level runs at every instantiation).
"""
from __future__ import annotations

import ctypes
import json
import pickle
import traceback
from dataclasses import dataclass
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import (Boolean, DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer,
                       Real, String)
from pythonfmu.enums import Fmi2Initial, Fmi2Status

try:  # inside a built FMU the contract is bundled next to this module
    from . import interface_contract as contract
except ImportError:  # in the source tree
    from interface import contract

from .geometry.mesh import SurfaceMesh


@dataclass(frozen=True)
class Param:
    """An FMI parameter of a unit (causality parameter, variability fixed); the unit owns its
    validation.

    ``kind`` is "Real" (stored in the numeric store, has a unit), "Integer", "Boolean" (a switch:
    :func:`flag`) or "String"; ``choices`` the allowed values of a String, ``bounds`` the interval a
    Real or Integer must lie in ("(0, inf)", "[0, 0.5)": :func:`interface.contract.bounds_problem`).
    Both go into the model description (``VendorAnnotations/Tool[@name="undex-cosim"]/Unit/
    Parameter/@allowed`` and ``@bounds``, see ``undex params``); the slave checks them, and the
    finiteness of every Real, when it builds its solver, and ``undex build``/``undex run`` check a
    case's values against them before anything is instantiated.
    """

    name: str
    start: float | int | str | bool
    unit: str
    description: str
    kind: str = "Real"
    choices: tuple = ()
    bounds: str = ""

    def problem(self, value) -> str | None:
        """None if ``value`` is acceptable, else what was expected (without the name)."""
        if self.kind == "String":
            return None if not self.choices or value in self.choices else \
                f"expected one of {', '.join(map(repr, self.choices))}, got {value!r}"
        if self.kind == "Boolean":
            return None
        if not np.isfinite(value):
            return f"expected a finite number, got {value!r}"
        return contract.bounds_problem(value, self.bounds)


def flag(name: str, start: bool, description: str) -> Param:
    """An on/off switch: an FMI Boolean parameter."""
    return Param(name, bool(start), "", description, kind="Boolean")


def vector_params(name: str, default, unit: str, what: str) -> tuple[Param, ...]:
    """The three Real parameters ``name[1..3]`` of a 3-vector parameter."""
    return tuple(Param(f"{name}[{k}]", float(default[k - 1]), unit, f"{what}, {'xyz'[k - 1]}")
                 for k in (1, 2, 3))


POSITIVE, NON_NEGATIVE = "(0, inf)", "[0, inf)"


#: incident plane exponential wave, shared by the fluids that have one
PLANE_WAVE_PARAMS = (
    Param("P0", 1.0e6, "Pa", "peak incident pressure at the standoff point", bounds=NON_NEGATIVE),
    Param("theta", 1.0e-4, "s", "decay constant (0 = step wave)", bounds=NON_NEGATIVE),
    Param("t0", 0.0, "s", "arrival time at the standoff point"),
    *vector_params("direction", (1.0, 0.0, 0.0), "1", "plane-wave propagation direction"),
    *vector_params("standoff", (0.0, 0.0, 0.0), "m", "standoff point (where the front is at t0)"),
)

_CAUSALITY = {"input": Fmi2Causality.input, "output": Fmi2Causality.output,
              "parameter": Fmi2Causality.parameter,
              "calculatedParameter": Fmi2Causality.calculatedParameter}
_VARIABILITY = {"constant": Fmi2Variability.constant, "continuous": Fmi2Variability.continuous,
                "fixed": Fmi2Variability.fixed, "tunable": Fmi2Variability.tunable}


class UnitSlave(Fmi2Slave):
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
        size = sum(f.per_item * n if f.per_item else 1 for f in names) + len(reals)
        self.store = np.zeros(size)
        self._defs = []  # (name, causality, variability, unit, description)
        pos = 0
        for f in names:
            k = f.per_item * n if f.per_item else 1
            view = self.store[pos:pos + k]
            self.fields[f.name] = view.reshape(n, 3) if f.shape == "vector" else view
            for vname in contract.variable_names(f, n):
                self._defs.append((vname, f.causality, f.variability, f.unit, f.description))
            pos += k
        self.param_index = {}
        self.other = {prm.name: prm.start for prm in self.parameters if prm.kind != "Real"}
        for prm in reals:
            self.param_index[prm.name] = pos
            self.store[pos] = prm.start
            self._defs.append((prm.name, "parameter", "fixed", prm.unit, prm.description))
            pos += 1
        for name, value in self.field_defaults.items():
            if name in self.fields:
                self.fields[name][...] = value
        for name, value in self.geometry().items():
            self.fields[name][...] = value
        # The Real variables (value reference = store index, the first len(_defs) references) are
        # served by get_real/set_real from the store; their pythonfmu objects are needed only for the
        # model description, so they are created in to_xml (build time), not at every instantiation
        # (one Python object per variable). The other variables follow at their final references.
        vr = len(self._defs)
        for prm in self.parameters:
            if prm.kind == "Real":
                continue
            cls = {"Integer": Integer, "Boolean": Boolean, "String": String}[prm.kind]
            self._place(vr, cls(
                prm.name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                description=prm.description, getter=(lambda k=prm.name: self.other[k]),
                setter=(lambda x, k=prm.name: self.other.__setitem__(k, x))))
            vr += 1
        # packed channels (contract 1.2): one String per time-varying field, the whole field in one
        # FMI call; an input's start value is "" (= unchanged, the Real start values)
        self._packed = {}
        for f in names:
            if not contract.packable(f):
                continue
            self._packed[vr] = (f, self.fields[f.name].reshape(-1))
            inp = f.causality == "input"
            self._place(vr, String(
                contract.packed_name(f), causality=_CAUSALITY[f.causality],
                variability=Fmi2Variability.discrete, start="" if inp else None,
                description=f"all of {f.name} in one value: float64 little-endian as hex text",
                getter=(lambda v=vr: self.get_string([v])[0]),
                setter=(lambda x, v=vr: self.set_string([v], [x])) if inp else None))
            vr += 1
        # memory channels (contract 1.3): three Integers per time-varying field locating a float64
        # buffer; an output reports its view into the store (which never moves), an input copies the
        # host's buffer into the field as soon as its size is set
        self._memory = {}            # vr -> (field name, part 0..2)
        self._mem_in, self._mem_out = {}, {}    # input: field -> [lo, hi, size]; output: vr -> value
        for f in names:
            if not contract.packable(f):
                continue
            view = self.fields[f.name]
            inp = f.causality == "input"
            if inp:
                self._mem_in[f.name] = [0, 0, 0]
            where = ("the low 32 bits of the address of", "the high 32 bits of the address of",
                     "the size in bytes of")
            where_out = (*contract.split_address(view.ctypes.data), view.nbytes)
            for part, vname in enumerate(contract.memory_names(f)):
                self._memory[vr] = (f.name, part)
                if not inp:
                    self._mem_out[vr] = where_out[part]
                self._place(vr, Integer(
                    vname, causality=_CAUSALITY[f.causality], variability=Fmi2Variability.discrete,
                    start=0 if inp else None,
                    description=f"{where[part]} a float64 buffer holding all of {f.name}",
                    getter=(lambda v=vr: self.get_integer([v])[0]),
                    setter=(lambda x, v=vr: self.set_integer([v], [x])) if inp else None))
                vr += 1
        self._n = n
        self._place(vr, Integer(
            spec.count, causality=Fmi2Causality.output, variability=Fmi2Variability.constant,
            initial=Fmi2Initial.exact, getter=lambda: self._n))

    def _place(self, vr, var):
        var.value_reference = vr
        self.vars[vr] = var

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
                vname, causality=_CAUSALITY[caus], variability=_VARIABILITY[var], initial=initial,
                description=None, getter=(lambda i=vr: float(self.store[i])),
                setter=(None if var == "constant" or caus == "calculatedParameter" else (lambda x, i=vr: self._set(i, x)))))
        for vr, v in others:
            self.vars[vr] = v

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
            if vec in f:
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

    def get_string(self, vrs):
        out = []
        for vr in vrs:
            hit = self._packed.get(vr)
            out.append(contract.pack(hit[1]) if hit is not None else super().get_string([vr])[0])
        return out

    def set_string(self, vrs, values):
        rest = []
        for vr, text in zip(vrs, values):
            hit = self._packed.get(vr)
            if hit is None:
                rest.append((vr, text))
            elif text:                        # "" (the start value) leaves the field unchanged
                f, dest = hit
                try:
                    dest[...] = np.frombuffer(contract.unpack(text, dest.size, contract.packed_name(f)))
                except ValueError as exc:
                    self._bad_input(str(exc))
        if rest:
            super().set_string([vr for vr, _ in rest], [x for _, x in rest])

    def get_integer(self, vrs):
        try:   # the usual request: memory-channel outputs only (their values never change)
            return [self._mem_out[vr] for vr in vrs]
        except KeyError:
            pass
        out = []
        for vr in vrs:
            hit = self._memory.get(vr)
            if vr in self._mem_out:
                out.append(self._mem_out[vr])
            elif hit is not None:                     # an input reads back what the host set
                out.append(self._mem_in[hit[0]][hit[1]])
            else:
                out.append(super().get_integer([vr])[0])
        return out

    def set_integer(self, vrs, values):
        rest, ready = [], []
        for vr, x in zip(vrs, values):
            hit = self._memory.get(vr)
            if hit is None or hit[0] not in self._mem_in:
                rest.append((vr, x))
                continue
            name, part = hit
            self._mem_in[name][part] = int(x)
            if part == 2:
                ready.append(name)
        for name in ready:           # copy the host's buffer now: it need not outlive this call
            lo, hi, size = self._mem_in[name]
            if size == 0:
                continue
            view = self.fields[name]
            address = contract.join_address(lo, hi)
            if size != view.nbytes or address == 0:
                what = (f"expected {view.nbytes} bytes ({view.size} float64 values), got {size}"
                        if size != view.nbytes else "the buffer address is 0 (base.lo/base.hi not set)")
                self._bad_input(f"{contract.memory_names(contract.ROLES[self.role].field(name))[2]}: {what}")
                continue
            ctypes.memmove(view.ctypes.data, address, size)
        if rest:
            super().set_integer([vr for vr, _ in rest], [x for _, x in rest])

    def _bad_input(self, msg):
        """A malformed input value: reported at once, the field left unchanged, and the next
        exitInitializationMode/doStep fails with it (a Python exception escaping a setter would make
        pythonfmu return fmi2Fatal, after which no FMI call is allowed)."""
        msg = f"{self.modelName}: {msg}"
        self.log(msg, status=Fmi2Status.error)
        self._input_error = self._input_error or msg

    def _check_inputs(self):
        msg, self._input_error = self._input_error, None
        if msg:
            raise ValueError(f"rejected input: {msg.split(': ', 1)[1]}")

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._t0 = start_time

    def declared_parameters(self) -> tuple[Param, ...]:
        """``parameters`` and, as Params, the contract's scalar parameter fields this unit has
        (rho, c) with their ``field_bounds``."""
        spec = contract.ROLES[self.role]
        extra = tuple(Param(f.name, self.field_defaults.get(f.name, 0.0), f.unit, f.description,
                            bounds=self.field_bounds.get(f.name, ""))
                      for f in spec.fields if f.name in self.fields and f.causality == "parameter"
                      and f.shape == "scalar")
        return tuple(self.parameters) + extra

    def _check_parameters(self):
        """Every parameter within its declared choices/bounds, every Real finite (ValueError
        naming the first that is not)."""
        for prm in self.declared_parameters():
            v = self.param(prm.name)
            msg = prm.problem(v)
            if msg:
                raise ValueError(f"{prm.name}: {msg}")

    def exit_initialization_mode(self):
        try:
            self._check_inputs()
            self._check_parameters()
            self.solver = self.make_solver()
            self.publish()
        except Exception as exc:  # reported through the FMI logger, status error
            self._fail("initialization", exc)
            raise

    def do_step(self, current_time, step_size):
        try:
            self._check_inputs()
            self.advance(current_time, step_size)
            self.publish()
        except Exception as exc:
            self._fail(f"doStep(t={current_time:.9g}, dt={step_size:.3g})", exc)
            return False
        return True

    def _fail(self, where, exc):
        msg = f"{self.modelName}: {where} failed: {type(exc).__name__}: {exc}"
        self.log(msg + "\n" + traceback.format_exc(), status=Fmi2Status.error)

    # --- state save / restore (deep copies; pickle serialization) -----------------------------------------
    def _get_fmu_state(self):
        return {"store": self.store.copy(), "other": dict(self.other),
                "solver": None if self.solver is None else self.solver.get_state()}

    def _set_fmu_state(self, state):
        self.store[...] = state["store"]
        self.other.update(state["other"])
        if state["solver"] is not None:
            self.solver.set_state(state["solver"])

    # --- model description: units, InitialUnknowns (pythonfmu 0.7 writes neither) ----------------------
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
        root = super().to_xml(model_options)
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

    @staticmethod
    def _fmu_state_to_bytes(state):
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(state):
        return pickle.loads(state)
