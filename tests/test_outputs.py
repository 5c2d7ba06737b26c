"""What a user looks at: XDMF beside the HDF5 (every array it names exists with its shape), PNG plots
of the probes and deformed shapes, and the run summary."""
from __future__ import annotations

import json
from xml.etree import ElementTree

import h5py
import pytest

from orchestrator.case import load_case
from orchestrator.run import run_case


@pytest.fixture(scope="module")
def short_run(tmp_path_factory, fmu_cache):
    out = tmp_path_factory.mktemp("outputs")
    case = load_case("paper_5_2_transverse", output_dir=out)
    case.structure.mesh = {"generator": "capped_cylinder", "length": 1.2, "radius": 0.1,
                           "element_size": 0.05}
    case.end, case.every, case.snapshots = 60e-6, 5, (20e-6, 60e-6)
    return out, run_case(case, cache=fmu_cache, progress=False)


def test_xdmf_references_existing_datasets(short_run):
    out, summary = short_run
    root = ElementTree.parse(out / "results.xdmf").getroot()
    grids = root.findall(".//Grid[@GridType='Uniform']")
    with h5py.File(out / "results.h5", "r") as f:
        assert len(grids) == f["time"].shape[0]
        n_hdf = 0
        for item in root.iter("DataItem"):
            if item.get("Format") != "HDF":
                continue
            fname, path = item.text.strip().split(":")
            assert fname == "results.h5"
            dims = tuple(int(d) for d in item.get("Dimensions").split())
            assert f[path].shape == dims, (path, f[path].shape, dims)
            n_hdf += 1
        assert n_hdf > 0
    names = {a.get("Name") for a in root.iter("Attribute")}
    assert {"displacement", "velocity", "p", "p_inc", "p_sca"} <= names


def test_plots_and_summary(short_run):
    out, summary = short_run
    pngs = {p.name for p in out.glob("*.png")}
    assert {"probe_head_uz.png", "probe_pole_uz.png", "probe_upper_uz.png", "force_balance.png",
            "shape_0.02ms.png", "shape_0.06ms.png"} <= pngs
    for p in out.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed" and s["steps"] == 60
    assert set(s["timers"]) >= {"fluid", "structure", "mapping", "exchange", "setup"}
    # the channel each time-varying field travelled by: ours offer memory channels for all of them
    assert s["channels"]["structure"] == {"f": "memory", "p": "memory", "u": "memory", "v": "memory"}
    assert set(s["channels"]["fluid"].values()) == {"memory"} and "vn" in s["channels"]["fluid"]
    assert s["probes"]["head_uz"]["peak"] > 0
    assert s["force_balance"]["max_rel"] < 1e-12        # conservative loads
    assert "interface_work_vs_structure_energy_rel" in s["energy"]
