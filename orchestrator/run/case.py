"""Case files (TOML): what to couple, how, for how long, and what to record.

A case names each of its two units either as one of ours (``unit = "rigid_body"`` with a ``mesh``)
or as a path to any FMU that fulfils the role (``fmu = "my_fluid.fmu"``), plus ``[coupling]``,
``[time]``, ``[[probes]]`` and ``[output]``. Everything is validated up front; a :class:`CaseError`
names the file, the key and what was expected. A relative path in the file (``mesh.file``, ``fmu``,
``[output] dir``) is relative to the case file; one on the command line (``--out``) is relative to
the working directory. Without ``[output] dir`` results go to ``results/<name>`` in the working
directory.

Example::

    [case]
    name = "taylor_plate"
    [structure]
    unit = "rigid_body"
    mesh = { generator = "plate", lx = 1.0, ly = 1.0, nx = 4, ny = 4, normal = [-1, 0, 0] }
    parameters = { surface_density = 100.0 }
    [fluid]
    unit = "plane_wave"             # mesh defaults to the structure's
    parameters = { rho = 1000.0, c = 1500.0, P0 = 1e6, theta = 1e-4, direction = [1, 0, 0] }
    [coupling]
    dt = 1e-7
    [time]
    end = 5e-4
"""
from __future__ import annotations

import copy
import json
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from fmus.build import UNITS
from fmus.geometry.generators import CASE_GENERATORS

from ..errors import CaseError  # noqa: F401  (raised here; importers take it from case as before)
from . import schedule
from .reader import TableReader, finite, number, positive, vec3
from ..coupling.implicit import ImplicitOptions
from ..coupling.scheme import (DEFAULT_SCHEME, DEFAULT_SEQUENCE, PREDICTORS, SCHEMES, SEQUENCES,
                               coupling_problem, default_predictor)

#: our units per role (fmus.build.UNITS)
OURS = {role: tuple(k for k, u in UNITS.items() if u.role == role) for role in ("structure", "fluid")}
#: most communication steps a case may ask for (each is at least two FMI calls and a mapping);
#: beyond it a case is a typo (a dt off by orders of magnitude)
MAX_STEPS = 10**9


@dataclass(frozen=True)
class UnitSpec:
    """One unit of a case: ours (``unit`` + ``mesh``) or an external FMU (``fmu``)."""

    role: str
    unit: str | None            # one of ours, or None for an external FMU
    fmu: Path | None
    mesh: dict | str | None     # generator or file spec (ours only), "structure" = the structure's
    parameters: dict            # FMI parameters by case name (vectors as lists)
    config: dict                # build-time configuration of our units


@dataclass(frozen=True)
class Probe:
    """A recorded point value: ``field`` of ``unit`` at the item nearest ``point`` (m)."""

    name: str
    unit: str                   # "structure" | "fluid"
    field: str                  # contract field, e.g. "u", "v", "p"
    point: tuple
    component: str              # "x" | "y" | "z" | "normal" | "magnitude" | "value"
    overlay: str = ""           # another probe drawn on a second axis of this probe's plot


@dataclass(frozen=True)
class CouplingSpec:
    """``[coupling]``: how the two units are coupled (docs/coupling.md)."""

    dt: float                             # communication step, s
    sequence: str = DEFAULT_SEQUENCE      # which unit steps first (paper Table 1), "parallel", or "auto"
    loads: str = "consistent"             # or "conservative"
    support_radius: float = 1.5           # MLS support radius / local spacing of the interface maps
    normal_cos_min: float = 0.5
    scheme: str = DEFAULT_SCHEME          # or "implicit"
    implicit: dict = field(default_factory=dict)    # [coupling.implicit] (ImplicitOptions)
    check_stability: bool = True
    channels: str = "memory"     # fastest exchange channel used where an FMU offers it (see fmu.Unit)
    step_timeout: float = 600.0  # s: longest doStep before the unit is abandoned (fmu.UnitTimeout)
    predictor: str = default_predictor(DEFAULT_SCHEME)   # structure predictor (coupling.scheme)


@dataclass(frozen=True)
class TimeSpec:
    """``[time]``: the simulated interval, s; ``schedule``: the phases after the first, each
    (t_from, dt): from t_from on the communication step is dt ([coupling] dt before the first)."""

    start: float
    end: float
    schedule: tuple = ()


@dataclass(frozen=True)
class OutputSpec:
    """``[output]``: where results go and what is recorded."""

    dir: Path = Path("results")
    every: int = 1                        # record every ``every``-th step
    plots: bool = True
    fields: bool = True                   # false: probes, balance and energies only
    snapshots: tuple = ()                 # times (s) of the deformed-shape plots


@dataclass(frozen=True)
class Case:
    """A validated case. Frozen: derive a changed one with :meth:`replace`, which validates it."""

    path: Path
    text: str
    name: str
    description: str
    structure: UnitSpec
    fluid: UnitSpec
    coupling: CouplingSpec
    time: TimeSpec
    probes: tuple = ()
    output: OutputSpec = OutputSpec()
    data: dict = field(default_factory=dict, repr=False, compare=False)   # the TOML table

    @property
    def n_steps(self) -> int:
        return int(schedule.step_counts(self.phases(), self.time.end).sum())

    def phases(self) -> list:
        """[(t_from, dt)]: [coupling] dt from the start, then [time] schedule."""
        return [(self.time.start, self.coupling.dt), *self.time.schedule]

    def step_sizes(self):
        """The communication step of every step, in order (n_steps,), s."""
        return schedule.step_sizes(self.phases(), self.time.end)

    @property
    def max_dt(self) -> float:
        return max(dt for _, dt in self.phases())

    def replace(self, changes: dict) -> "Case":
        """This case with the case-file keys ``changes`` ({dotted key: value}, e.g.
        ``{"time.end": 1e-3, "structure.mesh": {...}, "output.dir": "out"}``) set, validated as a
        case file is (CaseError naming the file and key). The case text gets a comment line per
        change but ``output.dir`` (where results go, like ``--out``, is not part of the case, and
        like ``--out`` a relative one is relative to the working directory); the output folder
        stays unless ``output.dir`` is changed."""
        data = copy.deepcopy(self.data)
        for key, value in changes.items():
            set_key(data, key, copy.deepcopy(value), f"{self.path}: replace")
        lines = [f"# {k} = {json.dumps(v, default=str)}  (Case.replace)" for k, v in changes.items()
                 if k != "output.dir"]
        text = self.text if not lines else self.text.rstrip("\n") + "\n\n" + "\n".join(lines) + "\n"
        out = Path(changes.get("output.dir", self.output.dir))     # as --out: not relative to the file
        if "output.dir" in changes:
            data["output"]["dir"] = str(out.absolute())
        return parse_case(data, self.path, text, output_dir=out)


def set_key(data: dict, key: str, value, where: str, error=None):
    """Set the dotted ``key`` of the case table ``data`` (creating missing tables; list items by
    index, e.g. ``probes.0.point``); ``error`` (default CaseError) names ``where`` and the key."""
    error = error or CaseError
    parts = key.split(".")
    if any(not p for p in parts):
        raise error(f"{where}: key {key!r}: expected dotted names like 'fluid.parameters.P0'")
    node = data
    for i, p in enumerate(parts[:-1]):
        here = ".".join(parts[:i + 1])
        if isinstance(node, list):
            if not p.isdigit() or int(p) >= len(node):
                raise error(f"{where}: key {key!r}: {here!r}: no item {p} "
                            f"(the list has {len(node)})")
            node = node[int(p)]
        elif isinstance(node, dict):
            node = node.setdefault(p, {})
        if not isinstance(node, (dict, list)):
            raise error(f"{where}: key {key!r}: {here!r} is a {type(node).__name__}, not a table")
    last = parts[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise error(f"{where}: key {key!r}: no item {last} (the list has {len(node)})")
        node[int(last)] = value
    else:
        node[last] = value


# --- loading ---------------------------------------------------------------------------------------

def shipped_cases() -> dict[str, Path]:
    """Cases installed with the package, by name."""
    root = resources.files("orchestrator") / "cases"
    return {p.name[:-5]: Path(str(p)) for p in root.iterdir() if p.name.endswith(".toml")}


def resolve(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise CaseError(f"{p}: case file not found")
        return p
    cases = shipped_cases()
    if name_or_path in cases:
        return cases[name_or_path]
    raise CaseError(f"{name_or_path!r}: neither a case file nor a shipped case "
                    f"(shipped: {', '.join(sorted(cases))})")


def read_case_data(name_or_path) -> tuple[Path, str, dict]:
    """(path, text, TOML table) of a case file or shipped case name, not yet validated."""
    path = resolve(str(name_or_path))
    if path.is_dir():
        raise CaseError(f"{path}: is a folder, not a case file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise CaseError(f"{path}: cannot read the case file ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise CaseError(f"{path}: line {line}: not UTF-8 text (byte {raw[exc.start:exc.start + 1]!r}); "
                        "case files are TOML, which is UTF-8") from None
    try:
        return path, text, tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise CaseError(f"{path}: not valid TOML: nested too deeply") from None


def load_case(name_or_path, *, output_dir=None) -> Case:
    """Read and validate a case (file path or shipped case name)."""
    path, text, data = read_case_data(name_or_path)
    return parse_case(data, path, text, output_dir=output_dir)


def case_from_dict(data: dict, path, *, text: str = "", output_dir=None) -> Case:
    """Validate a case given as its TOML table (e.g. a case read by ``read_case_data`` and then
    modified); ``path`` is where relative paths are resolved from and what messages name."""
    return parse_case(data, Path(path), text, output_dir=output_dir)


def check_folder(folder, what: str) -> Path:
    """``folder`` as a Path, if it is or can be created as a folder (CaseError naming ``what``, e.g.
    "--out", if it or one of its parents is a file)."""
    folder = Path(folder)
    for p in (folder, *folder.parents):
        try:
            if not p.exists():
                continue
        except OSError as exc:
            raise CaseError(f"{what}: {folder}: cannot be used as a folder ({exc.strerror or exc})") from None
        if not p.is_dir():
            where = "is a file" if p == folder else f"lies under {p}, which is a file"
            raise CaseError(f"{what}: {folder} {where}, not a folder")
        break
    return folder


#: range of ``[coupling] support_radius`` (docs/mapping.md, "Radius rule"): below 1 the support is
#: narrower than the local spacing and the maps hold only by enlarging it; above 4 a sphere's
#: quadratic field is mapped 10 x less accurately than at the default 1.5
SUPPORT_RANGE = (1.0, 4.0)


def _support(v):
    lo, hi = SUPPORT_RANGE
    return None if lo <= v <= hi else \
        f"expected a support radius / local spacing in [{lo:g}, {hi:g}], got {v!r}"


def _jsonable(v) -> bool:
    """Whether a TOML value has a JSON form (TOML dates and times have none)."""
    if isinstance(v, dict):
        return all(_jsonable(x) for x in v.values())
    if isinstance(v, list):
        return all(_jsonable(x) for x in v)
    return isinstance(v, (str, int, float, bool)) and not (isinstance(v, float) and not math.isfinite(v))


def _parse_params(path, where, table):
    r = TableReader(path, where, table)
    out = {}
    for k, v in table.items():
        r.used.add(k)
        if isinstance(v, list):
            if not v or not all(number(x) for x in v):
                raise r.err(k, f"expected a number, string or list of numbers, got {v!r}")
            if not all(math.isfinite(x) for x in v):
                raise r.err(k, f"expected finite numbers, got {v!r}")
        elif not isinstance(v, (int, float, str, bool)):
            raise r.err(k, f"expected a number, string or list of numbers, got {type(v).__name__}")
        elif isinstance(v, float) and finite(v):
            raise r.err(k, finite(v))
        out[k] = v      # names, types and ranges: the unit's (orchestrator.units.check_parameters)
    return out


def _parse_mesh(path, where, spec, base):
    if isinstance(spec, str):
        spec = {"file": spec}
    r = TableReader(path, where, spec)
    if "file" in spec:
        f = Path(r.get("file", str))
        f = f if f.is_absolute() else base / f
        if not f.exists():
            raise r.err("file", f"mesh file {f} not found")
        out = {"file": str(f)}
        r.finish()
        return out
    gen = r.get("generator", str, expected="a mesh generator name or a 'file'",
                check=lambda g: None if g in CASE_GENERATORS else
                f"unknown generator {g!r} (expected one of {', '.join(CASE_GENERATORS)})")
    out = {"generator": gen}
    for k, v in spec.items():
        if k == "generator":
            continue
        r.used.add(k)
        if isinstance(v, list):
            msg = vec3(v)
            if msg:
                raise r.err(k, msg)
        elif not isinstance(v, (int, float, str)):     # bool is an int: a flag such as capped
            raise r.err(k, f"expected a number, string, flag or 3-vector, got {v!r}")
        elif number(v) and k not in ("center",) and positive(v):
            raise r.err(k, positive(v))
        out[k] = v
    return out


def _parse_unit(path, role, table, base):
    r = TableReader(path, role, table)
    unit = r.get("unit", str, None)
    fmu = r.get("fmu", str, None)
    if (unit is None) == (fmu is None):
        raise r.err("unit", f"give exactly one of 'unit' (ours: {', '.join(OURS[role])}) "
                            "or 'fmu' (path to an FMU)")
    if unit is not None and unit not in OURS[role]:
        raise r.err("unit", f"unknown {role} unit {unit!r} (ours: {', '.join(OURS[role])}; "
                            "use 'fmu = \"path.fmu\"' for any other FMU)")
    fmu_path = None
    if fmu is not None:
        fmu_path = Path(fmu) if Path(fmu).is_absolute() else base / fmu
        if not fmu_path.exists():
            raise r.err("fmu", f"FMU file {fmu_path} not found")
    mesh = None
    if unit is not None:
        raw = r.get("mesh", (dict, str), None if role == "fluid" else ...,
                    expected="a mesh table {generator=...} or {file=...}")
        if raw == "structure" or raw is None:
            mesh = "structure"
        else:
            mesh = _parse_mesh(path, f"{role}.mesh", raw, base)
    params = _parse_params(path, f"{role}.parameters", r.get("parameters", dict, {}))
    config = r.get("config", dict, {})
    if config:
        cr = TableReader(path, f"{role}.config", config)
        if unit is None:
            raise cr.err(sorted(config)[0], "a build-time configuration of our units; an external "
                                            "FMU ('fmu = ...') takes parameters only")
        cr.used.update(k for k in config if k in UNITS[unit].config_keys)
        cr.finish()
        bad = next((k for k, v in config.items() if not _jsonable(v)), None)
        if bad is not None:
            raise cr.err(bad, f"expected numbers, strings, true/false, lists and tables only "
                              f"(no dates, no nan/inf), got {config[bad]!r}")
    r.finish()
    return UnitSpec(role, unit, fmu_path, mesh, params, config)


def _field_shape(role: str, name: str) -> str | None:
    """The contract shape of field ``name`` of ``role`` ("vector", "item", "scalar"), None if the
    contract has no such field (the run names the fields the FMU has)."""
    from interface import contract
    try:
        return contract.ROLES[role].field(name).shape
    except KeyError:
        return None


def _component_problem(v, field, shape):
    if shape in ("item", "scalar"):
        return None if v == "value" else (f"field {field!r} is a scalar per item: expected "
                                           f"'value', got {v!r}")
    if v in ("x", "y", "z", "normal", "magnitude", "value"):
        return None
    return f"expected x, y, z, normal, magnitude or value, got {v!r}"


def parse_case(data: dict, path: Path, text: str = "", *, output_dir=None) -> Case:
    """The case of the parsed TOML ``data`` of the file ``path``, one table after the other (a
    CaseError naming the file, the table and the key for the first problem)."""
    base = path.parent
    top = TableReader(path, "top level", data)
    head = TableReader(path, "case", top.get("case", dict, {}))
    name = head.get("name", str, path.stem)
    description = head.get("description", str, "")
    head.finish()
    structure = _parse_unit(path, "structure", top.get("structure", dict), base)
    fluid = _parse_unit(path, "fluid", top.get("fluid", dict), base)
    if fluid.mesh == "structure" and structure.unit is None:
        raise CaseError(f"{path}: [fluid] mesh: missing (the structure is an external FMU, so the "
                        "fluid mesh cannot default to the structure's)")
    c = TableReader(path, "coupling", top.get("coupling", dict))
    coupling = _parse_coupling(c, path)
    time = _parse_time(TableReader(path, "time", top.get("time", dict)), c, coupling.dt)
    probes = _parse_probes(path, top.get("probes", list, []))
    output = _parse_output(TableReader(path, "output", top.get("output", dict, {})), base, name, time,
                           output_dir)
    top.finish()
    return Case(path=path, text=text, name=name, description=description, structure=structure,
                fluid=fluid, coupling=coupling, time=time, probes=tuple(probes), output=output,
                data=copy.deepcopy(data))


def _parse_coupling(c: TableReader, path: Path) -> CouplingSpec:
    """[coupling]."""
    dt = c.get("dt", (int, float), check=positive)

    def one_of(values):
        return lambda v: None if v in values else f"expected one of {', '.join(map(repr, values))}, got {v!r}"
    c.removed("order", "sequence", why="which unit steps first; order names the fluid's DAA order")
    sequence = c.get("sequence", str, DEFAULT_SEQUENCE, check=one_of(SEQUENCES))
    loads = c.get("loads", str, "consistent",
                  check=lambda v: None if v in ("consistent", "conservative") else
                  f"expected 'consistent' or 'conservative', got {v!r}")
    c.removed("support", "support_radius", why="the MLS support radius / local spacing; supports are the shell's")
    support = c.get("support_radius", (int, float), CouplingSpec.support_radius, check=_support)
    cosmin = c.get("normal_cos_min", (int, float), 0.5,
                   check=lambda v: None if -1 <= v <= 1 else f"expected a cosine in [-1, 1], got {v}")
    scheme = c.get("scheme", str, DEFAULT_SCHEME, check=one_of(SCHEMES))
    implicit = c.get("implicit", dict, {})
    predictor = c.get("predictor", str, default_predictor(scheme), check=one_of(PREDICTORS))
    problem = coupling_problem(scheme, sequence, predictor)
    if problem is not None:
        raise c.err(*problem)
    problem = ImplicitOptions.problem(implicit)
    if problem is not None:
        raise CaseError(f"{path}: [coupling.implicit] {problem[0]}: {problem[1]}")
    check_stability = c.get("check_stability", bool, True)
    from ..fmu.unit import CHANNELS
    packed = c.get("packed", bool, True)     # the 1.2 spelling: packed = false is channels = "real"
    channels = c.get("channels", str, "memory" if packed else "real",
                     check=lambda v: None if v in CHANNELS else
                     f"expected one of {', '.join(map(repr, CHANNELS))}, got {v!r}")
    step_timeout = c.get("step_timeout", (int, float), CouplingSpec.step_timeout, check=positive)
    c.finish()
    return CouplingSpec(dt=float(dt), sequence=sequence, loads=loads, support_radius=float(support),
                        normal_cos_min=float(cosmin), scheme=scheme, implicit=implicit,
                        check_stability=check_stability, channels=channels,
                        step_timeout=float(step_timeout), predictor=predictor)


def _parse_time(tm: TableReader, c: TableReader, dt: float) -> TimeSpec:
    """[time], and the communication step ``dt`` of [coupling] (its reader ``c``) against it."""
    start = tm.get("start", (int, float), 0.0, check=finite)
    end = tm.get("end", (int, float), check=finite)
    if end <= start:
        raise tm.err("end", f"expected an end time > start ({start}), got {end!r}")
    if not math.isfinite(end - start):
        raise tm.err("end", f"the run end - start = {end - start!r} s is not a finite duration")
    phases = schedule.parse(tm, c, start, end, dt, MAX_STEPS)
    if dt < 2.0 ** -40 * max(abs(start), abs(end)):     # t + dt would round to (nearly) t
        raise c.err("dt", f"communication step {dt!r} is below the float64 resolution of the run's "
                          f"times (start {start!r}, end {end!r}): steps would not advance the time")
    tm.finish()
    return TimeSpec(float(start), float(end), phases)


def _parse_probes(path: Path, raw_probes: list) -> list:
    """[[probes]]: names unique, overlays naming another probe."""
    probes = []
    for i, p in enumerate(raw_probes):
        pr = TableReader(path, f"probes[{i}]", p)
        pname = pr.get("name", str)
        punit = pr.get("unit", str, "structure",
                       check=lambda v: None if v in ("structure", "fluid") else
                       f"expected 'structure' or 'fluid', got {v!r}")
        pfield = pr.get("field", str, "u" if punit == "structure" else "p")
        point = pr.get("point", list, check=vec3)
        shape = _field_shape(punit, pfield)
        scalar = shape in ("item", "scalar")
        comp = pr.get("component", str, "value" if scalar or pfield.startswith("p") else "magnitude",
                      check=lambda v: _component_problem(v, pfield, shape))
        overlay = pr.get("overlay", str, "")
        pr.finish()
        if any(q.name == pname for q in probes):
            raise pr.err("name", f"duplicate probe name {pname!r}")
        probes.append(Probe(pname, punit, pfield, tuple(float(x) for x in point), comp, overlay))
    names = {q.name for q in probes}
    for i, q in enumerate(probes):
        if q.overlay and q.overlay not in names:
            raise CaseError(f"{path}: [probes[{i}]] overlay: no probe named {q.overlay!r} "
                            f"(probes: {', '.join(sorted(names))})")
    return probes


def _parse_output(out: TableReader, base: Path, name: str, time: TimeSpec, output_dir) -> OutputSpec:
    """[output] (its folder relative to the case file; ``output_dir`` given replaces it)."""
    start, end = time.start, time.end
    odir = out.get("dir", str, None)      # relative to the case file, like every path in it
    odir = Path(f"results/{name}") if odir is None else base / odir if not Path(odir).is_absolute() \
        else Path(odir)
    every = out.get("every", int, 1, check=lambda v: None if v >= 1 else f"expected >= 1, got {v}")
    plots = out.get("plots", bool, True)
    fields = out.get("fields", bool, True)
    snaps = out.get("snapshots", list, [])
    if not all(number(s) and start <= s <= end for s in snaps):
        raise out.err("snapshots", f"expected a list of times within [{start}, {end}], got {snaps!r}")
    out.finish()
    return OutputSpec(dir=Path(output_dir) if output_dir else odir, every=every, plots=plots,
                      fields=fields, snapshots=tuple(float(s) for s in snaps))
