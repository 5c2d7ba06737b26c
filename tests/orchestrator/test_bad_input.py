"""The error contract for bad input (docs/cli.md, "Exit codes"): exit 2 and one message naming the file,
key, FMU or variable, never a traceback; a unit's own reason for refusing a parameter reaches the
user.

Three layers:
  * every class of bad input found so far (case values, paths, FMU files, parameters refused by a
    unit at initialization, values that used to be accepted silently, oversized archives), each
    through ``orchestrator.cli.main`` in-process (stderr captured);
  * fuzzing with hypothesis over the fields of a case file and over FMU archives; the property is
    the contract itself: ``main`` returns 0, 1 or 2 and never raises, and a 2 names the case file
    or the FMU. A case that passes validation and would need a new FMU build is counted as
    accepted without building (``_NoBuild``); one that needs only the session's FMUs runs (10 steps);
  * a few cases through the real command line (subprocess), to show that no traceback is printed.
The fuzz tests print their counts (inputs tried / contract held) with ``pytest -s``.
"""
from __future__ import annotations

import contextlib
import io
import os
import re
import signal
import struct
import subprocess
import sys
import tomllib
import zipfile
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from orchestrator.cli import main

REPO = Path(__file__).resolve().parents[2]

BASE = {
    "case": {"name": "fuzz"},
    "structure": {"unit": "rigid_body",
                  "mesh": {"generator": "plate", "lx": 1.0, "ly": 1.0, "nx": 2, "ny": 2,
                           "normal": [-1.0, 0.0, 0.0]},
                  "parameters": {"surface_density": 100.0}},
    "fluid": {"unit": "plane_wave",
              "parameters": {"rho": 1000.0, "c": 1500.0, "P0": 1.0e6, "theta": 1.0e-4,
                             "direction": [1.0, 0.0, 0.0]}},
    "coupling": {"dt": 1.0e-6},
    "time": {"end": 1.0e-5},
    "probes": [{"name": "v", "field": "v", "point": [0.0, 0.0, 0.0], "component": "x"}],
    "output": {"plots": False, "fields": False},
}


def _copy(x):
    if isinstance(x, dict):
        return {k: _copy(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_copy(v) for v in x]
    return x


class _NoBuild(BaseException):
    """Raised instead of building an FMU: the case passed validation (BaseException, so that
    the CLI's handlers do not turn it into an exit code)."""


@contextlib.contextmanager
def _signals_kept():
    """main(["run", ...]) installs SIGINT/SIGTERM handlers; give pytest its own back."""
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def run_main(args) -> tuple[int | str, str]:
    """(exit code of ``main(args)`` or "accepted" for _NoBuild, stderr, or stdout when stderr is
    empty: ``check`` prints its report there). Any other exception propagates: that is a
    traceback, a breach of the contract."""
    err, out = io.StringIO(), io.StringIO()
    with _signals_kept(), contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            rc = main([str(a) for a in args])
        except _NoBuild:
            rc = "accepted"
        except SystemExit as exc:     # argparse: a malformed command line
            rc = exc.code
    return rc, err.getvalue() or out.getvalue()


@pytest.fixture(scope="session")
def base_fmus(fmu_cache, tmp_path_factory):
    """The FMUs of BASE, built once (rigid body + plane wave on a 2 x 2 plate)."""
    case = tmp_path_factory.mktemp("base") / "base.toml"
    case.write_text(tomli_w.dumps(BASE))
    rc, err = run_main(["build", case, "--cache", fmu_cache])
    assert rc == 0, err
    return sorted(Path(fmu_cache).glob("*.fmu"))


@pytest.fixture
def no_build(monkeypatch):
    """No FMU is built (a case that would need one counts as accepted) and a run that starts
    stops after at most 10 steps (a valid fuzzed case may ask for millions)."""
    from pythonfmu.builder import FmuBuilder

    from orchestrator.run.case import Case

    def refuse(*a, **k):
        raise _NoBuild
    monkeypatch.setattr(FmuBuilder, "build_FMU", staticmethod(refuse))
    steps = Case.n_steps.fget
    monkeypatch.setattr(Case, "n_steps", property(lambda self: min(steps(self), 10)))


def write(tmp_path, data, name="case.toml") -> Path:
    p = tmp_path / name
    p.write_text(tomli_w.dumps(data))
    return p


def run_case_file(case, tmp_path, fmu_cache, *extra):
    return run_main(["run", case, "--cache", fmu_cache, "--out", tmp_path / "out", "--no-plots",
                     "--no-progress", *extra])


# --- every class found so far -------------------------------------------------------------------

def _set(path, value):
    def edit(d):
        *head, last = path
        for k in head:
            d = d[k]
        if value is _DELETE:
            d.pop(last, None)
        else:
            d[last] = value
        return d
    return edit


_DELETE = object()

# (id, edit of BASE, texts the message must contain)
CASE_VALUES = [
    ("start nan", _set(("time", "start"), float("nan")), ["[time] start", "finite"]),
    ("start -inf", _set(("time", "start"), float("-inf")), ["[time] start", "finite"]),
    ("end inf", _set(("time", "end"), float("inf")), ["[time] end", "finite"]),
    ("1e300 steps", _set(("coupling", "dt"), 1e-300), ["[coupling] dt", "[time] start", "1e+09"]),
    ("dt below time resolution", lambda d: (_set(("time", "start"), 1.0e9)(d),
                                            _set(("time", "end"), 1.0e9 + 1e-5)(d)),
     ["[coupling] dt", "resolution"]),
    ("nan probe point", lambda d: d["probes"][0].__setitem__("point", [float("nan"), 0.0, 0.0]),
     ["[probes[0]] point", "finite"]),
    ("component x on a scalar field", lambda d: d["probes"].append(
        {"name": "p", "unit": "fluid", "field": "p", "point": [0.0, 0.0, 0.0], "component": "x"}),
     ["[probes[1]] component", "scalar"]),
    ("nan parameter", _set(("fluid", "parameters", "theta"), float("nan")),
     ["[fluid.parameters] theta", "finite"]),
    ("inf in a vector parameter", _set(("fluid", "parameters", "direction"), [1.0, float("inf"), 0.0]),
     ["[fluid.parameters] direction", "finite"]),
    ("nan mesh size", _set(("structure", "mesh", "lx"), float("nan")), ["[structure.mesh] lx"]),
    ("config on an external FMU", lambda d: d["fluid"].update(fmu="x.fmu", config={"a": 1}) or
     d["fluid"].pop("unit"), ["[fluid"]),
    ("unknown config key", _set(("structure", "config"), {"supportz": []}),
     ["[structure.config] supportz", "unknown key"]),
    ("implicit max_iterations inf", lambda d: d["coupling"].update(
        scheme="implicit", implicit={"max_iterations": float("inf")}), ["[coupling.implicit]", "max_iterations", "integer >= 1"]),
    ("2-vector direction", _set(("fluid", "parameters", "direction"), [1.0, 0.0]),
     ["[fluid.parameters]", "direction", "direction[1..3]", "list of 3"]),
    ("scalar for a vector parameter", _set(("fluid", "parameters", "direction"), 1.0),
     ["direction[1..3]"]),
]


@pytest.mark.parametrize("desc,edit,expected", CASE_VALUES, ids=[c[0] for c in CASE_VALUES])
def test_bad_case_value(tmp_path, fmu_cache, base_fmus, no_build, desc, edit, expected):
    data = _copy(BASE)
    edit(data)
    case = write(tmp_path, data)
    rc, err = run_case_file(case, tmp_path, fmu_cache)
    assert rc == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    for text in expected:
        assert text in err, err
    if "FMU" not in err:
        assert str(case) in err, err


@pytest.mark.parametrize("old, new, value", [("support", "support_radius", 2.0),
                                             ("order", "sequence", "structure_first")])
def test_renamed_coupling_key_is_an_error_naming_the_new_one(tmp_path, old, new, value):
    """[coupling] support (now support_radius) and order (now sequence: "order" names the fluid's
    DAA order), renamed before 0.1: a case giving the old key is refused, naming both keys."""
    from orchestrator.run.case import CaseError, load_case

    data = _copy(BASE)
    data["coupling"][old] = value
    with pytest.raises(CaseError, match=rf"\[coupling\] {old}: this key was renamed {new} .*: call it {new}"):
        load_case(write(tmp_path, data))


def test_implicit_coupling_refuses_structure_first(tmp_path):
    """Implicit coupling always iterates the fluid first: a case asking it for structure_first is
    refused (exit 2 from the CLI), naming the file and key, where it used to be ignored silently."""
    from orchestrator.run.case import CaseError, load_case

    data = _copy(BASE)
    data["coupling"]["scheme"] = "implicit"
    data["coupling"]["sequence"] = "fluid_first"
    assert load_case(write(tmp_path, data)).coupling.sequence == "fluid_first"
    data["coupling"]["sequence"] = "structure_first"
    path = write(tmp_path, data)
    with pytest.raises(CaseError, match=re.escape(f"{path}: [coupling] sequence: 'structure_first' "
                                                  "needs scheme = 'explicit'")):
        load_case(path)


def test_case_is_frozen_and_replace_validates(tmp_path):
    """A Case cannot be changed after validation; Case.replace gives a changed copy, validated as
    a case file (a bad value is a CaseError naming the file and key), the original untouched."""
    import dataclasses

    from orchestrator.run.case import CaseError, load_case

    path = write(tmp_path, BASE)
    case = load_case(path)
    with pytest.raises(dataclasses.FrozenInstanceError):
        case.coupling.dt = 1.0
    new = case.replace({"time.end": 2.0e-5, "coupling.sequence": "structure_first",
                        "fluid.parameters.theta": 2.0e-4})
    assert (new.time.end, new.coupling.sequence, new.fluid.parameters["theta"]) == (
        2.0e-5, "structure_first", 2.0e-4)
    assert (case.time.end, case.coupling.sequence, case.fluid.parameters["theta"]) == (
        1.0e-5, "auto", 1.0e-4)
    assert new.n_steps == 20 and "# time.end = 2e-05  (Case.replace)" in new.text
    for changes, named in [({"time.end": -1.0}, "[time] end"),
                           ({"coupling.sequence": "sideways"}, "[coupling] sequence"),
                           ({"output.every": 0}, "[output] every")]:
        with pytest.raises(CaseError, match=re.escape(f"{path}: {named}")):
            case.replace(changes)


def test_paths(tmp_path, fmu_cache, base_fmus, no_build):
    """An output folder or cache that is a file or lies under one, a folder as the case, a case
    file that is not UTF-8: exit 2 naming the path and the option."""
    afile = tmp_path / "afile"
    afile.write_text("x")
    case = write(tmp_path, BASE)
    for args, expected in [
        (["run", case, "--out", afile], ["--out", str(afile), "is a file"]),
        (["run", case, "--out", afile / "sub"], ["--out", "lies under", str(afile)]),
        (["run", case, "--cache", afile, "--out", tmp_path / "o"], ["--cache", "is a file"]),
        (["build", case, "--cache", afile / "x"], ["--cache", "lies under"]),
        (["run", tmp_path], [str(tmp_path), "is a folder, not a case file"]),
    ]:
        rc, err = run_main(args)
        assert rc == 2, (args, err)
        assert all(t in err for t in expected), (args, err)
    data = _copy(BASE)
    data["output"]["dir"] = str(afile / "results")
    rc, err = run_main(["run", write(tmp_path, data, "out.toml"), "--cache", fmu_cache])
    assert rc == 2 and "[output] dir" in err and "lies under" in err, err
    latin = tmp_path / "latin1.toml"
    latin.write_bytes(tomli_w.dumps(BASE).encode().replace(b'"fuzz"', b'"f\xe9"'))
    rc, err = run_main(["run", latin])
    assert rc == 2 and str(latin) in err and "line 2" in err and "UTF-8" in err, err


# --- FMU files ----------------------------------------------------------------------------------

def _zip(path, members: dict) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return path


def _members(fmu) -> dict:
    with zipfile.ZipFile(fmu) as z:
        return {i.filename: z.read(i.filename) for i in z.infolist()}


def _declare_size(path: Path, member: str, size: int) -> Path:
    """Rewrite the declared uncompressed size of ``member`` (local header and central directory),
    as a zip bomb's headers state it, without writing the data."""
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        info = z.getinfo(member)
    struct.pack_into("<I", raw, info.header_offset + 22, size)
    pos = raw.find(b"PK\x01\x02")                   # central directory entries
    while pos >= 0:
        n, m, k = struct.unpack_from("<HHH", raw, pos + 28)
        if raw[pos + 46:pos + 46 + n].decode() == member:
            struct.pack_into("<I", raw, pos + 24, size)
        pos = raw.find(b"PK\x01\x02", pos + 46 + n + m + k)
    path.write_bytes(bytes(raw))
    return path


def _fluid_fmu(base_fmus):
    return next(p for p in base_fmus if p.name.startswith("plane_wave"))


def _md(base_fmus) -> str:
    return _members(_fluid_fmu(base_fmus))["modelDescription.xml"].decode()


def bad_fmus(tmp_path, base_fmus):
    good = _members(_fluid_fmu(base_fmus))
    md = good["modelDescription.xml"].decode()
    first_vr = md.index('valueReference="') + len('valueReference="')
    out = {
        "not a zip": (tmp_path / "text.fmu", "not an FMU (not a zip archive)"),
        "empty zip": (_zip(tmp_path / "empty.fmu", {}), "no modelDescription.xml"),
        "no modelDescription": (_zip(tmp_path / "nomd.fmu", {k: v for k, v in good.items()
                                                             if k != "modelDescription.xml"}),
                                "no modelDescription.xml"),
        "malformed XML": (_zip(tmp_path / "malformed.fmu", {**good, "modelDescription.xml":
                                                            md[:len(md) // 2]}), "not well-formed XML"),
        "non-integer valueReference": (_zip(tmp_path / "vr.fmu", {**good, "modelDescription.xml":
                                                                  md[:first_vr] + "x" + md[first_vr:]}),
                                       "valueReference"),
        "1 GiB modelDescription": (_declare_size(_zip(tmp_path / "bigmd.fmu", good),
                                                 "modelDescription.xml", 1 << 30),
                                   "modelDescription.xml is 1024 MiB, more than the limit"),
        "2.3 GiB zip bomb": (_declare_size(_zip(tmp_path / "bomb.fmu", {
            **good, "resources/zeros.bin": b"\0" * 1000}), "resources/zeros.bin", 2_470_000_000),
            "more than the limit of 2048 MiB"),
        "a folder": (tmp_path, "is a folder"),
    }
    (tmp_path / "text.fmu").write_text("hello")
    return out


def test_bad_fmu_files(tmp_path, fmu_cache, base_fmus, no_build):
    """``undex check`` and ``undex run`` with the FMU as the fluid: exit 2 naming the file."""
    for kind, (path, expected) in bad_fmus(tmp_path, base_fmus).items():
        rc, err = run_main(["check", path, "--role", "fluid"])
        assert rc == 2 and str(path) in err and expected.split(" (")[0] in err, (kind, err)
        if path.is_dir():
            continue
        data = _copy(BASE)
        data["fluid"] = {"fmu": str(path)}
        rc, err = run_case_file(write(tmp_path, data), tmp_path, fmu_cache)
        assert rc == 2 and str(path) in err and expected.split(" (")[0] in err, (kind, err)
        assert err.startswith("error: ") and "Traceback" not in err, err


def test_loader_refuses_bad_archives_before_unpacking(tmp_path, base_fmus):
    """The loader (read_model_info, unpacked) raises UnitInputError for every bad archive, and an
    archive larger unpacked than $UNDEX_MAX_FMU_BYTES leaves nothing in the cache."""
    from orchestrator.errors import UnitInputError
    from orchestrator.fmu.cache import cache_dir, unpacked
    from orchestrator.fmu.description import read_model_info

    for kind, (path, expected) in bad_fmus(tmp_path, base_fmus).items():
        with pytest.raises(UnitInputError, match="limit|not|no |valueReference|folder"):
            read_model_info(path)
            unpacked(path)
    cache_dir("unpacked").mkdir(parents=True, exist_ok=True)
    before = set(cache_dir("unpacked").iterdir())
    with pytest.raises(UnitInputError, match="limit"):
        unpacked(tmp_path / "bomb.fmu")
    assert set(cache_dir("unpacked").iterdir()) == before


def test_fmu_size_limit_is_configurable(tmp_path, base_fmus, monkeypatch):
    """$UNDEX_MAX_FMU_BYTES: our 2 x 2 plate FMU unpacks below 2 MiB, so a 1 MiB limit refuses it
    and a malformed value is named."""
    from orchestrator.errors import UnitInputError
    from orchestrator.fmu.description import read_model_info

    fmu = _fluid_fmu(base_fmus)
    read_model_info(fmu)
    monkeypatch.setenv("UNDEX_MAX_FMU_BYTES", "1K")
    with pytest.raises(UnitInputError, match="limit of 0 MiB"):
        read_model_info(fmu)
    monkeypatch.setenv("UNDEX_MAX_FMU_BYTES", "lots")
    rc, err = run_main(["check", fmu, "--role", "fluid"])
    assert rc == 2 and "$UNDEX_MAX_FMU_BYTES" in err and "'lots'" in err, err


def test_unpack_cache_is_bounded_in_bytes(tmp_path, monkeypatch):
    """prune_unpacked keeps the folder just used and removes the oldest others until the total is
    within $UNDEX_MAX_UNPACKED_BYTES (here 3 folders of 400 kB under a 1 MiB cap: two stay)."""
    from orchestrator.fmu.cache import prune_unpacked

    root = tmp_path / "unpacked"
    folders = []
    for k in range(4):
        d = root / f"f{k}"
        d.mkdir(parents=True)
        (d / "blob").write_bytes(b"\0" * 400_000)
        os.utime(d, (1000.0 + k, 1000.0 + k))       # f3 newest
        folders.append(d)
    monkeypatch.setenv("UNDEX_MAX_UNPACKED_BYTES", "1M")
    prune_unpacked(root, keep=folders[0])              # the oldest was just used
    assert sorted(p.name for p in root.iterdir()) == ["f0", "f3"]
    monkeypatch.setenv("UNDEX_MAX_UNPACKED_BYTES", "10M")
    prune_unpacked(root, keep=folders[3])
    assert sorted(p.name for p in root.iterdir()) == ["f0", "f3"]


# --- parameters refused by a unit at initialization -----------------------------------------------

def shell_case(tmp_path, parameters: dict, config: dict | None = None) -> Path:
    """BASE with an SPH shell on a 4 x 4 plate (one FMU build per config for the session)."""
    data = _copy(BASE)
    data["structure"] = {"unit": "sph_shell", "mesh": {**BASE["structure"]["mesh"], "nx": 4, "ny": 4},
                         "parameters": parameters, **({"config": config} if config else {})}
    data["coupling"]["dt"], data["time"]["end"] = 1.0e-7, 1.0e-6
    data["probes"] = []
    return write(tmp_path, data, "shell.toml")


@pytest.mark.parametrize("params,expected", [
    ({"nu": 0.5}, "[structure.parameters] nu: expected a finite number in [0, 0.5), got 0.5"),
    ({"nu": 0.7}, "[structure.parameters] nu: expected a finite number in [0, 0.5), got 0.7"),
    ({"density": -7850.0}, "[structure.parameters] density: expected a finite number > 0, got -7850.0"),
    ({"n_layers": 0}, "[structure.parameters] n_layers: expected a finite number >= 1, got 0"),
    ({"stress_points": "corners"},
     "[structure.parameters] stress_points: expected one of 'two_per_cell', 'cell_centre', got 'corners'"),
], ids=["nu 0.5", "nu 0.7", "negative density", "no layers", "unknown stress-point layout"])
def test_unit_declared_range_refuses_parameter(tmp_path, fmu_cache, params, expected):
    """A value outside the range or choices the SPH shell declares (slave.params.Param, read from its
    model description) is refused before anything runs, by `undex run` and `undex build`: exit 2
    naming the case file, the table and the parameter."""
    case = shell_case(tmp_path, params)
    for args in (["build", case, "--cache", fmu_cache], None):
        rc, err = run_main(args) if args else run_case_file(case, tmp_path, fmu_cache)
        assert rc == 2, err
        assert f"{case}: {expected}" in err and err.count("\n") == 1, err


@pytest.mark.parametrize("params,expected", [
    ({"nu": 0.5}, "nu: expected a finite number in [0, 0.5), got 0.5"),
    ({"sigma_y": -1.0}, "sigma_y: expected a finite number >= 0, got -1.0"),
], ids=["nu 0.5", "negative yield stress"])
def test_unit_checks_its_range_when_it_builds_its_solver(tmp_path, fmu_cache, params, expected):
    """The unit itself refuses a value out of its declared range at exitInitializationMode (a
    host that sets it directly, past the case checks), with its own reason."""
    from orchestrator.fmu.unit import Unit
    from orchestrator.errors import UnitInputError
    from orchestrator.run.units import build_case
    from orchestrator.run.case import load_case

    paths = build_case(load_case(shell_case(tmp_path, {})), fmu_cache)
    u = Unit(paths["structure"], "structure")
    try:
        u.instantiate(params)
        with pytest.raises(UnitInputError, match="exitInitializationMode") as info:
            u.initialize()
        assert expected in str(info.value), info.value
    finally:
        u.close()


@pytest.mark.slow
def test_zero_yield_stress_runs_elastic(tmp_path, fmu_cache):
    """sigma_y = 0 is the shell's documented "elastic" (the case layer used to refuse it as
    "expected a finite number > 0"): the case builds and runs, the plate (swept by an oblique
    front, so it bends) is strained and no plastic work appears. A yield stress of 0 passed on to
    the material would be refused ("expected an initial yield stress > 0 Pa"), and a finite one
    yields under this load (0.1 MPa does within these 10 steps), so the test fails if sigma_y = 0
    is not elastic."""
    import h5py

    data = tomllib.loads(shell_case(tmp_path, {"sigma_y": 0.0}).read_text())
    data["fluid"]["parameters"]["direction"] = [0.6, 0.8, 0.0]
    data["coupling"]["dt"], data["time"]["end"] = 1.0e-5, 1.0e-4    # rho c dt / m = 0.19
    rc, err = run_main(["run", write(tmp_path, data, "elastic.toml"), "--cache", fmu_cache,
                        "--out", tmp_path / "out", "--no-plots", "--no-progress"])
    assert rc == 0, err
    with h5py.File(tmp_path / "out" / "results.h5", "r") as h:
        assert h["energy/E_int"][-1] > 0                  # the plate was strained
        assert np.all(h["energy/E_plastic"][:] == 0.0), h["energy/E_plastic"][:]


@pytest.mark.slow
def test_unit_refuses_config_at_initialization(tmp_path, fmu_cache):
    """The SPH shell refuses an unknown support kind at exitInitializationMode: exit 2 and its
    own message."""
    config = {"supports": [{"kind": "glued", "axis": "x", "value": 0.0}]}
    rc, err = run_case_file(shell_case(tmp_path, {"nu": 0.3}, config), tmp_path, fmu_cache)
    assert rc == 2, err
    assert "structure FMU sph_shell-" in err and "exitInitializationMode" in err, err
    assert ("Support.kind: expected one of ('clamped', 'simply_supported', 'symmetry', 'fixed'), "
            "got 'glued'") in err, err


def test_integer_parameter_takes_an_integer(tmp_path, fmu_cache):
    rc, err = run_case_file(shell_case(tmp_path, {"n_layers": 2.5}), tmp_path, fmu_cache)
    assert rc == 2 and "[structure.parameters]: n_layers: expected an integer" in err, err


@pytest.mark.parametrize("param,value", [("fixed", 1.5), ("rotational", -1.0), ("fixed", "yes")])
def test_boolean_parameters_take_true_or_false(tmp_path, fmu_cache, base_fmus, param, value):
    """A switch (rigid_body fixed/rotational, daa_fluid afterflow/free_surface/cavitation/
    operator_cache) is an FMI Boolean: true or false (0 or 1 still read), anything else refused
    naming the file, table and parameter."""
    data = _copy(BASE)
    data["structure"]["parameters"][param] = value
    case = write(tmp_path, data)
    rc, err = run_case_file(case, tmp_path, fmu_cache)
    assert rc == 2, err
    assert f"{case}: [structure.parameters]: {param}: expected " in err, err
    assert ("true or false" if value != "yes" else "Boolean value") in err, err


def test_third_party_refusal_without_message(tmp_path, fmu_cache):
    """A third-party structure (tests/thirdparty) raising at initialization without logging (a
    negative mass): exit 2 naming the FMU and the call."""
    from fmus.geometry.generators import plate
    from thirdparty.build import build_tp

    m = plate(1.0, 1.0, 2, 2, normal=(-1.0, 0.0, 0.0))
    fmu = build_tp("structure", m.points, m.node_normals(), m.node_areas(), tmp_path, "neg")
    data = _copy(BASE)
    data["structure"] = {"fmu": str(fmu), "parameters": {"mass_per_area": -5.0}}
    data["fluid"]["mesh"] = BASE["structure"]["mesh"]
    data["probes"] = []
    rc, err = run_case_file(write(tmp_path, data), tmp_path, fmu_cache)
    assert rc == 2, err
    assert f"structure FMU {fmu.name}" in err and "exitInitializationMode failed" in err, err


# --- fuzzing: case files ----------------------------------------------------------------------

#: (table path, key) pairs the fuzzer edits: every key BASE has, keys the case format knows but
#: BASE leaves at their defaults, and unknown ones
FIELDS = [
    (("case",), "name"), (("case",), "description"), (("case",), "colour"),
    (("structure",), "unit"), (("structure",), "fmu"), (("structure",), "mesh"),
    (("structure", "mesh"), "lx"), (("structure", "mesh"), "nx"), (("structure", "mesh"), "normal"),
    (("structure", "mesh"), "generator"), (("structure", "parameters"), "surface_density"),
    (("structure", "parameters"), "mass"), (("structure", "parameters"), "fixed"),
    (("structure", "parameters"), "spin"), (("structure",), "config"),
    (("fluid",), "unit"), (("fluid",), "mesh"), (("fluid", "parameters"), "rho"),
    (("fluid", "parameters"), "c"), (("fluid", "parameters"), "P0"), (("fluid", "parameters"), "theta"),
    (("fluid", "parameters"), "t0"), (("fluid", "parameters"), "direction"),
    (("fluid", "parameters"), "standoff"),
    (("coupling",), "dt"), (("coupling",), "sequence"), (("coupling",), "loads"), (("coupling",), "support_radius"),
    (("coupling",), "normal_cos_min"), (("coupling",), "scheme"), (("coupling",), "implicit"),
    (("coupling",), "check_stability"), (("coupling",), "channels"), (("coupling",), "packed"),
    (("time",), "start"), (("time",), "end"), (("time",), "stop"),
    (("probes", 0), "name"), (("probes", 0), "unit"), (("probes", 0), "field"), (("probes", 0), "point"),
    (("probes", 0), "component"), (("probes", 0), "overlay"),
    (("output",), "dir"), (("output",), "every"), (("output",), "plots"), (("output",), "snapshots"),
    ((), "probes"), ((), "coupling"), ((), "time"), ((), "extra"),
]

class _Scale(float):
    """An edit that multiplies the current number (or each number of a list) by this factor, so
    that part of the fuzzed cases stay valid and reach the units."""


def _scaled(old, factor):
    if isinstance(old, bool) or not isinstance(old, (int, float, list)):
        return old
    if isinstance(old, list):
        return [_scaled(x, factor) for x in old]
    return type(old)(old * factor) if isinstance(old, float) else int(old * factor)


_floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from([0.0, -0.0, -1.0, 1e-300, 1e300, 5e-324, 0.5, 1.5, 2.0]))
_ints = st.one_of(st.integers(-3, 3), st.integers(-2**63, 2**63 - 1), st.sampled_from([2**31, -2**31 - 1]))
_strings = st.one_of(st.sampled_from(["", "x", "value", "normal", "implicit", "memory", "plate",
                                      "../..", "/dev/null", "daa_fluid", "sph_shell", "v", "p"]),
                     st.text(max_size=12))
_scalars = st.one_of(_floats, _ints, _strings, st.booleans(), st.datetimes(), st.dates(), st.times())
VALUES = st.one_of(
    st.sampled_from([0.5, 2.0, 3.0, 0.1, 10.0, -1.0, 0.0]).map(_Scale),
    _scalars,
    st.lists(st.one_of(_floats, _ints), max_size=5),
    st.lists(_scalars, max_size=3),
    st.dictionaries(st.sampled_from(["a", "kind", "generator", "file", "lx", "accelerator", "omega"]),
                    _scalars, max_size=3),
    st.just(_DELETE),
)


def _edit(data, where, key, value):
    d = data
    for k in where:
        if isinstance(d, dict) and k in d:
            d = d[k]
        elif isinstance(d, list) and isinstance(k, int) and k < len(d):
            d = d[k]
        else:
            return False
    if not isinstance(d, dict):
        return False
    if value is _DELETE:
        d.pop(key, None)
    elif isinstance(value, _Scale):
        if key in d:
            d[key] = _scaled(d[key], float(value))
    else:
        d[key] = value
    return True


CASE_COUNTS = Counter()


_FUZZ = dict(deadline=None, derandomize=True, database=None,
             suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
_EDITS = st.lists(st.tuples(st.sampled_from(FIELDS), VALUES), min_size=1, max_size=3)


@settings(max_examples=150, **_FUZZ)
@given(edits=_EDITS)
def test_fuzz_case_fields(tmp_path, fmu_cache, base_fmus, no_build, edits):
    _fuzz_case_fields(tmp_path, fmu_cache, edits)


@pytest.mark.slow
@settings(max_examples=500, **_FUZZ)
@given(edits=_EDITS)
def test_fuzz_case_fields_thoroughly(tmp_path, fmu_cache, base_fmus, no_build, edits):
    _fuzz_case_fields(tmp_path, fmu_cache, edits)


def _fuzz_case_fields(tmp_path, fmu_cache, edits):
    """One fuzzed case file: the command line exits 0, 1 or 2 (exit 2 with a one-line message
    naming the file or the FMU, no traceback), or accepts it without a build."""
    data = _copy(BASE)
    for (where, key), value in edits:
        _edit(data, where, key, value)
    try:
        text = tomli_w.dumps(data)
    except (TypeError, ValueError):
        return                                  # not representable in TOML (tomli-w refuses)
    case = tmp_path / "fuzz.toml"
    case.write_text(text)
    CASE_COUNTS["tried"] += 1
    # --force: every example writes into the same folder, under a name the fuzzing may change
    rc, err = run_case_file(case, tmp_path, fmu_cache, "--force")
    assert rc in (0, 1, 2, "accepted"), (rc, err)
    if rc == 2:
        assert err.startswith("error: ") and "Traceback" not in err, err
        assert str(case) in err or "FMU" in err, err
    CASE_COUNTS[rc] += 1
    CASE_COUNTS["held"] += 1


def test_fuzz_case_fields_counts():
    """Runs after the fuzz test (file order): every input tried kept the contract."""
    if not CASE_COUNTS:
        pytest.skip("test_fuzz_case_fields did not run")
    print(f"\ncase-file fuzzing: {CASE_COUNTS['tried']} inputs tried, {CASE_COUNTS['held']} kept the "
          f"contract (exit 2: {CASE_COUNTS[2]}, ran: exit 0 {CASE_COUNTS[0]}, exit 1 {CASE_COUNTS[1]}, accepted "
          f"without a build: {CASE_COUNTS['accepted']})")
    assert CASE_COUNTS["held"] == CASE_COUNTS["tried"] > 50
    assert CASE_COUNTS[2] > CASE_COUNTS["tried"] // 2


# --- fuzzing: FMU archives ------------------------------------------------------------------------

ARCHIVE_COUNTS = Counter()

_mutation = st.one_of(
    st.tuples(st.just("truncate_zip"), st.floats(0.0, 1.0)),
    st.tuples(st.just("flip_zip"), st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)),
                                            min_size=1, max_size=8)),
    st.tuples(st.just("truncate_md"), st.floats(0.0, 1.0)),
    st.tuples(st.just("cut_md"), st.tuples(st.floats(0.0, 1.0), st.integers(1, 400))),
    st.tuples(st.just("insert_md"), st.tuples(st.floats(0.0, 1.0),
                                              st.sampled_from(["<", ">", "\"", "&", "]]>", "<x>",
                                                               "\x00", "é", "-1", "1e99", ""]))),
    st.tuples(st.just("attribute"), st.tuples(
        st.sampled_from(["valueReference", "causality", "variability", "start", "name",
                         "fmiVersion", "modelIdentifier", "canGetAndSetFMUstate"]),
        st.integers(0, 50), st.sampled_from(["", "x", "-1", "4294967296", "1.5", "0", "99999999",
                                             "input", "output", "constant", "p[1]", "n_elements"]))),
    st.tuples(st.just("drop_member"), st.integers(0, 50)),
)


def _mutate(members: dict, mutation) -> bytes | dict:
    kind, arg = mutation
    md = members["modelDescription.xml"].decode()
    if kind in ("truncate_md", "cut_md", "insert_md", "attribute"):
        if kind == "truncate_md":
            md = md[:int(arg * len(md))]
        elif kind == "cut_md":
            at = int(arg[0] * len(md))
            md = md[:at] + md[at + arg[1]:]
        elif kind == "insert_md":
            at = int(arg[0] * len(md))
            md = md[:at] + arg[1] + md[at:]
        else:
            name, nth, value = arg
            marks = [i for i in range(len(md)) if md.startswith(f' {name}="', i)]
            if marks:
                i = marks[nth % len(marks)] + len(name) + 3
                j = md.index('"', i)
                md = md[:i] + value + md[j:]
        return {**members, "modelDescription.xml": md.encode("utf-8", "surrogatepass")}
    if kind == "drop_member":
        names = sorted(members)
        return {k: v for k, v in members.items() if k != names[arg % len(names)]}
    return kind


_ROLE = st.sampled_from(["fluid", "structure"])


@settings(max_examples=80, **_FUZZ)
@given(mutation=_mutation, role=_ROLE)
def test_fuzz_fmu_archives(tmp_path, base_fmus, mutation, role):
    _fuzz_fmu_archive(tmp_path, base_fmus, mutation, role)


@pytest.mark.slow
@settings(max_examples=200, **_FUZZ)
@given(mutation=_mutation, role=_ROLE)
def test_fuzz_fmu_archives_thoroughly(tmp_path, base_fmus, mutation, role):
    _fuzz_fmu_archive(tmp_path, base_fmus, mutation, role)


def _fuzz_fmu_archive(tmp_path, base_fmus, mutation, role):
    """``undex check`` and the loader on mutated archives of our plane-wave FMU: check exits 0 or
    2 and never raises; read_model_info / Unit / unpacked raise nothing but UnitInputError."""
    from orchestrator.fmu.unit import Unit
    from orchestrator.errors import UnitInputError
    from orchestrator.fmu.cache import unpacked

    src = _fluid_fmu(base_fmus)
    path = tmp_path / "mutant.fmu"
    out = _mutate(_members(src), mutation)
    if isinstance(out, dict):
        _zip(path, out)
    else:
        raw = bytearray(src.read_bytes())
        if out == "truncate_zip":
            raw = raw[:int(mutation[1] * len(raw))]
        else:
            for where, byte in mutation[1]:
                raw[min(int(where * len(raw)), len(raw) - 1)] = byte
        path.write_bytes(bytes(raw))
    ARCHIVE_COUNTS["tried"] += 1
    rc, err = run_main(["check", path, "--role", role])
    assert rc in (0, 2), (rc, err)
    if rc == 2:
        assert str(path) in err and "Traceback" not in err, err
    try:
        Unit(path, role)
        unpacked(path)
    except UnitInputError as exc:
        assert str(path) in str(exc) or path.name in str(exc), exc
    ARCHIVE_COUNTS["held"] += 1
    ARCHIVE_COUNTS[rc] += 1


def test_fuzz_fmu_archives_counts():
    if not ARCHIVE_COUNTS:
        pytest.skip("test_fuzz_fmu_archives did not run")
    print(f"\nFMU-archive fuzzing: {ARCHIVE_COUNTS['tried']} archives tried, {ARCHIVE_COUNTS['held']} "
          f"kept the contract (check exit 2: {ARCHIVE_COUNTS[2]}, exit 0: {ARCHIVE_COUNTS[0]})")
    assert ARCHIVE_COUNTS["held"] == ARCHIVE_COUNTS["tried"] > 50


# --- the real command line ------------------------------------------------------------------------

@pytest.mark.slow
def test_command_line_prints_no_traceback(tmp_path, fmu_cache, base_fmus):
    """A few of the classes above through ``python -m orchestrator``: exit 2, one line, no traceback."""
    data = _copy(BASE)
    data["time"]["start"] = float("nan")
    nan_case = write(tmp_path, data, "nan.toml")
    (tmp_path / "text.fmu").write_text("hello")
    afile = tmp_path / "afile"
    afile.write_text("x")
    for args in (["run", nan_case], ["check", tmp_path / "text.fmu", "--role", "fluid"],
                 ["check", tmp_path, "--role", "structure"],
                 ["run", write(tmp_path, BASE), "--out", afile / "o"]):
        out = subprocess.run([sys.executable, "-m", "orchestrator", *map(str, args)], cwd=tmp_path,
                             capture_output=True, text=True, timeout=120,
                             env={**os.environ, "PYTHONPATH": str(REPO)})
        assert out.returncode == 2, out.stderr
        assert "Traceback" not in out.stderr and out.stderr.startswith("error: "), out.stderr
        assert out.stderr.count("\n") == 1, out.stderr
