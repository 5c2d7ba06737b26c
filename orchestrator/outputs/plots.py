"""PNG plots of a results file: probe histories (with an overlay probe on a second axis, e.g. the
incident pressure as in the paper's Figs. 6-11), the force balance, and deformed shapes at the
snapshot times, each framed by the body with equal aspect."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .results import completed_steps, open_results


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _figure(**kw):
    """A figure drawn by Agg, outside pyplot (no figure manager, no global backend switch)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


#: margins of the time-history figures (figure fractions): fixed, so that no layout engine has to
#: measure every tick label of every figure (the value axes write at most 4 digits, with a power
#: of ten above them: ``_SCI``); the right one leaves room for an overlay's axis
_MARGINS = {"left": 0.12, "bottom": 0.14, "top": 0.91}
_SCI = {"axis": "y", "style": "sci", "scilimits": (-3, 4)}
#: where the axis labels sit (axes fractions): placed, not fitted to the tick labels' extents
_XLABEL, _YLABEL, _Y2LABEL = (0.5, -0.1), (-0.1, 0.5), (1.1, 0.5)
#: PNG compression (zlib level): the plots are small, and level 1 encodes several times faster
#: than the default 6 for files of about the same size
_PNG = {"compress_level": 1}


def _write_png(canvas, path):
    """The canvas's pixels as an RGB PNG: every figure here is opaque (white behind), so the alpha
    channel would be 255 throughout, and without it the encoding takes about half the time."""
    from matplotlib import __version__
    from PIL import Image, PngImagePlugin

    info = PngImagePlugin.PngInfo()
    info.add_text("Software", f"Matplotlib version{__version__}, https://matplotlib.org/")
    dpi = canvas.figure.dpi
    rgba = Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba(), "raw", "RGBA",
                            0, 1)
    rgba.convert("RGB").save(path, format="png", dpi=(dpi, dpi), pnginfo=info, **_PNG)


def _time_axes(ax):
    """A time-history axes laid out by hand: the title at the top (not moved clear of the tick
    labels, which the fixed margins keep away from it) and the axis labels placed."""
    ax.ticklabel_format(**_SCI)
    ax.set_xlabel("time (ms)")
    ax.xaxis.set_label_coords(*_XLABEL)
    ax.yaxis.set_label_coords(*_YLABEL)
    ax.grid(alpha=0.3)
_RIGHT = (0.97, 0.87)           # without, with an overlay axis


def plot_results(h5path, outdir) -> list[Path]:
    """Write ``probe_<name>.png`` per probe, ``force_balance.png`` and ``shape_<t>.png`` per
    snapshot; return the paths. The time histories are drawn into one figure in turn (its
    artists updated, not rebuilt), and so are the shapes."""
    outdir = Path(outdir)
    written = []
    with open_results(h5path) as f:
        n = completed_steps(f)
        t_ms = f["time"][:n] * 1e3
        case = f.attrs.get("case_name", "")
        overlays = json.loads(f.attrs.get("probe_overlays", "{}"))
        units = json.loads(f.attrs.get("probe_units", "{}"))
        probes = {name: f["probes"][name][:n] for name in f.get("probes", {})}
        if probes or "balance" in f:
            histories = _TimeFigure()
            if probes:
                written += _probe_plots(histories, probes, overlays, units, t_ms, case, outdir)
            if "balance" in f:
                written.append(_force_plot(histories, f, n, t_ms, case, outdir))
        snaps = json.loads(f.attrs.get("snapshots", "[]"))
        if snaps and "structure/u" in f and "structure/cells" in f:
            written += _shapes(f, n, snaps, case, outdir)
    return written


class _TimeFigure:
    """One figure for every time history against the run's time axis: fixed margins, a second
    y axis (right, red) made when first asked for. The time axis (ticks, labels, grid) is drawn
    once for each right margin and kept: :meth:`save` draws the rest over a copy of it, in the
    order a full draw has (the axes' background, the time axis, then everything else)."""

    def __init__(self):
        self.fig = _figure(figsize=(6.4, 3.6), dpi=110)
        self.ax = self.fig.subplots()
        _time_axes(self.ax)
        self._twin = None
        self._frames = {}

    def twin(self):
        if self._twin is None:
            self._twin = ax2 = self.ax.twinx()
            ax2.tick_params(axis="y", colors="C3")
            ax2.ticklabel_format(**_SCI)
            ax2.yaxis.set_label_coords(*_Y2LABEL)
        return self._twin

    def save(self, path, twin):
        """Write the figure to ``path``, the second y axis shown if ``twin``."""
        fig, ax, canvas = self.fig, self.ax, self.fig.canvas
        if self._twin is not None:
            self._twin.set_visible(twin)
        fig.subplots_adjust(right=_RIGHT[twin], **_MARGINS)
        renderer = canvas.get_renderer()
        key = (twin, ax.get_xlim())
        if key in self._frames:
            canvas.restore_region(self._frames[key])
        else:
            renderer.clear()
            ax.apply_aspect()
            for a in (fig.patch, ax.patch, ax.xaxis):
                a.draw(renderer)
            self._frames[key] = canvas.copy_from_bbox(fig.bbox)
        drawn = (fig.patch, ax.patch, ax.xaxis)
        for a in drawn:
            a.set_visible(False)
        try:
            fig.draw(renderer)
        finally:
            for a in drawn:
                a.set_visible(True)
        _write_png(canvas, path)


def _probe_plots(hist, probes, overlays, units, t_ms, case, outdir):
    """``probe_<name>.png`` per probe (an overlay probe on a second axis, dashed)."""
    ax = hist.ax
    line, = ax.plot(t_ms, t_ms, lw=1.3, color="C0")
    line2 = None
    out = []
    for name, y in probes.items():
        line.set_data(t_ms, y)
        line.set_label(name)
        ax.relim()
        ax.autoscale_view()
        ax.set_ylabel(f"{name} ({units.get(name, '')})")
        ax.set_title(f"{case}: {name}", y=1.0)
        other = overlays.get(name)
        twin = bool(other) and other in probes
        if twin:
            ax2 = hist.twin()
            if line2 is None:
                line2, = ax2.plot(t_ms, t_ms, lw=1.0, color="C3", ls="--")
            line2.set_data(t_ms, probes[other])
            line2.set_label(other)
            ax2.relim()
            ax2.autoscale_view()
            ax2.set_ylabel(f"{other} ({units.get(other, '')})", color="C3")
        p = outdir / f"probe_{name}.png"
        hist.save(p, twin)
        out.append(p)
    line.remove()
    return out


def _force_plot(hist, f, n, t_ms, case, outdir):
    Ff = f["balance/force_fluid"][:n]
    Fs = f["balance/force_structure"][:n]
    ax = hist.ax
    colours = iter(f"C{k}" for k in range(6))
    for k, c in enumerate("xyz"):
        if np.abs(Ff[:, k]).max() > 1e-9 * max(np.abs(Ff).max(), 1e-300):
            ax.plot(t_ms, Ff[:, k], lw=1.2, color=next(colours), label=f"fluid side F{c}")
            ax.plot(t_ms, Fs[:, k], "--", lw=1.0, color=next(colours), label=f"structure side F{c}")
    ax.relim()
    ax.autoscale_view()
    ax.set_ylabel("total force (N)")
    ax.set_title(f"{case}: force balance", y=1.0)
    ax.legend(fontsize=8)
    p = outdir / "force_balance.png"
    hist.save(p, False)
    return p


def _shapes(f, n, snaps, case, outdir):
    """One PNG per snapshot: the body with its deformation (rigid translation removed) magnified
    to 5 % of its largest extent, coloured by |u - mean u|, all in one frame: the bounding box
    of the deformed shapes, zoomed until they fill the figure."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    t = f["time"][:n]
    x0 = f["structure/x0"][:]
    cells = f["structure/cells"][:]
    w = f["structure/area"][:] / f["structure/area"][:].sum()
    ext = np.ptp(x0, axis=0).max()
    U = f["structure/u"]
    ks = [int(np.argmin(np.abs(t - s))) for s in snaps]
    d = [u - w @ u for u in (U[k] for k in ks)]  # displacement less the mean (rigid) translation
    un = [np.linalg.norm(dk, axis=1) for dk in d]
    umax = max(float(u.max()) for u in un)
    scale = 0.05 * ext / umax if umax > 0 else 1.0
    # one frame for every snapshot: the bounding box of the deformed shapes, a flat side widened
    # to 5 % of the largest extent so that a plate still shows as a slab
    shapes = [x0 + scale * dk for dk in d]
    lo = np.min([x.min(axis=0) for x in shapes], axis=0)
    hi = np.max([x.max(axis=0) for x in shapes], axis=0)
    c, span = 0.5 * (lo + hi), np.maximum(hi - lo, 0.05 * ext)
    lo, hi = c - 0.5 * span, c + 0.5 * span
    heads = [f"{case}: t = {t[k] * 1e3:.2f} ms" for k in ks]
    frame = _ShapeFrame(Poly3DCollection, shapes, cells, umax, lo, hi, heads,
                        f"deformation x {scale:.3g} (rigid translation removed)")
    out = []
    for k, x, u, head in zip(ks, shapes, un, heads):
        p = outdir / f"shape_{t[k] * 1e3:.2f}ms.png"
        frame.save(x, u[cells].mean(axis=1), head, p)
        out.append(p)
    return out


def _view(span):
    """Elevation and azimuth (degrees) that lay the longer horizontal extent of the body across the
    figure: the camera looks mostly along the shorter one, from 25 degrees above."""
    return 25.0, (-60.0 if span[1] <= span[0] else -150.0)


class _ShapeFrame:
    """One figure for the deformed shapes: 3D axes with equal aspect in the box [lo, hi], zoomed
    until the union of ``shapes`` (each (n, 3)) fills the figure, a colour bar of |u - mean u| from
    0 to umax, and a two-line title: one of ``heads`` over ``tail``. The figure is then cut to the
    bodies, the colour bar and the widest title, and its frame (colour bar, white axes, the
    title's second line) drawn once and kept: :meth:`save` draws one shape and the title's first
    line over a copy of it and saves the canvas."""

    def __init__(self, Poly3DCollection, shapes, cells, umax, lo, hi, heads, tail):
        span = hi - lo
        self.cells = cells
        self.fig = fig = _figure(figsize=(7.0, 3.6), dpi=100)
        self.ax = ax = fig.add_axes((0.0, 0.0, 1.0, 1.0), projection="3d")
        self.pc = pc = Poly3DCollection(shapes[0][cells], linewidths=0.1, edgecolors="k")
        pc.set_cmap("viridis")
        pc.set_array(np.zeros(len(cells)))
        pc.set_clim(0, umax)
        pc.set_clip_on(False)                  # 3D axes are square: the body may pass their sides
        ax.add_collection3d(pc)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.view_init(*_view(span))
        ax.set_axis_off()
        ax.set_box_aspect(tuple(span))         # equal aspect: the box has the proportions of the body
        every = np.concatenate(shapes)
        box = _drawn(ax, every)
        W, H = fig.canvas.get_width_height()
        ax.set_box_aspect(tuple(span), zoom=min(0.84 * W / box.width, 0.78 * H / box.height))
        box = _drawn(ax, every)
        cax = fig.add_axes((box.x1 / W + 0.02, box.y0 / H, 0.02, box.height / H))
        fig.colorbar(pc, cax=cax, label="|u - mean u| (m)")
        # the whole title (laid out, never drawn), its second line (drawn in the frame) and its
        # first line (drawn for each shape, its top where the whole title's is)
        at = (0.5 * (box.x0 + box.x1) / W, box.y1 / H + 0.01)
        self.tail = tail
        self.title, self.second, self.first = (
            fig.text(*at, s, ha="center", va=va, fontsize=9)
            for s, va in (("", "bottom"), ("\n" + tail, "bottom"), ("", "top")))
        _cut(fig, [box, cax.get_tightbbox(fig.canvas.get_renderer())], self.title,
             [f"{h}\n{tail}" for h in heads], (ax, cax), (self.title, self.second, self.first))
        self.title.set_text("")
        pc.set_visible(False)                  # the frame without the body (the axes' projection
        fig.canvas.draw()                      # matrix set by this draw serves every shape)
        self.frame = fig.canvas.copy_from_bbox(fig.bbox)
        pc.set_visible(True)

    def save(self, x, colour, head, path):
        canvas = self.fig.canvas
        self.pc.set_verts(x[self.cells])
        self.pc.set_array(colour)
        self.title.set_text(f"{head}\n{self.tail}")
        top = self.title.get_window_extent(canvas.get_renderer()).y1
        self.title.set_text("")
        self.first.set_y(top / canvas.get_width_height()[1])
        self.first.set_text(head + "\n")     # the empty line keeps the two-line spacing
        canvas.restore_region(self.frame)
        self.pc.do_3d_projection()             # the depth sort, as the 3D axes' draw does it
        self.ax.draw_artist(self.pc)
        self.fig.draw_artist(self.first)
        _write_png(canvas, path)


def _cut(fig, boxes, text, texts, axes, labels):
    """Resize ``fig`` to the union of ``boxes`` (display pixels) and of ``text`` showing each of
    ``texts``, padded by 6 pixels, moving ``axes`` and the figure texts ``labels`` so that nothing
    moves against the others: the whole pixels left and below the cut are dropped."""
    from matplotlib.transforms import Bbox

    renderer = fig.canvas.get_renderer()
    extents = []
    for s in texts:
        text.set_text(s)
        extents.append(text.get_window_extent(renderer))
    cut = Bbox.union([*boxes, *extents]).padded(6)
    x0, y0 = np.floor(cut.x0), np.floor(cut.y0)
    W, H = fig.canvas.get_width_height()
    w, h = np.ceil(cut.x1) - x0, np.ceil(cut.y1) - y0
    for ax in axes:                            # the positions drawn (3D axes: the square one)
        p = ax.get_position()
        ax.set_position((((p.x0 * W - x0) / w), (p.y0 * H - y0) / h, p.width * W / w,
                         p.height * H / h))
    for label in labels:
        tx, ty = label.get_position()
        label.set_position(((tx * W - x0) / w, (ty * H - y0) / h))
    fig.set_size_inches(w / fig.dpi, h / fig.dpi)


def _drawn(ax, x):
    """Bounding box (display pixels) of the points x (n, 3) as the 3D axes ax project them (no
    rendering: the axes' aspect is applied, then the points go through its projection)."""
    from matplotlib.transforms import Bbox
    from mpl_toolkits.mplot3d import proj3d

    ax.apply_aspect()
    px, py, _ = proj3d.proj_transform(x[:, 0], x[:, 1], x[:, 2], ax.get_proj())
    d = ax.transData.transform(np.column_stack([px, py]))
    return Bbox([d.min(axis=0), d.max(axis=0)])


def plot_srs(spec, path, title="") -> Path:
    """Tripartite plot of a shock spectrum (orchestrator.outputs.srs): pseudo-velocity against frequency
    on log axes, with the lines of constant relative displacement (slope +1) and of constant
    acceleration omega * pseudo-velocity (slope -1) labelled across it."""
    plt = _plt()
    f, pv = spec["frequency"], spec["pseudo_velocity"]
    fig, ax = plt.subplots(figsize=(6.4, 5.2), layout="constrained")
    ax.loglog(f, pv, lw=1.6, color="C0", label="pseudo-velocity")
    ax.loglog(f, spec["acceleration"] / (2.0 * np.pi * f), lw=1.0, ls="--", color="C3",
              label="maximax acceleration / omega")
    fl, fh = f.min(), f.max()
    pos = pv[pv > 0]
    vl, vh = (pos.min() / 3.0, pos.max() * 3.0) if pos.size else (1e-6, 1.0)
    ax.set_xlim(fl, fh)
    ax.set_ylim(vl, vh)
    fx = np.geomspace(fl, fh, 2)
    for d in _decades(vl / (2 * np.pi * fh), vh / (2 * np.pi * fl)):
        ax.loglog(fx, 2 * np.pi * fx * d, color="0.75", lw=0.6, zorder=0)
        _edge_label(ax, fx, 2 * np.pi * fx * d, vl, vh, f"{d:.0e} m")
    for a in _decades(vl * 2 * np.pi * fl, vh * 2 * np.pi * fh):
        ax.loglog(fx, a / (2 * np.pi * fx), color="0.85", lw=0.6, ls=":", zorder=0)
        _edge_label(ax, fx, a / (2 * np.pi * fx), vl, vh, f"{a:.0e} m/s2")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("pseudo-velocity (m/s)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3, which="major")
    ax.legend(fontsize=8, loc="lower center")
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _decades(lo, hi):
    return [10.0 ** k for k in range(int(np.floor(np.log10(lo))), int(np.ceil(np.log10(hi))) + 1)]


def _edge_label(ax, fx, vx, vl, vh, text):
    """Label a diagonal where it leaves the axes on the right (the top or bottom edge for the
    rising and falling ones), inside the axes."""
    fs = np.geomspace(fx[0], fx[-1], 200)
    vs = np.exp(np.interp(np.log(fs), np.log(fx), np.log(vx)))
    inside = np.flatnonzero((vs > vl) & (vs < vh))
    if inside.size:
        k = inside[max(0, inside.size - 3)]
        ax.text(fs[k], vs[k], text, fontsize=6, color="0.45", ha="right",
                va="top" if vx[-1] > vx[0] else "bottom")
