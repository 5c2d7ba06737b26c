"""The FMU contract: our FMUs fulfil it, broken ones are rejected by name, FMUs stay independent."""
from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from fmus.build import build_fmu
from fmus.geometry.generators import plate
from interface import contract
from interface.check import check_fmu
from orchestrator.fmu.unit import Unit

from rollback import assert_rollback_bit_identical  # noqa: E402


@pytest.fixture(scope="module")
def ours(fmu_cache):
    mesh = plate(1.0, 1.0, 3, 2, normal=(-1.0, 0.0, 0.0))
    return {"structure": build_fmu("rigid_body", mesh, fmu_cache),
            "fluid": build_fmu("plane_wave", mesh, fmu_cache)}


def test_our_fmus_pass_fmpy_validate(ours):
    for path in ours.values():
        assert validate_fmu(str(path)) == []
    out = subprocess.run([sys.executable, "-m", "fmpy", "validate", str(ours["fluid"])],
                         capture_output=True, text=True)
    assert "No problems found" in out.stdout, out.stdout + out.stderr


def test_build_is_reused_when_inputs_unchanged(ours, fmu_cache):
    mesh = plate(1.0, 1.0, 3, 2, normal=(-1.0, 0.0, 0.0))
    before = ours["structure"].stat().st_mtime_ns
    assert build_fmu("rigid_body", mesh, fmu_cache) == ours["structure"]
    assert ours["structure"].stat().st_mtime_ns == before
    other = build_fmu("rigid_body", plate(1.0, 1.0, 3, 3, normal=(-1.0, 0.0, 0.0)), fmu_cache)
    assert other != ours["structure"]


def test_check_accepts_ours(ours):
    for role, path in ours.items():
        rep = check_fmu(path, role)
        assert rep.ok, rep.text()
        assert rep.can_save_state
    out = subprocess.run([sys.executable, "-m", "orchestrator", "check", str(ours["structure"]),
                          "--role", "structure"], capture_output=True, text=True)
    assert out.returncode == 0 and "fulfils the structure role" in out.stdout
    wrong = subprocess.run([sys.executable, "-m", "orchestrator", "check", str(ours["structure"]),
                            "--role", "fluid"], capture_output=True, text=True)
    assert wrong.returncode == 2 and "n_elements" in wrong.stdout


def _mutated(src, dst, edit):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
    return dst


def _sv(xml, name):
    """The <ScalarVariable ...>...</ScalarVariable> block of variable ``name``."""
    m = re.search(r'<ScalarVariable name="%s".*?</ScalarVariable>' % re.escape(name), xml, re.S)
    assert m, name
    return m


CASES = {
    "missing": (lambda x: x.replace(_sv(x, "v[3,2]").group(0), ""), "'v[3,2]'"),
    "misnamed": (lambda x: x.replace('name="u[', 'name="disp['), "missing variable 'u[1,1]'"),
    "mistyped": (lambda x: x.replace(_sv(x, "area[2]").group(0),
                                     _sv(x, "area[2]").group(0).replace("<Real", "<Integer")
                                     .replace('unit="m2"', "")), "'area[2]' has type Integer"),
    "wrong causality": (lambda x: x.replace(_sv(x, "p[1]").group(0),
                                            _sv(x, "p[1]").group(0).replace('causality="input"',
                                                                            'causality="output"')),
                        "'p[1]' has causality 'output'"),
    "wrong unit": (lambda x: x.replace(_sv(x, "x0[1,1]").group(0),
                                       _sv(x, "x0[1,1]").group(0).replace('unit="m"', 'unit="mm"')),
                   "'x0[1,1]' has unit 'mm'"),
    "too many items": (lambda x: re.sub(r'(name="n_points".*?start=")(\d+)"',
                                        lambda m: m.group(1) + str(int(m.group(2)) - 1) + '"', x,
                                        flags=re.S), "more items than"),
    "no count": (lambda x: x.replace('name="n_points"', 'name="npts"'), "'n_points'"),
    "packed as output": (lambda x: x.replace(_sv(x, "packed.f").group(0),
                                             _sv(x, "packed.f").group(0).replace('causality="input"',
                                                                                 'causality="output"')),
                         "'packed.f' must be a String with causality 'input'"),
    "packed constant field": (lambda x: x.replace('name="packed.u"', 'name="packed.x0"'),
                              "'packed.x0' must be a String with causality 'calculatedParameter' "
                              "and variability 'fixed' (found String, 'output', 'discrete')"),
    "packed scalar field": (lambda x: x.replace('name="packed.u"', 'name="packed.E_kin"'),
                            "field 'E_kin' cannot have a packed channel (only per-item fields)"),
    "memory as real": (lambda x: x.replace(_sv(x, "memory.u.size").group(0),
                                           _sv(x, "memory.u.size").group(0).replace("<Integer", "<Real")),
                       "'memory.u.size' must be an Integer with causality 'output'"),
    "memory incomplete": (lambda x: x.replace(_sv(x, "memory.f.base.hi").group(0), ""),
                          "memory channel of field 'f' is incomplete: no 'memory.f.base.hi'"),
    "memory unknown part": (lambda x: x.replace('name="memory.v.size"', 'name="memory.v.length"'),
                            "'memory.v.length' is not a memory channel variable"),
}


def _assert_refused(src, tmp_path, kind, edit, expected, *, cli=True):
    """The structure FMU ``src`` edited by ``edit`` is refused by the checker with ``expected`` in
    an error, and (``cli``) by ``undex check`` with exit 2 and no traceback."""
    bad = _mutated(src, tmp_path / f"bad_{kind.replace(' ', '_')}.fmu", edit)
    rep = check_fmu(bad, "structure")
    assert not rep.ok
    assert any(expected in e for e in rep.errors), rep.text()
    if not cli:
        return
    out = subprocess.run([sys.executable, "-m", "orchestrator", "check", str(bad), "--role",
                          "structure"], capture_output=True, text=True)
    assert out.returncode == 2 and expected in out.stdout and "Traceback" not in out.stderr


@pytest.mark.parametrize("kind", sorted(CASES))
def test_check_rejects_broken_fmus(ours, tmp_path, kind):
    # the command line once (a subprocess: ~2 s; ``undex check`` prints the same report for all)
    _assert_refused(ours["structure"], tmp_path, kind, *CASES[kind], cli=kind == "missing")


def test_check_warns_of_a_look_ahead_half(fmu_cache, tmp_path):
    """p_instant without p_instant_next (contract 1.6: both or neither) is reported, not refused,
    and the master then uses neither."""
    def drop(x):
        return re.sub(r'<ScalarVariable name="(?:packed\.|memory\.)?p_instant_next[^"]*".*?</ScalarVariable>',
                      "", x, flags=re.S)
    from fmus.geometry.generators import sphere
    daa = build_fmu("daa_fluid", sphere(1.0, 96), fmu_cache)
    rep = check_fmu(daa, "fluid")
    assert rep.ok and not any("p_instant" in w for w in rep.warnings), rep.text()
    half = check_fmu(_mutated(daa, tmp_path / "half.fmu", drop), "fluid")
    assert half.ok, half.text()
    assert any("'p_instant[1]' without 'p_instant_next[1]'" in w for w in half.warnings), half.text()


def test_two_fmus_in_one_process_run_their_own_code(fmu_cache):
    a = Unit(build_fmu("rigid_body", plate(1.0, 1.0, 2, 2, normal=(-1, 0, 0)), fmu_cache),
             "structure", name="a")
    b = Unit(build_fmu("rigid_body", plate(2.0, 2.0, 4, 4, normal=(-1, 0, 0)), fmu_cache),
             "structure", name="b")
    try:
        a.instantiate({"surface_density": 10.0})
        b.instantiate({"surface_density": 10.0})
        a.initialize()
        b.initialize()
        assert a.n == 9 and b.n == 25
        assert np.isclose(a.get("area").sum(), 1.0) and np.isclose(b.get("area").sum(), 4.0)
        ida, idb = a.md.modelIdentifier, b.md.modelIdentifier
        assert ida != idb
        # each FMU's solver package is its own module, loaded from its own resources folder
        ma, mb = sys.modules[ida + "_pkg.rigid_body.body"], sys.modules[idb + "_pkg.rigid_body.body"]
        assert ma is not mb and ma.__file__ != mb.__file__
        a.set("p", np.full(a.n, 1.0e5))
        b.set("p", np.full(b.n, 1.0e5))
        a.do_step(0.0, 1e-4)
        b.do_step(0.0, 1e-4)
        # same pressure and surface density: same acceleration, both computed by their own code
        np.testing.assert_allclose(a.get("v")[:, 0], 0.5 * 1e-4 * 1e5 / 10.0)
        np.testing.assert_allclose(b.get("v")[:, 0], 0.5 * 1e-4 * 1e5 / 10.0)
    finally:
        a.close()
        b.close()


@pytest.mark.parametrize("role", ["structure", "fluid"])
def test_state_restore_is_bit_identical(ours, role):
    u = Unit(ours[role], role)
    try:
        params = {"surface_density": 20.0, "rotational": True} if role == "structure" else {"theta": 1e-4}
        u.instantiate(params)
        u.initialize()
        name_in, name_out = ("p", "v") if role == "structure" else ("v", "p")
        assert_rollback_bit_identical(u, name_in, name_out, seed=1)
    finally:
        u.close()


def test_fluid_may_take_vectors_or_normal_components(ours, tmp_path):
    """Contract 1.1: a fluid needs u or un and v or vn; ours has both, and the master gets the same
    result sending the normal components (a third of the values) as sending the vectors."""
    def drop(prefix):   # the field's Real variables and its packed and memory channels
        return lambda x: re.sub(r'<ScalarVariable name="(%s\[[^"]*|packed\.%s|memory\.%s\.[^"]*)"'
                                r'.*?</ScalarVariable>' % (prefix, prefix, prefix), "", x, flags=re.S)
    only_normal = _mutated(ours["fluid"], tmp_path / "only_normal.fmu", lambda x: drop("v")(drop("u")(x)))
    only_vector = _mutated(ours["fluid"], tmp_path / "only_vector.fmu", lambda x: drop("vn")(drop("un")(x)))
    neither = _mutated(only_normal, tmp_path / "neither.fmu", drop("un"))
    assert check_fmu(only_normal, "fluid").ok and check_fmu(only_vector, "fluid").ok
    rep = check_fmu(neither, "fluid")
    assert not rep.ok and any("'u[1,1]' or 'un[1]'" in e for e in rep.errors), rep.text()

    from orchestrator.run.master import Master
    runs = {}
    for mode in ("normal", "vector"):
        m = Master(Unit(ours["structure"], "structure", name="s"), Unit(ours["fluid"], "fluid", name="f"),
                   fluid_motion=mode)
        m.setup({"surface_density": 20.0}, {"P0": 1e6, "theta": 1e-4}, 0.0)
        assert m.normal_inputs == (mode == "normal")
        ps = []
        for _ in range(50):
            m.step(2e-6)
            ps.append(m.p_f.copy())
        runs[mode] = np.array(ps)
        m.close()
    # a fluid with the normal displacement but the velocity vector (allowed: one of each pair)
    mixed = _mutated(ours["fluid"], tmp_path / "mixed.fmu", lambda x: drop("vn")(drop("u")(x)))
    assert check_fmu(mixed, "fluid").ok
    m = Master(Unit(ours["structure"], "structure", name="s"), Unit(mixed, "fluid", name="f"))
    m.setup({"surface_density": 20.0}, {"P0": 1e6, "theta": 1e-4}, 0.0)
    assert m.motion_map.send_normal == {"u": True, "v": False}
    ps = []
    for _ in range(50):
        m.step(2e-6)
        ps.append(m.p_f.copy())
    runs["mixed"] = np.array(ps)
    m.close()
    assert np.abs(runs["normal"]).max() > 1e5                       # loaded: not a vacuous comparison
    np.testing.assert_allclose(runs["mixed"], runs["vector"], rtol=0, atol=1e-12 * np.abs(runs["vector"]).max())
    np.testing.assert_allclose(runs["normal"], runs["vector"], rtol=0, atol=1e-12 * np.abs(runs["vector"]).max())


@pytest.mark.parametrize("channel", ["packed", "memory"])
@pytest.mark.parametrize("role", ["structure", "fluid"])
def test_fast_channels_carry_the_real_variables(ours, role, channel):
    """Contract 1.2 / 1.3: a packed or memory channel sets/reads exactly the field's Real variables
    (checked through fmpy's own per-variable getReal/setReal, a path independent of ours), bit for
    bit; the FMU keeps its own copy of an input, so changing the host's buffer afterwards changes
    nothing."""
    rng = np.random.default_rng(3)
    u = Unit(ours[role], role, name=role, channels=channel)
    u.instantiate({"surface_density": 20.0} if role == "structure" else {"P0": 1e6})
    try:
        inp, out = ("f", "u") if role == "structure" else ("un", "p")
        assert u.channel(inp) == u.channel(out) == channel
        names = [f"{inp}[{i},{k}]" for i in range(1, u.n + 1) for k in (1, 2, 3)] if inp == "f" else \
            [f"{inp}[{i}]" for i in range(1, u.n + 1)]
        vrs = [u.vars[nm].valueReference for nm in names]
        x = rng.standard_normal(len(vrs)) * 10.0 ** rng.integers(-300, 300, len(vrs))
        u.set(inp, x.reshape(u.fields[inp].shape))
        u.fields[inp][...] = -1.0
        assert np.array_equal(u.slave.getReal(vrs), x)
        y = rng.standard_normal(len(vrs))
        u.slave.setReal(vrs, list(y))
        assert np.array_equal(u.get(inp).reshape(-1), y)      # an input reads back
        u.initialize()
        u.do_step(0.0, 1e-5)
        outs = [u.vars[nm].valueReference for nm in u.vars if re.fullmatch(rf"{out}\[[\d,]+\]", nm)]
        assert np.array_equal(u.get(out).reshape(-1), u.slave.getReal(outs))
        assert np.abs(u.get(out)).max() > 0                   # a live output, not zeros
    finally:
        u.close()


@pytest.mark.parametrize("when", ["initialization", "step"])
@pytest.mark.parametrize("bad", ["size", "address"])
def test_memory_channel_rejects_a_wrong_size_or_no_address(ours, bad, when):
    """A size that is not 8 bytes per value, or a size with no address, is reported at once through
    the logger naming the variable, leaves the field unchanged, and fails the next
    exitInitializationMode or doStep with the same message (an exception in a pythonfmu setter
    would be fmi2Fatal; in exitInitializationMode pythonfmu can only report fmi2Fatal)."""
    from orchestrator.errors import UnitError
    u = Unit(ours["structure"], "structure", name="s")
    u.instantiate({"surface_density": 20.0})
    try:
        u.set("f", np.ones((u.n, 3)))
        if when == "step":
            u.initialize()
        vrs = [u.vars[nm].valueReference for nm in ("memory.f.base.lo", "memory.f.base.hi", "memory.f.size")]
        buf = np.full(3 * u.n + 1, 7.0)
        values = ([*contract.split_address(buf.ctypes.data), buf.nbytes] if bad == "size"
                  else [0, 0, 24 * u.n])
        message = (f"memory.f.size: expected {24 * u.n} bytes ({3 * u.n} float64 values), got "
                   f"{24 * u.n + 8}" if bad == "size" else "memory.f.size: the buffer address is 0")
        u.slave.setInteger(vrs, values)
        assert any(message in m for m in u.messages if m.startswith("[ERROR]")), u.messages
        assert u.slave.getReal([u.vars["f[1,1]"].valueReference]) == [1.0]
        with pytest.raises(UnitError, match=re.escape(message)):
            u.initialize() if when == "initialization" else u.do_step(0.0, 1e-6)
    finally:
        u.close()


def test_address_split_round_trips():
    for a in (0, 1, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFF, 0x7F12_3456_789A_BCDE, 0xFFFF_FFFF_FFFF_FFF8):
        lo, hi = contract.split_address(a)
        assert -2 ** 31 <= lo < 2 ** 31 and -2 ** 31 <= hi < 2 ** 31
        assert contract.join_address(lo, hi) == a


def test_packed_channel_rejects_a_wrong_length():
    x = np.arange(4.0)
    assert np.array_equal(np.frombuffer(contract.unpack(contract.pack(x), 4)), x)
    with pytest.raises(ValueError, match="packed.f: expected 64 hexadecimal characters"):
        contract.unpack(contract.pack(x)[:-16], 4, "packed.f")
    with pytest.raises(ValueError, match="not hexadecimal"):
        contract.unpack("zz" * 32, 4, "packed.f")


def test_master_gives_the_same_result_by_every_channel(ours):
    """The master's exchange through memory channels, packed channels and Real variables gives
    identical histories (bit for bit)."""
    from orchestrator.run.master import Master
    runs = {}
    for channels in ("memory", "packed", "real"):
        m = Master(Unit(ours["structure"], "structure", name="s", channels=channels),
                   Unit(ours["fluid"], "fluid", name="f", channels=channels), loads="conservative")
        m.setup({"surface_density": 20.0}, {"P0": 1e6, "theta": 1e-4}, 0.0)
        assert m.structure.channel("f") == m.structure.channel("u") == m.fluid.channel("vn") == m.fluid.channel("p") == channels
        hist = []
        for _ in range(30):
            m.step(2e-6)
            hist.append(np.concatenate([m.p_f, m.u_s.ravel(), m.v_s.ravel()]))
        runs[channels] = np.array(hist)
        m.close()
    assert np.abs(runs["real"]).max() > 1e5
    assert np.array_equal(runs["memory"], runs["real"])
    assert np.array_equal(runs["packed"], runs["real"])


def test_contract_check_memo_never_hides_a_changed_fmu(ours, tmp_path):
    """run.check_units remembers a pass by the FMU's digest: the same file is not re-checked, an
    edited one is, and its violation is still reported."""
    from orchestrator.run.units import ContractError, check_units
    cache = tmp_path / "cache"
    check_units({"fluid": ours["fluid"]}, cache=cache)
    assert len(list((cache / "checked").iterdir())) == 1
    check_units({"fluid": ours["fluid"]}, cache=cache)                     # remembered
    assert len(list((cache / "checked").iterdir())) == 1
    bad = _mutated(ours["fluid"], tmp_path / "bad.fmu", lambda x: x.replace(_sv(x, "p[2]").group(0), ""))
    with pytest.raises(ContractError, match=r"p\[2\]"):
        check_units({"fluid": bad}, cache=cache)
    assert len(list((cache / "checked").iterdir())) == 1


def test_case_channels_option(tmp_path):
    """[coupling] channels picks the fastest channel; the 1.2 spelling packed = false means "real"."""
    from orchestrator.run.case import load_case
    base = (Path(__file__).parents[2] / "orchestrator" / "cases" / "taylor_plate.toml").read_text()
    for extra, want in (("", "memory"), ('channels = "packed"', "packed"), ("packed = false", "real"),
                        ("packed = true", "memory")):
        path = tmp_path / "c.toml"
        path.write_text(base.replace("[coupling]", "[coupling]\n" + extra, 1))
        assert load_case(path).coupling.channels == want


# --- contract 1.5: array-only fields ---------------------------------------------------------------
@pytest.fixture(scope="module")
def array_only(fmu_cache):
    """The ``ours`` pair built array-only (config.array_only = true): no Real per mesh value."""
    mesh = plate(1.0, 1.0, 3, 2, normal=(-1.0, 0.0, 0.0))
    return {"structure": build_fmu("rigid_body", mesh, fmu_cache, config={"array_only": True}),
            "fluid": build_fmu("plane_wave", mesh, fmu_cache, config={"array_only": True})}


def test_array_only_fmus_conform_and_declare_no_mesh_reals(array_only):
    """An array-only build passes the checker (which names its array-only fields) and fmpy's
    validation, and declares no Real variable of a per-item field: the geometry (x0, n0, area /
    xc, nc, area) and m_area only as fixed calculated-parameter channels."""
    want = {"structure": ["x0", "n0", "area", "u", "v", "p", "f", "m_area"],
            "fluid": ["xc", "nc", "area", "u", "v", "un", "vn", "p", "p_inc", "p_sca"]}
    for role, path in array_only.items():
        rep = check_fmu(path, role)
        assert rep.ok, rep.text()
        assert rep.array_only == want[role]
        assert any("array-only fields (contract 1.5)" in w for w in rep.warnings)
        assert validate_fmu(str(path)) == []
        xml = zipfile.ZipFile(path).read("modelDescription.xml").decode()
        assert not re.search(r'name="(x0|xc|u|p|area)\[', xml)
        geo = _sv(xml, "packed.area").group(0)
        assert 'causality="calculatedParameter"' in geo and 'variability="fixed"' in geo


def test_array_only_geometry_reads_with_plain_fmi_calls(array_only, tmp_path):
    """Another host needs nothing of ours: fmpy's own FMU2Slave reads the array-only geometry in
    initialization mode with one fmi2GetString (contract.unpack: float64 as hex text), and it is
    the mesh baked into the FMU."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    path = array_only["structure"]
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    n = int(next(v.start for v in md.modelVariables if v.name == "n_points"))
    with np.load(zipfile.ZipFile(path).open("resources/mesh.npz")) as mesh:
        points = mesh["points"]
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), unzipdir=str(tmp_path / "u")),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plain")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        text = fmu.getString([vr["packed.x0"]])[0]
        x0 = np.frombuffer(contract.unpack(text, 3 * n, "packed.x0")).reshape(n, 3)
        assert n == len(points) and np.array_equal(x0, points)
    finally:     # as Unit.close: pythonfmu's interpreter state released before the unloading
        from orchestrator.fmu.pythonfmu import release_pythonfmu_state
        fmu.terminate()
        fmu.fmi2FreeInstance(fmu.component)
        release_pythonfmu_state(fmu)
        fmu.freeLibrary()


def test_array_only_pair_gives_bit_identical_results(ours, array_only):
    """The master couples an array-only pair exactly as the per-item one: the same geometry and
    the same histories bit for bit, by every [coupling] channels setting (an array-only field has
    no Real variables: under channels = "real" it goes by its packed channel)."""
    from orchestrator.run.master import Master
    runs = {}
    for kind, pair in (("per-item", ours), ("array-only", array_only)):
        for channels in ("memory", "real"):
            m = Master(Unit(pair["structure"], "structure", name="s", channels=channels),
                       Unit(pair["fluid"], "fluid", name="f", channels=channels), loads="conservative")
            m.setup({"surface_density": 20.0}, {"P0": 1e6, "theta": 1e-4}, 0.0)
            want = {"per-item": channels, "array-only": "packed" if channels == "real" else channels}[kind]
            assert m.structure.channel("x0") == ("real" if kind == "per-item" else want)
            assert m.structure.channel("f") == m.fluid.channel("p") == want
            hist = [np.concatenate([m.xs.ravel(), m.ns.ravel(), m.As, m.xf.ravel(), m.nf.ravel(), m.Af,
                                    m.structure.get("m_area")])]
            for _ in range(20):
                m.step(2e-6)
                hist.append(np.concatenate([m.p_f, m.u_s.ravel(), m.v_s.ravel()]))
            runs[kind, channels] = hist
            m.close()
    ref = runs["per-item", "real"]
    assert max(np.abs(h).max() for h in ref[1:]) > 1e5 and np.abs(ref[0]).max() > 0.1   # loaded (p, Pa), real geometry
    for key, hist in runs.items():
        assert all(np.array_equal(a, b) for a, b in zip(hist, ref)), key


def _drop(names):
    return lambda x: re.sub(r'<ScalarVariable name="(%s)".*?</ScalarVariable>'
                            % "|".join(map(re.escape, names)), "", x, flags=re.S)


ARRAY_CASES = {
    "no packed channel": (_drop(["packed.x0"]),
                          "field 'x0' has no Real variables, so it needs its packed channel 'packed.x0'"),
    "neither": (_drop(["packed.n0", "memory.n0.base.lo", "memory.n0.base.hi", "memory.n0.size"]),
                "missing variable 'n0[1,1]' (field 'n0', 36 variables expected) nor its packed "
                "channel 'packed.n0'"),
    "geometry as output": (lambda x: x.replace(_sv(x, "memory.area.size").group(0),
                                               _sv(x, "memory.area.size").group(0).replace(
                                                   'causality="calculatedParameter"', 'causality="output"')),
                           "'memory.area.size' must be an Integer with causality 'calculatedParameter' "
                           "and variability 'fixed'"),
    "mixed": (lambda x: x.replace(_sv(x, "packed.u").group(0), _sv(x, "packed.u").group(0) + "".join(
        _sv(x, "packed.u").group(0).replace('name="packed.u"', f'name="u[{i},{k}]"').replace(
            "<String", '<Real unit="m"').replace(re.search(r'valueReference="(\d+)"', _sv(x, "packed.u").group(0)).group(0),
                                      f'valueReference="{90000 + 3 * i + k}"')
        for i in range(1, 13) for k in (1, 2, 3))),
              "field 'v' has channels but no Real variables (missing variable 'v[1,1]'), while the FMU "
              "declares other per-item"),
    "count too large": (lambda x: re.sub(r'(name="n_points".*?start=")(\d+)"', r'\g<1>99999999"', x,
                                         flags=re.S),
                        "'n_points' is 99999999, expected 1 to 89478485 (8 bytes per value"),
}


@pytest.mark.parametrize("kind", sorted(ARRAY_CASES))
def test_check_rejects_broken_array_only_fmus(array_only, tmp_path, kind):
    # the command line once (a subprocess: ~1 s)
    _assert_refused(array_only["structure"], tmp_path, kind, *ARRAY_CASES[kind],
                    cli=kind == "no packed channel")


def test_array_only_build_option(fmu_cache):
    """config.array_only: "auto" builds array-only above fmus.build.ARRAY_ONLY_ABOVE items only;
    anything but true, false or "auto" is a BuildError naming the key."""
    from fmus.build import ARRAY_ONLY_ABOVE, UNITS, BuildError, resolve_array_only
    kind, mesh = UNITS["rigid_body"], plate(1.0, 1.0, 3, 2, normal=(-1.0, 0.0, 0.0))
    assert resolve_array_only(kind, mesh, "auto") is False and resolve_array_only(kind, mesh, True)
    big = plate(1.0, 1.0, 100, 100, normal=(-1.0, 0.0, 0.0))      # 10,201 points, 10,000 cells
    assert big.n_points > ARRAY_ONLY_ABOVE >= big.n_cells
    assert resolve_array_only(kind, big, "auto") and not resolve_array_only(UNITS["plane_wave"], big, "auto")
    with pytest.raises(BuildError, match=r"config.array_only: expected true, false or \"auto\", got 'yes'"):
        build_fmu("rigid_body", mesh, fmu_cache, config={"array_only": "yes"})
