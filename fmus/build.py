"""Build our units as FMI 2.0 Co-Simulation FMUs with pythonfmu, cached by content.

An FMU is built from: the unit's thin slave script, the solver packages it needs (copied under a
private package named after the FMU, so that two of our FMUs loaded in one process never share
modules — docs/fmi.md §1), ``slavebase.py``, a copy of the contract, and the mesh and unit
configuration baked into ``resources/``. The build is keyed by a digest of all of these; an FMU whose
inputs are unchanged is reused from the cache folder.
"""
from __future__ import annotations

import hashlib
import json
import shutil
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .geometry.mesh import SurfaceMesh

HERE = Path(__file__).parent
CONTRACT = HERE.parent / "interface" / "contract.py"


@dataclass(frozen=True)
class UnitKind:
    """One of our units: its role, slave script and the solver packages bundled with it."""

    name: str
    role: str
    slave: str
    packages: tuple[str, ...]
    description: str


UNITS = {
    "rigid_body": UnitKind("rigid_body", "structure", "rigid_body/slave.py",
                           ("rigid_body", "geometry"),
                           "rigid body carrying wet-surface points"),
    "plane_wave": UnitKind("plane_wave", "fluid", "plane_wave/slave.py",
                           ("plane_wave", "daa_fluid", "geometry"),
                           "plane-wave approximation fluid p = p_inc + rho*c*u_s"),
    "daa_fluid": UnitKind("daa_fluid", "fluid", "daa_fluid/slave.py",
                          ("daa_fluid", "geometry"),
                          "boundary-element DAA fluid (PWA, VMA, DAA1, DAA2, DAA2c)"),
    "sph_shell": UnitKind("sph_shell", "structure", "sph_shell/slave.py",
                          ("sph_shell", "geometry"),
                          "SPH Mindlin-Reissner shell (total Lagrangian, elastic/elastoplastic)"),
}


class BuildError(RuntimeError):
    """An FMU could not be built; the message names the unit and the cause."""


def _source_files(kind: UnitKind) -> list[Path]:
    files = [HERE / kind.slave, HERE / "slavebase.py", CONTRACT]
    for pkg in kind.packages:
        files += sorted(p for p in (HERE / pkg).rglob("*")
                        if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc")
    return files


def digest(kind: UnitKind, mesh: SurfaceMesh, config: dict) -> str:
    """Content hash of everything that goes into the FMU."""
    import pythonfmu

    h = hashlib.sha256()
    h.update(kind.name.encode())
    h.update(pythonfmu.__version__.encode())
    h.update(np.ascontiguousarray(mesh.points, dtype=float).tobytes())
    h.update(np.ascontiguousarray(mesh.cells, dtype=np.int64).tobytes())
    h.update(json.dumps(config, sort_keys=True).encode())
    for f in _source_files(kind):
        h.update(str(f.relative_to(HERE.parent)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def build_fmu(kind_name: str, mesh: SurfaceMesh, cache_dir, *, config: dict | None = None,
              force: bool = False) -> Path:
    """Build (or reuse) the FMU of unit ``kind_name`` on ``mesh``; return its path."""
    if kind_name not in UNITS:
        raise BuildError(f"unknown unit {kind_name!r}; ours are: {', '.join(UNITS)}")
    kind = UNITS[kind_name]
    if not (HERE / kind.slave).exists():
        raise BuildError(f"unit {kind_name!r} has no FMI slave in this installation "
                         f"({kind.slave} is missing)")
    config = dict(config or {})
    d = digest(kind, mesh, config)
    ident = f"undex_{kind.name}_{d[:10]}"
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    target = cache_dir / f"{kind.name}-{d[:10]}.fmu"
    if target.exists() and not force:
        return target
    from pythonfmu.builder import FmuBuilder

    with tempfile.TemporaryDirectory(prefix="undex_build_") as tmp:
        tmp = Path(tmp)
        stage = tmp / "stage"
        stage.mkdir()
        script = stage / f"{ident}.py"
        shutil.copy2(HERE / kind.slave, script)
        pkg = stage / f"{ident}_pkg"
        pkg.mkdir()
        (pkg / "__init__.py").write_text(f'"""Private solver package of FMU {ident}."""\n')
        shutil.copy2(HERE / "slavebase.py", pkg / "slavebase.py")
        shutil.copy2(CONTRACT, pkg / "interface_contract.py")
        for name in kind.packages:
            shutil.copytree(HERE / name, pkg / name,
                            ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "slave.py"))
        res = tmp / "res"
        res.mkdir()
        unit_cfg = {"model_identifier": ident, "unit": kind.name, "role": kind.role,
                    "description": f"undex-cosim {kind.name}: {kind.description}",
                    "mesh": "mesh.npz", "mesh_name": mesh.name, **config}
        (res / "unit.json").write_text(json.dumps(unit_cfg, indent=1))
        mesh.save(res / "mesh.npz")
        out = tmp / "out"
        old_path = list(sys.path)
        try:
            built = FmuBuilder.build_FMU(
                script, dest=out, project_files=[pkg, res / "unit.json", res / "mesh.npz"],
                canGetAndSetFMUstate=True, canSerializeFMUstate=True, needsExecutionTool=True)
        except Exception as exc:  # pragma: no cover - reported to the user
            raise BuildError(f"building unit {kind_name!r} failed: {type(exc).__name__}: {exc}") from exc
        finally:
            sys.path[:] = old_path
            for mod in [m for m in sys.modules if m == ident or m.startswith(ident + "_pkg")]:
                del sys.modules[mod]
        _deflate(built, target)
    return target


def _deflate(src: Path, dst: Path) -> None:
    """Re-zip with deflate (pythonfmu writes stored entries), atomically."""
    tmp = dst.with_suffix(".fmu.part")
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            zout.writestr(item.filename, zin.read(item.filename))
    tmp.replace(dst)
