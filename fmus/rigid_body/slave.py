"""FMI slave of the rigid-body structure unit (thin: maps contract fields to RigidBody).

This file is bundled as ``<model_identifier>.py`` next to its private package
``<model_identifier>_pkg`` (see fmus/build.py), hence the import by computed name.
"""
from importlib import import_module

import numpy as np

_pkg = __name__ + "_pkg"
_base = import_module(_pkg + ".slavebase")
RigidBody = import_module(_pkg + ".rigid_body").RigidBody
Param = _base.Param


class RigidBodySlave(_base.UnitSlave):
    role = "structure"
    optional_fields = ("p", "f", "m_area", "E_kin", "W_ext")
    outputs = {"u": "u", "v": "v", "E_kin": "kinetic_energy", "W_ext": "work"}
    parameters = (
        Param("mass", 0.0, "kg", "total mass; 0 = surface_density * wet area"),
        Param("surface_density", 100.0, "kg/m2", "mass per wet area (used when mass = 0)"),
        Param("fixed", 0.0, "1", "1 = infinitely heavy (never moves)", flag=True),
        Param("rotational", 0.0, "1", "1 = also integrate rigid rotation", flag=True),
    )

    def make_solver(self):
        body = RigidBody(self.fields["x0"], self.fields["n0"], self.fields["area"],
                         mass=self.param("mass") or None,
                         surface_density=self.param("surface_density"),
                         fixed=self.param("fixed") > 0.5, rotational=self.param("rotational") > 0.5)
        # a fixed body is infinitely heavy (no explicit-coupling limit)
        self.fields["m_area"][:] = np.inf if body.fixed else body.mass / body.area.sum()
        body.set_initial_loads(self.fields["p"], self.fields["f"])
        return body
