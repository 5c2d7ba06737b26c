"""Check whether an FMU fulfils a contract role, from its modelDescription.xml alone.

``check_fmu(path, role)`` returns a :class:`Report` listing every violation by variable name (and
warnings for things that are allowed but limit what a master can do), from the model description
as ``interface.description`` reads it.
"""
from __future__ import annotations

import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from .contract import (MEMORY_PREFIX, ROLES, Field, channel_kind, first_name, max_items, memory_names,
                       packable, packed_name, variable_names)
from .description import ModelDescription, read_model_description

_NAME = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)(?:,(\d+))?\])?$")


@dataclass
class Report:
    path: str
    role: str
    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    n_items: int | None = None
    can_save_state: bool = False
    #: fields declared by their channels alone, without Real variables (contract 1.5)
    array_only: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.errors

    def text(self) -> str:
        head = (f"{self.path}: fulfils the {self.role} role ({self.n_items} items)" if self.ok
                else f"{self.path}: does NOT fulfil the {self.role} role "
                     f"({len(self.errors)} violation{'s' * (len(self.errors) != 1)})")
        lines = [head] + [f"  error: {e}" for e in self.errors]
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def _check_field(f: Field, n: int, var: dict, rep: Report) -> None:
    names = variable_names(f, n)
    missing = [nm for nm in names if nm not in var]
    if missing:
        if len(missing) == len(names):
            rep.errors.append(f"missing variable '{names[0]}'" + (
                f" (field '{f.name}', {len(names)} variables expected)" if len(names) > 1 else ""))
        else:
            rep.errors.append(f"field '{f.name}': {len(missing)} of {len(names)} variables missing, "
                              f"first '{missing[0]}'")
        return
    first = var[names[0]]
    for nm in names:
        v = var[nm]
        if v.type != "Real":
            rep.errors.append(f"'{nm}' has type {v.type}, expected Real")
            return
        if v.causality != f.causality:
            rep.errors.append(f"'{nm}' has causality '{v.causality}', expected '{f.causality}'")
            return
        if v.variability != f.variability:
            rep.errors.append(f"'{nm}' has variability '{v.variability}', "
                              f"expected '{f.variability}'")
            return
        if v.unit is not None and v.unit != f.unit:
            rep.errors.append(f"'{nm}' has unit '{v.unit}', expected '{f.unit}'")
            return
    if first.unit is None:
        rep.warnings.append(f"field '{f.name}' declares no unit (the contract's is '{f.unit}')")
    vrs = [var[nm].valueReference for nm in names]
    if vrs != list(range(vrs[0], vrs[0] + len(vrs))):
        rep.errors.append(f"field '{f.name}': value references are not contiguous in "
                          f"{'item-major, component-minor ' if f.shape == 'vector' else ''}order "
                          f"(first '{names[0]}' = {vrs[0]})")
    # items beyond the count
    extra = f"{f.name}[{n + 1}" + ("," if f.shape == "vector" else "]")
    if any(k.startswith(extra) for k in var):
        rep.errors.append(f"field '{f.name}' has more items than {n} (found '{extra}...')")


def _check_packed(spec, n: int, var: dict, rep: Report) -> set[str]:
    """Check the optional packed channels (contract 1.2, 1.5); returns the names that are ones."""
    names = set()
    for f in spec.fields:
        name = packed_name(f)
        v = var.get(name)
        if v is None:
            continue
        names.add(name)
        if not packable(f):
            rep.errors.append(f"'{name}': field '{f.name}' cannot have a packed channel "
                              "(only per-item fields)")
            continue
        caus, vary = channel_kind(f)
        if v.type != "String" or v.causality != caus or v.variability != vary:
            rep.errors.append(f"'{name}' must be a String with causality '{caus}' and "
                              f"variability '{vary}' (found {v.type}, '{v.causality}', "
                              f"'{v.variability}')")
    return names


def _check_memory(spec, n: int, var: dict, rep: Report) -> set[str]:
    """Check the optional memory channels (contract 1.3, 1.5); returns the names that are parts of one."""
    names = set()
    fields = {f.name: f for f in spec.fields}
    for name in var:
        if not name.startswith(MEMORY_PREFIX):
            continue
        names.add(name)
        fname, _, part = name[len(MEMORY_PREFIX):].partition(".")
        f = fields.get(fname)
        if f is None or name not in memory_names(f):
            rep.errors.append(f"'{name}' is not a memory channel variable of the {spec.name} role "
                              f"(expected {MEMORY_PREFIX}<field>.base.lo, .base.hi or .size)")
    for f in spec.fields:
        mv = memory_names(f)
        present = [nm for nm in mv if nm in var]
        if not present:
            continue
        if not packable(f):
            rep.errors.append(f"'{present[0]}': field '{f.name}' cannot have a memory channel "
                              "(only per-item fields)")
            continue
        missing = [nm for nm in mv if nm not in var]
        if missing:
            rep.errors.append(f"memory channel of field '{f.name}' is incomplete: no "
                              + ", ".join(f"'{m}'" for m in missing))
        caus, vary = channel_kind(f)
        for nm in present:
            v = var[nm]
            if v.type != "Integer" or v.causality != caus or v.variability != vary:
                rep.errors.append(f"'{nm}' must be an Integer with causality '{caus}' and "
                                  f"variability '{vary}' (found {v.type}, '{v.causality}', "
                                  f"'{v.variability}')")
    return names


def _has_channel(f: Field, var: dict) -> bool:
    return packable(f) and (packed_name(f) in var or any(nm in var for nm in memory_names(f)))


def _check_portability(md: ModelDescription, rep: Report) -> None:
    """Warnings (not contract violations: our master sets its own times) for what other hosts
    need: a DefaultExperiment with a positive stop time and step size (``fmpy simulate`` and
    libcosim's single-FMU runs use it; without one fmpy runs 0-1 s)."""
    de = md.default_experiment
    if de is None:
        rep.warnings.append("no <DefaultExperiment>: hosts that run the FMU alone fall back to "
                            "their own times (fmpy simulate: 0 to 1 s)")
        return
    try:
        t0 = float(de.get("startTime", "0"))
        t1 = float(de.get("stopTime", "nan"))
        h = float(de.get("stepSize", "nan"))
    except ValueError:
        rep.warnings.append(f"<DefaultExperiment> has a non-numeric time: {de}")
        return
    if not t1 > t0:
        rep.warnings.append(f"<DefaultExperiment> has no stopTime after startTime ({de})")
    if not h > 0:
        rep.warnings.append(f"<DefaultExperiment> has no positive stepSize ({de})")


def check_model_description(md: ModelDescription, role: str) -> Report:
    """Check a model description (:func:`interface.description.read_model_description`) against
    ``role`` ("structure" or "fluid")."""
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}; expected one of {', '.join(ROLES)}")
    spec = ROLES[role]
    rep = Report(path=md.path, role=role)
    _check_header(md, rep)
    _check_portability(md, rep)
    var = md.variables
    for name, v in var.items():
        if name is None:
            rep.errors.append("a ScalarVariable without a name")
        if v.valueReference is None:
            rep.errors.append(f"'{name}' has valueReference {v.vr_text!r}, expected an unsigned "
                              "32-bit integer")
    if rep.errors:
        return rep
    n = _item_count(spec, var, rep)
    if n is None or not _check_fields(spec, n, var, rep):
        return rep
    packed = _check_packed(spec, n, var, rep) | _check_memory(spec, n, var, rep)
    known = {f.name for f in spec.fields}
    for name, v in var.items():
        m = _NAME.match(name)
        if m and m.group(1) in known or name == spec.count or name in packed:
            continue
        if v.causality == "input":
            rep.warnings.append(f"input '{name}' is not part of the contract; "
                                "the master never sets it")
    return rep


def _check_header(md: ModelDescription, rep: Report) -> None:
    """The FMI version, co-simulation, and the state capabilities a master may use."""
    if md.fmiVersion != "2.0":
        rep.errors.append(f"fmiVersion is {md.fmiVersion!r}, expected '2.0'")
    if not md.co_simulation:
        rep.errors.append("no <CoSimulation> element: not a co-simulation FMU")
    else:
        rep.can_save_state = md.canGetAndSetFMUstate
        if not rep.can_save_state:
            rep.warnings.append("canGetAndSetFMUstate is false: implicit coupling (rollback) "
                                "is not possible with this FMU")
        if not md.canSerializeFMUstate or not rep.can_save_state:
            rep.warnings.append("canSerializeFMUstate is false: checkpoints (undex run "
                                "--checkpoint-every) are not possible with this FMU")


def _item_count(spec, var: dict, rep: Report) -> int | None:
    """The role's item count (its constant Integer variable), None after an error."""
    cnt = var.get(spec.count)
    if cnt is None:
        rep.errors.append(f"missing variable '{spec.count}' (Integer, causality output, "
                          "variability constant)")
        return None
    if cnt.type != "Integer" or cnt.variability != "constant" or cnt.start is None:
        rep.errors.append(f"'{spec.count}' must be a constant Integer with a start value "
                          f"(found type {cnt.type}, variability '{cnt.variability}')")
        return None
    try:
        n = int(cnt.start)
    except ValueError:
        rep.errors.append(f"'{spec.count}' has start value {cnt.start!r}, expected an integer")
        return None
    rep.n_items = n
    return n


def _check_fields(spec, n: int, var: dict, rep: Report) -> bool:
    """The role's fields, by Real variables or (contract 1.5) by channels alone; False when the
    count is out of range (nothing more is checked)."""
    # a per-item field is declared by its Real variables, or (1.5) by its channels alone
    reals = {f.name for f in spec.fields if first_name(f) in var}
    channel_only = [f.name for f in spec.fields if f.name not in reals and _has_channel(f, var)]
    # all or nothing: an FMU with any per-item Real variables declares every per-item field so
    # (a field of channels only there is most likely a misnamed or missing family of Reals)
    mixed = any(spec.field(name).per_item for name in reals)
    rep.array_only = [] if mixed else channel_only
    for name in channel_only if mixed else ():
        rep.errors.append(f"'{packed_name(spec.field(name))}' (or its memory channel): field "
                          f"'{name}' has channels but no Real variables (missing variable "
                          f"'{first_name(spec.field(name))}'), while the FMU declares "
                          "other per-item fields by Real variables (array-only fields, "
                          "contract 1.5, are all or nothing)")
    limit = max_items(spec) if rep.array_only else len(var)
    if not 1 <= n <= limit:
        rep.errors.append(f"'{spec.count}' is {n}, expected 1 to " + (
            f"{limit} (8 bytes per value of a field in one memory channel's 32-bit size)"
            if rep.array_only else f"the number of variables ({len(var)})"))
        return False
    for f in spec.fields:
        if f.name in reals:
            _check_field(f, n, var, rep)
        elif f.name in rep.array_only:
            if packed_name(f) not in var:
                rep.errors.append(f"field '{f.name}' has no Real variables, so it needs its packed "
                                  f"channel '{packed_name(f)}' (array-only fields, contract 1.5)")
        elif f.required and f.name not in channel_only:
            _check_field(f, n, var, rep)
            if f.per_item and not mixed:
                rep.errors[-1] += f" nor its packed channel '{packed_name(f)}'"
    for group in spec.one_of:
        if not any(g in reals or g in channel_only for g in group):
            rep.errors.append("needs at least one of the inputs "
                              + " or ".join(f"'{first_name(spec.field(g))}'" for g in group)
                              + " (or their packed channels)")
    for group in spec.together:
        have = [g for g in group if g in reals or g in channel_only]
        if have and len(have) < len(group):
            rep.warnings.append(f"'{first_name(spec.field(have[0]))}' without "
                                + " and ".join(f"'{first_name(spec.field(g))}'" for g in group if g not in have)
                                + ": a host uses these outputs together only, so it ignores them")
    if rep.array_only:
        rep.warnings.append("array-only fields (contract 1.5): " + ", ".join(rep.array_only)
                            + ": no Real variables, a host moves them through their packed (or "
                            "memory) channels; hosts of contract 1.4 or older cannot use this FMU")
    return True


def check_fmu(path, role: str) -> Report:
    """Check the FMU at ``path`` against ``role`` (and, for an .fmu, warn when it carries no
    documentation/index.html, the FMI 2.0 entry page other hosts and users look for)."""
    rep = check_model_description(read_model_description(path), role)
    if Path(path).suffix.lower() != ".xml":
        with zipfile.ZipFile(path) as z:
            if "documentation/index.html" not in z.namelist():
                rep.warnings.append("no documentation/index.html: users of other hosts learn "
                                    "nothing of the unit but its variable names")
    return rep
