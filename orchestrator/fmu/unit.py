"""An FMU playing a contract role, loaded with fmpy, with one FMI call per field exchange.

The master knows the FMU only through the contract (``interface.contract``): it finds each field's
value references by their structured names, keeps them in ctypes arrays, and moves whole fields
through preallocated numpy buffers by the fastest channel the FMU offers for the field:
  * a memory channel (contract 1.3): one ``fmi2GetInteger``/``fmi2SetInteger`` of the buffer's
    address and size, and one memory copy (the FMU is loaded into this process by fmpy);
  * a packed channel (contract 1.2): one ``fmi2GetString``/``fmi2SetString`` of the whole field;
  * the Real variables: one ``fmi2GetReal``/``fmi2SetReal`` of the whole field.
A field of an array-only FMU (contract 1.5) has no Real variables: it goes by its memory or
packed channel whatever ``channels`` says, and so does the geometry, read in initialization mode.
"""
from __future__ import annotations

import ctypes
import itertools
import shutil
import sys
import weakref
from pathlib import Path

import numpy as np
from fmpy.fmi1 import calloc, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

from interface import contract

from ..errors import UnitError, UnitInputError, UnitTimeout
from .cache import unpacked
from .description import read_model_info
from .pythonfmu import (ResourcePathError, instantiate, is_pythonfmu, release_pythonfmu_state,
                        resource_uri)
from .worker import Worker

#: the kinds of exchange channel, fastest first (see :class:`Unit`)
CHANNELS = ("memory", "packed", "real")

_LABEL = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]

_UNITS_BY_ENV: "weakref.WeakValueDictionary[int, Unit]" = weakref.WeakValueDictionary()
_ENV_IDS = itertools.count(1)


def _dispatch_log(env, instance, status, category, message):
    unit = _UNITS_BY_ENV.get(env or 0)
    if unit is not None:
        unit._log(status, message)


#: the FMI logger of every unit (kept alive here: FMUs may call it until they are freed)
_LOGGER = fmi2CallbackLoggerTYPE(_dispatch_log)

class Unit:
    """One FMU instance in a role (``"structure"`` or ``"fluid"``).

    Parameters are given by FMI name (vector parameters as ``name[k]``); lists expand to ``name[1..]``.
    """

    def __init__(self, path, role: str, *, name: str | None = None, channels: str = "memory",
                 step_timeout: float | None = None, init_timeout: float | None = None):
        """``channels``: the fastest kind of channel used where the FMU offers it, field by field:
        "memory" (memory, else packed, else Real), "packed" (packed, else Real) or "real"; a
        field without Real variables (array-only, contract 1.5) below that cap takes its packed
        channel, else its memory channel.
        ``step_timeout`` / ``init_timeout`` (s, None = no limit): longest doStep / instantiation
        or initialization call; past it the unit is abandoned with UnitTimeout. These calls run in
        a worker thread, so a stop request (``worker.STOP``) ends the wait within ``worker.STOP_GRACE`` s."""
        if channels not in CHANNELS:
            raise ValueError(f"channels: expected one of {', '.join(map(repr, CHANNELS))}, got {channels!r}")
        self.path = Path(path)
        self.role = contract.ROLES[role]
        self.md = read_model_info(self.path)
        self.name = name or role
        self.label = f"{role} FMU {self.path.name} ({self.md.modelName})"
        self.guid = self.md.guid
        self.vars = self.md.variables
        self.can_save_state = self.md.canGetAndSetFMUstate
        self.can_serialize_state = self.md.canGetAndSetFMUstate and self.md.canSerializeFMUstate
        self.messages: list[str] = []
        self._unzip: tuple[Path, bool] | None = None
        self._fmu = None
        count = self.vars.get(self.role.count)
        if count is None or count.start is None:
            raise UnitInputError(f"{self.label}: no constant '{self.role.count}' variable")
        try:
            self.n = int(count.start)
        except ValueError:
            raise UnitInputError(f"{self.label}: '{self.role.count}' has start value "
                                 f"{count.start!r}, expected an integer") from None
        arrays = any(contract.packable(f) and contract.first_name(f) not in self.vars and (
            contract.packed_name(f) in self.vars or contract.memory_names(f)[0] in self.vars)
            for f in self.role.fields)
        limit = contract.max_items(self.role) if arrays else len(self.vars)
        if not 1 <= self.n <= limit:       # before any buffer of n items is allocated
            raise UnitInputError(f"{self.label}: '{self.role.count}' = {self.n}, expected 1 to " + (
                f"{limit} (array-only fields: 8 bytes a value in a 32-bit size)" if arrays
                else f"the number of variables ({len(self.vars)})"))
        self.fields: dict[str, np.ndarray] = {}
        self._vr: dict[str, ctypes.Array] = {}
        self._packed: dict[str, ctypes.Array] = {}
        self._memory: dict[str, tuple] = {}
        #: fields without Real variables, moved by their channels alone (contract 1.5)
        self.array_only: list[str] = []
        for f in self.role.fields:
            self._bind(f, channels, role)
        self._groups: dict = {}
        self._text = (ctypes.c_char_p * 1)()
        self.step_timeout, self.init_timeout = step_timeout, init_timeout
        self._worker: Worker | None = None
        self._hung = False
        #: called once a blocking call has lasted 1 s (run_case: flush the results, so that a
        #: reader sees every recorded step even while a unit hangs)
        self.on_long_call = None

    def _has(self, name: str, typ: str, causality: str) -> bool:
        v = self.vars.get(name)
        return v is not None and v.type == typ and v.causality == causality

    def _bind(self, f, channels: str, role: str) -> None:
        """Field ``f``'s buffer and the channel it goes by: its Real variables' value references,
        its memory channel (our buffer's address and size) or its packed channel, the fastest
        the FMU offers within ``channels``; nothing for a field the FMU does not have."""
        caus = contract.channel_kind(f)[0] if contract.packable(f) else None
        packed = caus is not None and self._has(contract.packed_name(f), "String", caus)
        memory = caus is not None and all(self._has(nm, "Integer", caus) for nm in contract.memory_names(f))
        reals = contract.first_name(f) in self.vars
        if not (reals or packed or memory):
            return
        if not reals:
            self.array_only.append(f.name)
        if reals:
            names = contract.variable_names(f, self.n)
            missing = next((nm for nm in names if nm not in self.vars), None)
            if missing is not None:     # the checker names every violation; this is the first
                raise UnitInputError(f"{self.label}: field '{f.name}' has no variable '{missing}' "
                                     f"(check the FMU with: undex check {self.path} --role {role})")
            vrs = [self.vars[nm].valueReference for nm in names]
            self._vr[f.name] = (ctypes.c_uint * len(vrs))(*vrs)
        buf = np.zeros(f.size(self.n))
        self.fields[f.name] = (buf.reshape(self.n, 3) if f.shape == "vector" else
                               buf.reshape(3, 3) if f.shape == "tensor" else buf)
        # the fastest channel within the cap ``channels``; a field without Real variables uses
        # its slowest (packed, else memory) when the cap is below everything it offers
        use_memory = memory and (channels == "memory" or not (reals or packed))
        use_packed = packed and not use_memory and (channels != "real" or not reals)
        if use_memory:
            vrs = [self.vars[nm].valueReference for nm in contract.memory_names(f)]
            # an input: the address and size of our buffer, which never moves
            where = (ctypes.c_int * 3)(*contract.split_address(buf.ctypes.data), buf.nbytes)
            self._memory[f.name] = (tuple(vrs), tuple(where),
                                    "input" if f.causality == "input" else "output")
        elif use_packed:
            self._packed[f.name] = (ctypes.c_uint * 1)(self.vars[contract.packed_name(f)].valueReference)

    # --- life cycle ------------------------------------------------------------------------------------
    def instantiate(self, parameters: dict | None = None, start_time: float = 0.0) -> None:
        """Instantiate, set up the experiment, enter initialization mode and set parameters.

        A failure here is bad input (UnitInputError): the FMU cannot be loaded on this machine, or
        the unit refused a parameter (with its own message when it logged one)."""
        self._unzip = unpacked(self.path)
        try:
            self._fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=str(self._unzip[0]),
                                  modelIdentifier=self.md.modelIdentifier,
                                  instanceName=self.name)
        except Exception as exc:       # fmpy: no binary for this platform, or it does not load
            raise UnitInputError(f"{self.label}: cannot load the FMU's binary ({exc})") from None
        cb = fmi2CallbackFunctions()
        # one logger for all units, which tells them apart by the component environment: fmpy's
        # proxy (which formats the variadic arguments) keeps a single target for the whole process,
        # so a logger per unit would receive the messages of every unit instantiated before it
        self._env = next(_ENV_IDS)
        _UNITS_BY_ENV[self._env] = self
        cb.componentEnvironment = ctypes.c_void_p(self._env)
        cb.logger = _LOGGER
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy
            addLoggerProxy(ctypes.byref(cb))
        except Exception:  # pragma: no cover - older fmpy
            pass
        self._callbacks = cb
        self._setup = True          # failures are bad input until initialize() returns
        # loggingOn=False: per-call debug logging doubles the cost of an exchange; pythonfmu FMUs
        # still report errors through the logger (verified), which is all the master needs
        try:
            resource_uri(self._unzip[0], is_pythonfmu(self._fmu))
        except ResourcePathError as exc:
            raise UnitInputError(f"{self.label}: {exc}") from None
        self._call("instantiate", lambda: instantiate(self._fmu, cb), timeout=self.init_timeout)
        # no debug categories: pythonfmu then still reports its own fatal messages (a Python
        # exception escaping a third-party slave), at no cost per call
        self._fmu.setDebugLogging(True, [])
        self._call("setupExperiment", lambda: self._fmu.setupExperiment(startTime=start_time))
        self._call("enterInitializationMode", self._fmu.enterInitializationMode,
                   timeout=self.init_timeout)
        for name, value in (parameters or {}).items():
            self.set_parameter(name, value)
        self.time = start_time

    def initialize(self) -> None:
        """Leave initialization mode (inputs set so far are the initial inputs)."""
        self._call("exitInitializationMode", self._fmu.exitInitializationMode,
                   timeout=self.init_timeout)
        self._setup = False

    def set_parameter(self, name: str, value) -> None:
        v = self.vars[name]
        vr = [v.valueReference]
        if v.type == "Real":
            fn = lambda: self._fmu.setReal(vr, [float(value)])          # noqa: E731
        elif v.type in ("Integer", "Enumeration"):
            fn = lambda: self._fmu.setInteger(vr, [int(value)])         # noqa: E731
        elif v.type == "Boolean":
            fn = lambda: self._fmu.setBoolean(vr, [bool(value)])        # noqa: E731
        else:
            fn = lambda: self._fmu.setString(vr, [str(value)])          # noqa: E731
        self._call(f"setting parameter {name} = {value!r}", fn)

    def close(self) -> None:
        if self._fmu is not None and (getattr(self, "_fatal", False) or self._hung):
            if not self._hung:        # an abandoned unit may still be inside a call: touch nothing
                release_pythonfmu_state(self._fmu)
            self._fmu = None          # after fmi2Fatal the FMI standard forbids terminate/free
        if self._fmu is not None:
            # never instantiated (or fmi2Instantiate returned NULL): nothing to terminate or free,
            # and pythonfmu's binary dereferences a NULL instance
            if getattr(self._fmu, "component", None) is not None:
                try:
                    self._fmu.terminate()
                except Exception:
                    pass
                try:     # fmpy's freeInstance, with the release between freeing and unloading
                    self._fmu.fmi2FreeInstance(self._fmu.component)
                except Exception:
                    pass
            release_pythonfmu_state(self._fmu)
            try:
                self._fmu.freeLibrary()
            except Exception:
                pass
            self._fmu = None
        if self._worker is not None and not self._hung:
            self._worker.close()
        self._worker = None
        if self._unzip is not None and not self._unzip[1] and not self._hung:
            shutil.rmtree(self._unzip[0], ignore_errors=True)
        self._unzip = None

    # --- exchange ----------------------------------------------------------------------------------
    def has(self, field: str) -> bool:
        return field in self.fields

    def channel(self, field: str) -> str:
        """The channel ``field`` travels by: "memory", "packed" or "real"."""
        return "memory" if field in self._memory else "packed" if field in self._packed else "real"

    def _group(self, names: tuple, causality: str):
        """(fields of ``names`` with memory channels, their value references in one ctypes array,
        the matching ctypes Integer array: our buffers' addresses and sizes for inputs, room for the
        FMU's for outputs), cached per tuple of names."""
        key = (names, causality)
        hit = self._groups.get(key)
        if hit is None:
            mem = tuple(n for n in names if self._memory.get(n, (None,) * 3)[2] == causality)
            vrs = [vr for n in mem for vr in self._memory[n][0]]
            ints = [x for n in mem for x in self._memory[n][1]] if causality == "input" else [0] * len(vrs)
            hit = self._groups[key] = (mem, (ctypes.c_uint * len(vrs))(*vrs), (ctypes.c_int * len(vrs))(*ints))
        return hit

    def get_many(self, names: tuple) -> list[np.ndarray]:
        """Read several fields into their buffers (returned, in order), the ones with memory
        channels in a single ``fmi2GetInteger`` call."""
        mem, vrs, ints = self._group(names, "output")
        if mem:
            self._fmu.fmi2GetInteger(self._fmu.component, vrs, len(vrs), ints)
            for k, name in enumerate(mem):
                buf = self.fields[name]
                lo, hi, size = ints[3 * k:3 * k + 3]
                address = contract.join_address(lo, hi)
                if size != buf.nbytes or address == 0:
                    raise UnitError(f"{self.label}: {contract.MEMORY_PREFIX}{name}: expected a buffer "
                                    f"of {buf.nbytes} bytes ({buf.size} float64 values), got {size} "
                                    f"bytes at address {address:#x}")
                ctypes.memmove(buf.ctypes.data, address, size)
        return [self.fields[n] if n in mem else self.get(n) for n in names]

    def get_reals(self, names: tuple) -> list[np.ndarray]:
        """Read several fields into their buffers (returned, in order), the ones that travel as
        Real variables in a single ``fmi2GetReal`` call (e.g. a unit's scalar energies)."""
        hit = self._groups.get((names, "reals"))
        if hit is None:
            real = tuple(n for n in names if self.channel(n) == "real")
            vrs = [vr for n in real for vr in self._vr[n]]
            hit = self._groups[(names, "reals")] = (real, (ctypes.c_uint * len(vrs))(*vrs),
                                                    np.zeros(len(vrs)))
        real, vrs, out = hit
        if real:
            self._fmu.fmi2GetReal(self._fmu.component, vrs, len(vrs),
                                  out.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
            k = 0
            for name in real:
                buf = self.fields[name].reshape(-1)
                buf[...] = out[k:k + buf.size]
                k += buf.size
        return [self.fields[n] if n in real else self.get(n) for n in names]

    def set_many(self, values: dict) -> None:
        """Set several fields, the ones with memory channels in a single ``fmi2SetInteger`` call."""
        mem, vrs, ints = self._group(tuple(values), "input")
        for name in mem:
            buf = self.fields[name]
            if values[name] is not buf:
                buf[...] = values[name]
        if mem:   # the FMU copies the buffers (kept unchanged until its next doStep returns)
            self._fmu.fmi2SetInteger(self._fmu.component, vrs, len(vrs), ints)
        for name, x in values.items():
            if name not in mem:
                self.set(name, x)

    @property
    def slave(self):
        """The fmpy FMU2Slave of this unit, for raw FMI calls (None unless instantiated)."""
        return self._fmu

    def value_references(self, field: str) -> list[int]:
        """Value references of the Real variables of contract field ``field``, in contract
        (item-major) order (KeyError for a field in :attr:`array_only`, which has none)."""
        return list(self._vr[field])

    def get(self, field: str) -> np.ndarray:
        """Read a whole field into its buffer (returned; do not keep a reference across calls)."""
        buf = self.fields[field]
        if self._memory.get(field, (None,) * 3)[2] == "output":
            return self.get_many((field,))[0]
        pvr = self._packed.get(field)
        if pvr is not None:
            self._fmu.fmi2GetString(self._fmu.component, pvr, 1, self._text)
            try:
                raw = contract.unpack(self._text[0] or b"", buf.size,
                                      f"{self.label}: {contract.PACKED_PREFIX}{field}")
            except ValueError as exc:
                raise UnitError(str(exc)) from None
            buf.reshape(-1)[...] = np.frombuffer(raw)
            return buf
        vr = self._vr[field]
        self._fmu.fmi2GetReal(self._fmu.component, vr, len(vr),
                              buf.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
        return buf

    def set(self, field: str, values) -> None:
        buf = self.fields[field]
        if values is not buf:
            buf[...] = values
        if self._memory.get(field, (None,) * 3)[2] == "input":
            self.set_many({field: buf})
            return
        pvr = self._packed.get(field)
        if pvr is not None:
            self._text[0] = contract.pack(buf).encode("ascii")
            self._fmu.fmi2SetString(self._fmu.component, pvr, 1, self._text)
            return
        vr = self._vr[field]
        self._fmu.fmi2SetReal(self._fmu.component, vr, len(vr),
                              buf.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))

    def do_step(self, t: float, dt: float) -> None:
        self.start_step(t, dt)
        self.finish_step()

    def start_step(self, t: float, dt: float) -> None:
        """Start fmi2DoStep(t, dt) in the unit's worker thread and return at once; ``finish_step``
        waits for it (with the step timeout) and raises its error."""
        if self._worker is None:
            self._worker = Worker(self.name)
        fn = lambda: self._fmu.doStep(currentCommunicationPoint=t, communicationStepSize=dt)  # noqa: E731
        self._pending = (f"doStep(t={t:.9g}, dt={dt:.3g})", self._worker.submit(fn), t + dt)

    def finish_step(self) -> None:
        what, job, t_end = self._pending
        self._pending = None
        self._call(what, None, timeout=self.step_timeout, job=job)
        self.time = t_end

    # --- state -------------------------------------------------------------------------------------
    def get_state(self):
        if not self.can_save_state:
            raise UnitError(f"{self.label} cannot save and restore its state "
                            "(canGetAndSetFMUstate is false)")
        return self._fmu.getFMUstate()

    def set_state(self, state) -> None:
        self._fmu.setFMUstate(state)

    def free_state(self, state) -> None:
        self._fmu.freeFMUstate(state)

    def serialized_state(self) -> bytes:
        """The FMU's current state as bytes (fmi2GetFMUstate + fmi2SerializeFMUstate), e.g. for a
        checkpoint; the FMU must declare canGetAndSetFMUstate and canSerializeFMUstate."""
        if not self.can_serialize_state:
            raise UnitError(f"{self.label} cannot serialize its state "
                            "(canSerializeFMUstate is false)")
        state = self._call("getFMUstate", self._fmu.getFMUstate)
        try:
            return self._call("serializeFMUstate", lambda: self._fmu.serializeFMUstate(state))
        finally:
            self._fmu.freeFMUstate(state)

    def restore_serialized_state(self, data: bytes) -> None:
        """Set the FMU to a state from :meth:`serialized_state` (of an instance of the same FMU)."""
        state = self._call("deSerializeFMUstate", lambda: self._fmu.deSerializeFMUstate(data))
        try:
            self._call("setFMUstate", lambda: self._fmu.setFMUstate(state))
        finally:
            self._fmu.freeFMUstate(state)

    # --- errors --------------------------------------------------------------------------------------
    def _log(self, status, message):
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        self.messages.append(f"[{_LABEL[status] if 0 <= status < 6 else status}] {text}")
        if status == 1:      # fmi2Warning: the user should see it (e.g. a slower fallback path)
            print(f"warning: {self.label}: {text}", file=sys.stderr)

    def _call(self, what, fn, timeout=None, *, blocking=True, job=None):
        """fn() with the unit's errors turned into UnitError naming the unit and the call; a
        blocking call (instantiate, initialization, doStep) runs in the unit's worker thread with
        ``timeout`` s at most (see :class:`Worker`); ``job``: wait for a call already submitted to
        the worker instead (``start_step``)."""
        n0 = len(self.messages)
        try:
            if not blocking:
                return fn()
            if self._worker is None:
                self._worker = Worker(self.name)
            self._worker.on_long_call = self.on_long_call
            try:
                if job is not None:
                    return self._worker.wait(job, timeout, f"{self.label}: {what}")
                return self._worker.call(fn, timeout, f"{self.label}: {what}")
            except (UnitTimeout, KeyboardInterrupt):
                self._hung = True
                raise
        except UnitTimeout:
            raise
        except Exception as exc:
            if getattr(exc, "status", None) == 4:   # fmi2Fatal: no further FMI call is allowed
                self._fatal = True
            detail = ""
            # the unit's own error message of this call, before pythonfmu's generic fatal one
            # (pythonfmu turns any exception in exitInitializationMode into fmi2Fatal)
            new = self.messages[n0:]
            errors = ([m for m in new if m.startswith("[ERROR]")] or [m for m in new if m.startswith("[FATAL]")]
                      or [m for m in self.messages if m.startswith(("[ERROR]", "[FATAL]"))])
            if errors:
                lines = [ln for ln in errors[-1].splitlines() if ln.strip()]
                # our slaves: the first line names the cause; pythonfmu's own fatal message puts
                # the Python exception on the last line
                detail = ": " + lines[0] + (f" ({lines[-1].strip()})" if len(lines) > 1
                                            and not lines[0].startswith("[ERROR] undex_") else "")
            cls = UnitInputError if getattr(self, "_setup", False) else UnitError
            raise cls(f"{self.label}: {what} failed{detail}") from exc
