"""A slave's life cycle: parameter checks, initialization (the solver is built), steps, and
state save/restore (deep copies, pickle serialization)."""
from __future__ import annotations

import pickle
import traceback

from pythonfmu.enums import Fmi2Status

from .params import Param

try:  # inside a built FMU the contract is bundled in the private package
    from .. import interface_contract as contract
except ImportError:  # in the source tree
    from interface import contract


class LifecycleMixin:
    """exitInitializationMode builds the solver (``make_solver``) after checking the inputs and
    every declared parameter; doStep advances and publishes; failures go to the FMI logger."""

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

    def _get_fmu_state(self):
        return {"store": self.store.copy(), "other": dict(self.other),
                "solver": None if self.solver is None else self.solver.get_state()}

    def _set_fmu_state(self, state):
        self.store[...] = state["store"]
        self.other.update(state["other"])
        if state["solver"] is not None:
            self.solver.set_state(state["solver"])

    @staticmethod
    def _fmu_state_to_bytes(state):
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(state):
        return pickle.loads(state)
