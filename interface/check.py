"""Check whether an FMU fulfils a contract role, from its modelDescription.xml alone.

``check_fmu(path, role)`` returns a :class:`Report` listing every violation by variable name (and
warnings for things that are allowed but limit what a master can do). Standard library only.
"""
from __future__ import annotations

import os
import re
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree

from .contract import (MEMORY_PREFIX, ROLES, Field, channel_kind, first_name, max_items, memory_names,
                       packable, packed_name, variable_names)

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


class FMUFileError(ValueError):
    """The file is not a usable FMU (missing, a folder, not a zip archive, no or an oversized
    modelDescription.xml); the message names the file."""


#: default cap on an FMU's total uncompressed size, bytes (see :func:`max_fmu_bytes`)
DEFAULT_MAX_FMU_BYTES = 2 << 30
#: default cap on the size of modelDescription.xml, bytes ($UNDEX_MAX_MD_BYTES): the paper-mesh
#: FMUs' are 7 MB for 1,986 items (3.6 kB per item), so 256 MiB is room for ~70,000 items, while
#: parsing stays within a few GB of memory
DEFAULT_MAX_MD_BYTES = 256 << 20


def env_bytes(name: str, default: int) -> int:
    """A size in bytes from the environment variable ``name`` (an integer, optionally with a K, M
    or G suffix for KiB, MiB, GiB), ``default`` when unset; FMUFileError naming it when malformed."""
    raw = os.environ.get(name, "").strip()
    if not raw:
        return default
    scale = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30}.get(raw[-1].upper(), 1)
    try:
        value = int(float(raw[:-1] if scale > 1 else raw) * scale)
    except (ValueError, OverflowError):
        raise FMUFileError(f"${name}: expected a size in bytes (e.g. 4G), got {raw!r}") from None
    if value <= 0:
        raise FMUFileError(f"${name}: expected a size > 0, got {raw!r}")
    return value


def max_fmu_bytes() -> int:
    """The largest total uncompressed size of an FMU archive that is read or unpacked, bytes:
    ``$UNDEX_MAX_FMU_BYTES`` (e.g. ``8G``), default 2 GiB.

    A guard against zip bombs (a few MB expanding to many GB). The paper-mesh FMUs (1,986 items)
    unpack to 8 MB, so the default leaves a factor 250 for finer meshes and FMUs that carry large
    resources, yet refuses an archive that would fill a disk."""
    return env_bytes("UNDEX_MAX_FMU_BYTES", DEFAULT_MAX_FMU_BYTES)


def _archive(path) -> zipfile.ZipFile:
    path = Path(path)
    if not path.exists():
        raise FMUFileError(f"{path}: no such FMU")
    if path.is_dir():
        raise FMUFileError(f"{path}: is a folder, not an FMU file (an FMU is a zip archive)")
    try:
        return zipfile.ZipFile(path)
    except zipfile.BadZipFile:
        raise FMUFileError(f"{path}: not an FMU (not a zip archive)") from None
    except OSError as exc:
        raise FMUFileError(f"{path}: cannot read the FMU ({exc.strerror or exc})") from None


def unpacked_size(path) -> int:
    """Total uncompressed size of the FMU archive at ``path``, bytes (FMUFileError beyond
    :func:`max_fmu_bytes`). Python's zipfile never inflates a member past its declared size (a
    member that claims less than it holds fails its CRC check), so the declared sizes bound what
    extraction writes."""
    with _archive(path) as z:
        total = sum(i.file_size for i in z.infolist())
    limit = max_fmu_bytes()
    if total > limit:
        raise FMUFileError(f"{path}: unpacks to {total / 2**20:.0f} MiB, more than the limit of "
                           f"{limit / 2**20:.0f} MiB (set $UNDEX_MAX_FMU_BYTES to allow more)")
    return total


def model_description_bytes(path) -> bytes:
    """The modelDescription.xml of the FMU at ``path`` (FMUFileError naming the file if there is
    none, the archive is corrupt, or the archive is larger unpacked than :func:`max_fmu_bytes`)."""
    unpacked_size(path)
    limit = env_bytes("UNDEX_MAX_MD_BYTES", DEFAULT_MAX_MD_BYTES)
    try:
        with _archive(path) as z:
            size = z.getinfo("modelDescription.xml").file_size
            if size > limit:
                raise FMUFileError(f"{path}: modelDescription.xml is {size / 2**20:.0f} MiB, more "
                                   f"than the limit of {limit / 2**20:.0f} MiB (set "
                                   "$UNDEX_MAX_MD_BYTES to allow more)")
            return z.read("modelDescription.xml")
    except KeyError:
        raise FMUFileError(f"{path}: not an FMU (no modelDescription.xml)") from None
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, NotImplementedError, RuntimeError,
            ValueError) as exc:
        # a corrupt member (bad CRC, truncated or invalid deflate data), an unsupported compression
        # or an encrypted entry
        raise FMUFileError(f"{path}: modelDescription.xml cannot be read ({exc})") from None


def read_model_description(path) -> ElementTree.Element:
    """The root element of an FMU's (or a bare XML file's) model description (FMUFileError naming
    the file if it cannot be read or is not well-formed XML)."""
    path = Path(path)
    try:
        if path.suffix.lower() == ".xml" and path.is_file():
            return ElementTree.parse(path).getroot()
        return ElementTree.fromstring(model_description_bytes(path))
    except ElementTree.ParseError as exc:
        raise FMUFileError(f"{path}: modelDescription.xml is not well-formed XML ({exc})") from None


def _variables(root) -> dict[str, dict]:
    out = {}
    mv = root.find("ModelVariables")
    for sv in (mv if mv is not None else []):
        typ = next((c for c in sv if c.tag in ("Real", "Integer", "Boolean", "String",
                                               "Enumeration")), None)
        vr = sv.get("valueReference", "")
        out[sv.get("name")] = {
            "vr": int(vr) if vr.isdigit() and int(vr) < 2**32 else None,   # fmi2ValueReference: unsigned 32 bits
            "vr_text": vr,
            "causality": sv.get("causality", "local"),
            "variability": sv.get("variability", "continuous"),
            "type": None if typ is None else typ.tag,
            "unit": None if typ is None else typ.get("unit"),
            "start": None if typ is None else typ.get("start"),
        }
    return out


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
        if v["type"] != "Real":
            rep.errors.append(f"'{nm}' has type {v['type']}, expected Real")
            return
        if v["causality"] != f.causality:
            rep.errors.append(f"'{nm}' has causality '{v['causality']}', expected '{f.causality}'")
            return
        if v["variability"] != f.variability:
            rep.errors.append(f"'{nm}' has variability '{v['variability']}', "
                              f"expected '{f.variability}'")
            return
        if v["unit"] is not None and v["unit"] != f.unit:
            rep.errors.append(f"'{nm}' has unit '{v['unit']}', expected '{f.unit}'")
            return
    if first["unit"] is None:
        rep.warnings.append(f"field '{f.name}' declares no unit (the contract's is '{f.unit}')")
    vrs = [var[nm]["vr"] for nm in names]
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
        if v["type"] != "String" or v["causality"] != caus or v["variability"] != vary:
            rep.errors.append(f"'{name}' must be a String with causality '{caus}' and "
                              f"variability '{vary}' (found {v['type']}, '{v['causality']}', "
                              f"'{v['variability']}')")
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
            if v["type"] != "Integer" or v["causality"] != caus or v["variability"] != vary:
                rep.errors.append(f"'{nm}' must be an Integer with causality '{caus}' and "
                                  f"variability '{vary}' (found {v['type']}, '{v['causality']}', "
                                  f"'{v['variability']}')")
    return names


def _has_channel(f: Field, var: dict) -> bool:
    return packable(f) and (packed_name(f) in var or any(nm in var for nm in memory_names(f)))


def _check_portability(root, rep: Report) -> None:
    """Warnings (not contract violations: our master sets its own times) for what other hosts
    need: a DefaultExperiment with a positive stop time and step size (``fmpy simulate`` and
    libcosim's single-FMU runs use it; without one fmpy runs 0-1 s)."""
    de = root.find("DefaultExperiment")
    if de is None:
        rep.warnings.append("no <DefaultExperiment>: hosts that run the FMU alone fall back to "
                            "their own times (fmpy simulate: 0 to 1 s)")
        return
    try:
        t0 = float(de.get("startTime", "0"))
        t1 = float(de.get("stopTime", "nan"))
        h = float(de.get("stepSize", "nan"))
    except ValueError:
        rep.warnings.append(f"<DefaultExperiment> has a non-numeric time: {dict(de.attrib)}")
        return
    if not t1 > t0:
        rep.warnings.append(f"<DefaultExperiment> has no stopTime after startTime ({dict(de.attrib)})")
    if not h > 0:
        rep.warnings.append(f"<DefaultExperiment> has no positive stepSize ({dict(de.attrib)})")


def check_model_description(root, role: str, path: str = "<fmu>") -> Report:
    """Check a parsed model description against ``role`` ("structure" or "fluid")."""
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}; expected one of {', '.join(ROLES)}")
    spec = ROLES[role]
    rep = Report(path=path, role=role)
    if root.get("fmiVersion") != "2.0":
        rep.errors.append(f"fmiVersion is {root.get('fmiVersion')!r}, expected '2.0'")
    cs = root.find("CoSimulation")
    if cs is None:
        rep.errors.append("no <CoSimulation> element: not a co-simulation FMU")
    else:
        rep.can_save_state = cs.get("canGetAndSetFMUstate", "false") == "true"
        if not rep.can_save_state:
            rep.warnings.append("canGetAndSetFMUstate is false: implicit coupling (rollback) "
                                "is not possible with this FMU")
        if cs.get("canSerializeFMUstate", "false") != "true" or not rep.can_save_state:
            rep.warnings.append("canSerializeFMUstate is false: checkpoints (undex run "
                                "--checkpoint-every) are not possible with this FMU")
    _check_portability(root, rep)
    var = _variables(root)
    for name, v in var.items():
        if name is None:
            rep.errors.append("a ScalarVariable without a name")
        if v["vr"] is None:
            rep.errors.append(f"'{name}' has valueReference {v['vr_text']!r}, expected an unsigned "
                              "32-bit integer")
    if rep.errors:
        return rep
    cnt = var.get(spec.count)
    if cnt is None:
        rep.errors.append(f"missing variable '{spec.count}' (Integer, causality output, "
                          "variability constant)")
        return rep
    if cnt["type"] != "Integer" or cnt["variability"] != "constant" or cnt["start"] is None:
        rep.errors.append(f"'{spec.count}' must be a constant Integer with a start value "
                          f"(found type {cnt['type']}, variability '{cnt['variability']}')")
        return rep
    try:
        n = int(cnt["start"])
    except ValueError:
        rep.errors.append(f"'{spec.count}' has start value {cnt['start']!r}, expected an integer")
        return rep
    rep.n_items = n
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
        return rep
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
    if rep.array_only:
        rep.warnings.append("array-only fields (contract 1.5): " + ", ".join(rep.array_only)
                            + ": no Real variables, a host moves them through their packed (or "
                            "memory) channels; hosts of contract 1.4 or older cannot use this FMU")
    packed = _check_packed(spec, n, var, rep) | _check_memory(spec, n, var, rep)
    known = {f.name for f in spec.fields}
    for name, v in var.items():
        m = _NAME.match(name)
        if m and m.group(1) in known or name == spec.count or name in packed:
            continue
        if v["causality"] == "input":
            rep.warnings.append(f"input '{name}' is not part of the contract; "
                                "the master never sets it")
    return rep


def check_fmu(path, role: str) -> Report:
    """Check the FMU at ``path`` against ``role`` (and, for an .fmu, warn when it carries no
    documentation/index.html, the FMI 2.0 entry page other hosts and users look for)."""
    root = read_model_description(path)
    rep = check_model_description(root, role, str(path))
    if Path(path).suffix.lower() != ".xml":
        with zipfile.ZipFile(path) as z:
            if "documentation/index.html" not in z.namelist():
                rep.warnings.append("no documentation/index.html: users of other hosts learn "
                                    "nothing of the unit but its variable names")
    return rep
