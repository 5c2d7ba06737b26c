"""The PNG plots of a results file (orchestrator.outputs.plots.plot_results) on a small results
file written here: which files, what each shows (its texts, its colours, that it is not blank),
and that drawing each over a kept frame gives the pixels of a full redraw of the figure."""
from __future__ import annotations

import json

import numpy as np
import pytest
from matplotlib.image import imread

from orchestrator.outputs import plots
from orchestrator.outputs.results import ResultsWriter

CASE = "tube"
T = 41                                  # recorded steps, 25 us apart: 0 to 1 ms
SNAPS = [0.25e-3, 0.75e-3]


def _tube(nz=12, nt=16, length=1.2, radius=0.1):
    """Quads on a cylinder along x: points (n, 3), cells (m, 4)."""
    z, th = np.meshgrid(np.linspace(0.0, length, nz + 1), np.linspace(0, 2 * np.pi, nt, endpoint=False),
                        indexing="ij")
    x0 = np.column_stack([z.ravel(), radius * np.cos(th).ravel(), radius * np.sin(th).ravel()])
    i, j = np.meshgrid(np.arange(nz), np.arange(nt), indexing="ij")
    a, b = (i * nt + j).ravel(), (i * nt + (j + 1) % nt).ravel()
    return x0, np.column_stack([a, b, b + nt, a + nt])


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """A results.h5 as a run writes it: three probes (one with the incident pressure as its
    overlay), the force balance along x, the structure's displacements (a bulge travelling
    along the tube on a rigid drift) and two snapshot times."""
    out = tmp_path_factory.mktemp("plots")
    x0, cells = _tube()
    n = len(x0)
    probes = ("head_ux", "head_p_inc", "mid_radial")
    w = ResultsWriter(out / "results.h5",
                      {**{f"probes/{p}": () for p in probes}, "balance/force_fluid": (3,),
                       "balance/force_structure": (3,), "structure/u": (n, 3)},
                      static={"structure/x0": x0, "structure/cells": cells,
                              "structure/area": np.full(n, 1e-3)},
                      attrs={"case_name": CASE, "snapshots": json.dumps(SNAPS),
                             "probe_overlays": json.dumps({"head_ux": "head_p_inc",
                                                           "mid_radial": "head_p_inc"}),
                             "probe_units": json.dumps({"head_ux": "m", "head_p_inc": "Pa",
                                                        "mid_radial": "m"})})
    for k in range(T):
        t = 25e-6 * k
        bulge = 1e-4 * np.exp(-((x0[:, 0] - 1.2e3 * t) / 0.1) ** 2)
        u = bulge[:, None] * np.column_stack([np.zeros(n), x0[:, 1:] / 0.1])
        u[:, 0] += 2e-5 * k                            # the rigid drift, removed in the shapes
        F = np.array([5e4 * np.exp(-t / 2e-4) * np.sin(2e4 * t), 0.0, 0.0])
        w.append(t, {"probes/head_ux": 1e-4 * np.sin(6e3 * t), "probes/head_p_inc": 1.5e6 *
                     np.exp(-t / 1e-4), "probes/mid_radial": bulge[n // 2],
                     "balance/force_fluid": F, "balance/force_structure": F * (1 + 1e-9),
                     "structure/u": u})
    w.close()
    return out


@pytest.fixture(scope="module")
def plotted(results):
    """plot_results' paths and, for each file, the texts its figure showed and the pixels of a
    full redraw of that figure made right after the file was written (the shapes' title, drawn
    as two texts, redrawn as the one two-line text it stands for)."""
    shown, redrawn = {}, {}
    write = plots._write_png

    def spy(canvas, path):
        write(canvas, path)
        fig = canvas.figure
        shown[path.name] = _texts(fig)
        if path.name.startswith("shape_"):   # its title drawn whole, as one two-line text
            title, second, first = fig.texts
            title.set_text(first.get_text().rstrip("\n") + "\n" + second.get_text().lstrip("\n"))
            first.set_visible(False)
            second.set_visible(False)
        canvas.draw()
        redrawn[path.name] = np.asarray(canvas.buffer_rgba())[..., :3].copy()
        if path.name.startswith("shape_"):
            title.set_text("")
            first.set_visible(True)
            second.set_visible(True)

    mp = pytest.MonkeyPatch()
    mp.setattr(plots, "_write_png", spy)
    try:
        paths = plots.plot_results(results / "results.h5", results)
    finally:
        mp.undo()
    return paths, shown, redrawn


def _texts(fig):
    """What a figure writes: its own texts, and each shown axes' title, axis labels, tick labels
    and legend entries."""
    out = [t.get_text() for t in fig.texts if t.get_visible()]
    for ax in fig.axes:
        if ax.get_visible():
            out.append(ax.get_title())
            for axis in (ax.xaxis, ax.yaxis):
                if axis.get_visible():
                    out += [axis.label.get_text(), *(t.get_text() for t in axis.get_ticklabels())]
            if ax.get_legend() is not None:
                out += [t.get_text() for t in ax.get_legend().get_texts()]
    return [s.strip() for s in out if s.strip()]


def _pixels(path):
    return (imread(path)[..., :3] * 255).round().astype(np.uint8)


def test_files(plotted, results):
    paths, _, _ = plotted
    names = sorted(p.name for p in paths)
    assert names == ["force_balance.png", "probe_head_p_inc.png", "probe_head_ux.png",
                     "probe_mid_radial.png", "shape_0.25ms.png", "shape_0.75ms.png"]
    for p in paths:
        assert p.parent == results and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_texts(plotted):
    """Titles, axis labels (the overlay's on its own axis, only where there is one), the time
    axis, the colour bar's label and the two-line title of the shapes."""
    _, shown, _ = plotted
    ux = shown["probe_head_ux.png"]
    assert {f"{CASE}: head_ux", "head_ux (m)", "head_p_inc (Pa)", "time (ms)"} <= set(ux)
    assert {"0.00", "1.00"} <= set(ux)                            # time tick labels, ms
    p_inc = shown["probe_head_p_inc.png"]
    assert {f"{CASE}: head_p_inc", "head_p_inc (Pa)", "time (ms)"} <= set(p_inc)
    assert p_inc.count("head_p_inc (Pa)") == 1                    # no second axis here
    force = shown["force_balance.png"]
    assert {f"{CASE}: force balance", "total force (N)", "fluid side Fx",
            "structure side Fx"} <= set(force)
    assert not any(s.startswith(("Fy", "fluid side Fy", "fluid side Fz")) for s in force)
    for t in ("0.25", "0.75"):
        texts = shown[f"shape_{t}ms.png"]
        assert f"{CASE}: t = {t} ms" in texts and "|u - mean u| (m)" in texts
        assert any(s.startswith("deformation x ") and s.endswith("(rigid translation removed)")
                   for s in texts)


def test_pixels_are_those_of_a_full_redraw(plotted):
    """Each PNG, drawn over a kept frame, is what a full redraw of its figure gives (the shapes'
    with their title as one two-line text)."""
    paths, _, redrawn = plotted
    for p in paths:
        assert np.array_equal(_pixels(p), redrawn[p.name]), p.name


def test_what_the_images_show(plotted):
    """Not blank; the overlay's red only where there is an overlay; the force balance's two
    lines (blue, orange); the shapes all of one size, coloured by viridis, and different."""
    paths, _, _ = plotted
    img = {p.name: _pixels(p) for p in paths}

    def share(name, rgb, tol=40):          # fraction of the pixels within tol of the colour rgb
        return (np.abs(img[name].astype(int) - rgb).max(axis=-1) < tol).mean()

    red, blue, orange = (214, 39, 40), (31, 119, 180), (255, 127, 14)
    for name, a in img.items():
        ink = (a < 242).any(axis=-1).mean()
        assert ink > 0.03, (name, ink)
    assert share("probe_head_ux.png", red) > 1e-3 and share("probe_head_ux.png", blue) > 1e-3
    assert share("probe_head_p_inc.png", red) == 0 and share("probe_head_p_inc.png", blue) > 1e-3
    assert share("force_balance.png", blue) > 1e-3 and share("force_balance.png", orange) > 1e-3
    shapes = [img[f"shape_{t}ms.png"] for t in ("0.25", "0.75")]
    assert shapes[0].shape == shapes[1].shape
    assert share("shape_0.25ms.png", (68, 1, 84), 60) > 1e-3     # viridis' low end (dark violet)
    assert (np.abs(shapes[0].astype(int) - shapes[1]).max(axis=-1) > 60).mean() > 0.01
