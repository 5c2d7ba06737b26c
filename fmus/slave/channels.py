"""Packed (contract 1.2) and memory (contract 1.3) channels of a slave's time-varying fields:
one FMI call moves a whole field (docs/fmi.md §2)."""
from __future__ import annotations

import ctypes

import numpy as np
from pythonfmu import Integer, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status

try:  # inside a built FMU the contract is bundled in the private package
    from .. import interface_contract as contract
except ImportError:  # in the source tree
    from interface import contract

from .xml import CAUSALITY, VARIABILITY


class ChannelsMixin:
    """The String (packed) and Integer (memory) variables of the fields ``names``, and the FMI
    get/set calls that serve them; malformed input values are reported, not raised."""

    def _add_channels(self, names, vr: int) -> int:
        """Declare the channels of the contract fields ``names`` from value reference ``vr`` on;
        the next free value reference. Per-item builds: the time-varying fields' channels;
        array-only builds (contract 1.5): every per-item field's, the constant and fixed ones as
        calculated parameters (``contract.channel_kind``)."""
        names = [f for f in names if contract.packable(f)
                 and (self.array_only or f.variability == "continuous")]
        # packed channels (contract 1.2): one String per time-varying field, the whole field in one
        # FMI call; an input's start value is "" (= unchanged, the Real start values)
        self._packed = {}
        for f in names:
            self._packed[vr] = (f, self.fields[f.name].reshape(-1))
            inp = f.causality == "input"
            caus, initial = contract.channel_kind(f)[0], None
            if caus == "calculatedParameter":
                initial = Fmi2Initial.calculated
            self._place(vr, String(
                contract.packed_name(f), causality=CAUSALITY[caus], initial=initial,
                variability=VARIABILITY[contract.channel_kind(f)[1]], start="" if inp else None,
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
            view = self.fields[f.name]
            inp = f.causality == "input"
            caus, vary = contract.channel_kind(f)
            initial = Fmi2Initial.calculated if caus == "calculatedParameter" else None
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
                    vname, causality=CAUSALITY[caus], variability=VARIABILITY[vary], initial=initial,
                    start=0 if inp else None,
                    description=f"{where[part]} a float64 buffer holding all of {f.name}",
                    getter=(lambda v=vr: self.get_integer([v])[0]),
                    setter=(lambda x, v=vr: self.set_integer([v], [x])) if inp else None))
                vr += 1
        return vr

    def get_string(self, vrs):
        out = []
        for vr in vrs:
            hit = self._packed.get(vr)
            if hit is None:
                out.append(super().get_string([vr])[0])
            elif getattr(self, "_writing_xml", False) and hit[0].causality == "input":
                out.append("")             # the start value the contract gives a packed input
            else:
                out.append(contract.pack(hit[1]))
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
