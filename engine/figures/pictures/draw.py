"""Pictures 1-3 of the fragments of one realisation (docs/python-api.md):

* :func:`draw_plate` - the reassembled plate, spheres coloured by their fragment, from
  the impact face, from above or in 3D; :func:`plate_figure` puts the three views together;
* :func:`draw_regions` - p(m) with mass ranges marked, and the plate coloured by the range
  its fragment falls in (optionally circles of given radii around the impact site);
* :func:`draw_classes` - the largest bulk, surface and spanning fragments, each with its
  bounding box, in the sample's box (docs/model.md 10.6).

Each takes a caller's Axes (or Figure) and returns what it drew: the per-sphere colours,
so that tests compare them with ``fragments.identify``.  ``*_figure`` helpers build a
``matplotlib.figure.Figure`` (no pyplot) for the CLI and the web pages.
"""

from __future__ import annotations

import itertools

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Patch, Rectangle
from matplotlib.transforms import Bbox
from mpl_toolkits.mplot3d import proj3d

from ...analysis.massdist import point_massdist
from ...analysis.point import PointData
from ...spec import CLASS_NAMES
from ..style import CLASS_COLOURS, LEGEND_FS, TITLE_FS, log_axes
from .views import DISTINCT, SINGLE_GREY, SITE_STYLE, draw_3d, draw_box_3d, draw_spheres, fragment_colours, marker_area

REST_GREY = (0.75, 0.75, 0.75, 1.0)
LARGE = 0.05  # draw_classes: fragments above this share of the spheres are translucent
#: colours of the mass ranges, smallest first (single spheres in grey)
RANGE_COLOURS = ("#bdbdbd", "#56B4E9", "#009E73", "#E69F00", "#D55E00", "#CC79A7", "#0072B2", "#F0E442")


def draw_plate(ax, plate, view: str = "top", *, colours=None):
    """Picture 1 on one Axes: ``view`` "top", "face" (2D Axes) or "3d" (a 3D Axes).
    Returns the (N, 4) sphere colours (by :func:`views.fragment_colours` unless given)."""
    if colours is None:
        colours, _ = fragment_colours(plate)
    if view == "3d":
        draw_3d(ax, plate, colours)
        ax.set_title("3D view", fontsize=9)
    else:
        draw_spheres(ax, plate, colours, view)
    return colours


def _fragment_legend(plate, distinct):
    fr, mt = plate.fragments, plate.mass.sum()
    handles = [
        Patch(
            color=DISTINCT[k],
            label=f"#{k + 1}: {fr.size[k]} spheres, {fr.mass[k] / mt:.1%} of the mass, {CLASS_NAMES[fr.cls[k]]}",
        )
        for k in distinct
    ]
    handles.append(Patch(color=(0.55, 0.55, 0.55), label="smaller fragments (greys)"))
    handles.append(Patch(color=SINGLE_GREY, label="single spheres"))
    return handles


def plate_figure(plate, width: float = 11.0) -> Figure:
    """Picture 1: the plate from above, from the impact face and in 3D, with a legend."""
    s = plate.sample_bbox
    L, H = s[1] - s[0], s[5] - s[4]
    fig = Figure(figsize=(width, width * 0.62))
    gs = fig.add_gridspec(
        2,
        2,
        width_ratios=(1.0, 1.0),
        height_ratios=(max(H / L, 0.2) + 0.25, 1.0),
        left=0.06,
        right=0.99,
        top=0.9,
        bottom=0.22,
        wspace=0.12,
        hspace=0.45,
    )
    top = fig.add_subplot(gs[:, 0])
    colours = draw_plate(top, plate, "top")
    draw_plate(fig.add_subplot(gs[0, 1]), plate, "face", colours=colours)
    draw_plate(fig.add_subplot(gs[1, 1], projection="3d"), plate, "3d", colours=colours)
    _, distinct = fragment_colours(plate)
    handles = _fragment_legend(plate, distinct) + [top.scatter([], [], label="impact site", **SITE_STYLE)]
    fig.legend(
        handles=handles,
        fontsize=LEGEND_FS,
        loc="lower center",
        ncol=3,
        frameon=False,
        title="fragments, largest first (#k: size, share of the mass, class)",
        title_fontsize=LEGEND_FS,
    )
    fig.suptitle(f"Reassembled plate, spheres coloured by final fragment\n{plate.title}", fontsize=TITLE_FS + 1)
    return fig


def plate_point(plate) -> PointData:
    """The fragments of ``plate`` as a one-realisation PointData (for p(m))."""
    fr = plate.fragments
    return PointData.from_arrays(
        plate.spec.sample.H,
        plate.spec.impact.v0,
        [fr.mass],
        sizes=[fr.size],
        classes=[fr.cls],
        total_mass=[plate.mass.sum()],
        mean_particle_mass=[plate.mass.mean()],
    )


def default_ranges(particle_fraction: float) -> list[tuple[float, float, str]]:
    """Contiguous mass ranges (lo, hi, label) in m/M_tot: single spheres, 2-10 spheres, then
    up to 1 %, 1-10 % and above 10 % of the plate's mass (a cut below 11 spheres is left out)."""
    pf = particle_fraction
    edges = [(0.5 * pf, ""), (1.5 * pf, "2 spheres"), (10.5 * pf, "11 spheres")]
    edges += [(v, name) for v, name in ((0.01, "1 %"), (0.1, "10 %")) if v > edges[-1][0]]
    edges.append((1.0 + 1e-12, ""))
    out = []
    for k, ((lo, lo_name), (hi, hi_name)) in enumerate(zip(edges[:-1], edges[1:])):
        label = (
            "single spheres"
            if k == 0
            else "2-10 spheres"
            if k == 1
            else f"over {lo_name} of M_tot"
            if not hi_name
            else f"{lo_name} to {hi_name} of M_tot"
        )
        out.append((lo, hi, label))
    return out


def range_of_fragment(mu, ranges) -> np.ndarray:
    """Index of the range (lo <= mu < hi) of each m/M_tot in ``mu``; -1 outside every range."""
    out = np.full(np.size(mu), -1, np.int64)
    for k, (lo, hi, _) in enumerate(ranges):
        out[(mu >= lo) & (mu < hi)] = k
    return out


def draw_regions(
    ax_pm, ax_plate, plate, *, point: PointData | None = None, ranges=None, region_radii=(), view: str = "top"
):
    """Picture 2: p(m) (of ``point``, default the plate's own realisation) with the mass
    ``ranges`` shaded on ``ax_pm``, and the plate on ``ax_plate`` with every sphere coloured by
    the range of its fragment.  ``region_radii`` [<d>]: circles around the impact site in the
    plane of the view (regions by distance from the site).  Returns the (N,) range index
    of every sphere (-1: in no range)."""
    mine = plate_point(plate)
    pf = float(plate.mass.mean() / plate.mass.sum())
    ranges = list(ranges) if ranges is not None else default_ranges(pf)
    if len(ranges) > len(RANGE_COLOURS):
        raise ValueError(f"ranges: at most {len(RANGE_COLOURS)} mass ranges, got {len(ranges)}")
    cols = RANGE_COLOURS[: len(ranges)]
    md = point_massdist(point if point is not None else mine, per_realisation=False)
    ok = md.p["all"] > 0
    ax_pm.plot(
        md.bin_centres[ok],
        md.p["all"][ok],
        "ko-",
        ms=3.5,
        lw=1,
        label="p(m), " + ("this realisation" if point is None else f"the point ({md.n_realisations} realisations)"),
    )
    mu = plate.fragments.mass / plate.mass.sum()
    which = range_of_fragment(mu, ranges)
    handles = ax_pm.get_legend_handles_labels()[0]
    for k, (lo, hi, lab) in enumerate(ranges):
        share = float(mu[which == k].sum())
        ax_pm.axvspan(lo, min(hi, 1.0), color=cols[k], alpha=0.3, lw=0)
        handles.append(Patch(color=cols[k], label=f"{lab}: {share:.0%} of the mass"))
    ax_pm.set_xlabel("fragment mass m / M_tot")
    ax_pm.set_ylabel("p(m)  [1 / M_tot]")
    ax_pm.set_xlim(0.4 * pf, 1.2)
    log_axes(ax_pm)
    ax_pm.legend(handles=handles, fontsize=LEGEND_FS, loc="lower left")
    ax_pm.set_title("p(m) with its mass ranges", fontsize=TITLE_FS)
    sphere_range = which[plate.labels]
    colours = np.array([to_rgba(cols[k]) if k >= 0 else REST_GREY for k in range(len(ranges))] + [REST_GREY])
    draw_spheres(ax_plate, plate, colours[sphere_range], view)
    _region_circles(ax_plate, plate, region_radii, view)
    ax_plate.set_title(
        f"spheres coloured by the mass range of their fragment, {ax_plate.get_title()}", fontsize=TITLE_FS
    )
    return sphere_range


def _region_circles(ax, plate, radii, view):
    """Circles (arcs inside the plate) of ``radii`` around the impact site, in the view's plane."""
    from .views import VIEWS

    h, v = VIEWS[view][:2]
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    clip = Rectangle((x0, y0), x1 - x0, y1 - y0, transform=ax.transData)
    for k, r in enumerate(radii):
        c = Circle(
            (plate.site[h], plate.site[v]),
            float(r),
            fill=False,
            ls="--",
            lw=1.0,
            color="black",
            label="regions around the impact site" if k == 0 else None,
        )
        ax.add_patch(c)
        c.set_clip_path(clip)
    if len(radii):
        ax.legend(fontsize=LEGEND_FS, loc="upper right")


def regions_figure(plate, *, point=None, ranges=None, region_radii=()) -> Figure:
    """Picture 2 as a Figure: p(m) beside the plate seen from above."""
    fig = Figure(figsize=(11.0, 5.0))
    ax_pm, ax_plate = fig.subplots(1, 2, gridspec_kw={"width_ratios": (1.0, 1.1)})
    draw_regions(ax_pm, ax_plate, plate, point=point, ranges=ranges, region_radii=region_radii)
    fig.suptitle(f"Where each part of p(m) comes from\n{plate.title}", fontsize=TITLE_FS + 1)
    fig.subplots_adjust(left=0.07, right=0.98, top=0.84, bottom=0.11, wspace=0.2)
    return fig


def largest_of_classes(plate) -> dict:
    """Class name -> index of its largest fragment (absent when the class has none)."""
    cls = plate.fragments.cls
    return {name: int(np.flatnonzero(cls == c)[0]) for c, name in enumerate(CLASS_NAMES) if (cls == c).any()}


def draw_classes(ax, plate, *, legend: bool = True):
    """Picture 3 on a 3D Axes: the largest bulk, surface and spanning fragments in their
    class colours, each with its bounding box (of the sphere centres) as a wire frame, the
    sample's box in thin black, the rest in pale grey; a highlighted fragment of more than
    ``LARGE`` of the spheres is translucent.  Returns the (N, 4) sphere colours."""
    big = largest_of_classes(plate)
    colours = np.tile(np.array([0.8, 0.8, 0.8, 0.12]), (plate.labels.size, 1))
    sizes = marker_area(ax, plate)
    n = plate.labels.size
    for name, k in big.items():  # a fragment of more than LARGE of the spheres is drawn translucent,
        colours[plate.labels == k] = to_rgba(
            CLASS_COLOURS[name], 1.0 if plate.fragments.size[k] <= LARGE * n else 0.1
        )  # so that the others and the boxes show through it
    ax.computed_zorder = False  # the boxes (drawn after) stay in front of the spheres
    rest = ~np.isin(plate.labels, list(big.values()))
    draw_3d(ax, plate, colours, sizes=np.where(rest, 0.3, 1.0) * sizes)
    draw_box_3d(ax, plate.sample_bbox, "black", lw=0.6, ls=":", label="sample box (sphere centres)")
    fr, mt = plate.fragments, plate.mass.sum()
    for name, k in big.items():
        see_through = " (drawn translucent)" if fr.size[k] > LARGE * n else ""
        draw_box_3d(
            ax,
            fr.bbox[k],
            CLASS_COLOURS[name],
            label=f"largest {name}: {fr.size[k]} spheres, {fr.mass[k] / mt:.1%} of the mass, and its box{see_through}",
        )
    missing = [n for n in CLASS_NAMES if n not in big]
    if missing:
        ax.plot([], [], " ", label="no " + " or ".join(missing) + " fragment")
    ax.plot([], [], "s", color=(0.8, 0.8, 0.8), label="other fragments")
    if legend:
        ax.legend(fontsize=LEGEND_FS, loc="upper left")
    return colours


def scene_extent(ax, renderer) -> Bbox:
    """What a 3D Axes drew, in display units: the projected corners of its box of limits and
    its three axes (ticks and labels).  Its square Axes box holds blank bands above and below a
    flat plate."""
    corners = np.array(list(itertools.product(ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d())))
    x, y, _ = proj3d.proj_transform(corners[:, 0], corners[:, 1], corners[:, 2], ax.get_proj())
    xy = ax.transData.transform(np.column_stack([x, y]))
    box = Bbox.from_extents(*xy.min(axis=0), *xy.max(axis=0))
    return Bbox.union([box] + [a.get_tightbbox(renderer) for a in (ax.xaxis, ax.yaxis, ax.zaxis)])


def fit_height(fig, ax, legend, title, pad: float = 0.12) -> None:
    """Crop the blank bands of the 3D ``ax``: the figure becomes as tall as the drawn scene
    (:func:`scene_extent`) between the ``legend`` below it and the ``title`` above it, ``pad``
    inches apart; the Axes keeps its size in inches, so the scene keeps its scale."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    dpi, box = fig.dpi, ax.get_window_extent(r).frozen()  # the live box follows the figure size
    scene = scene_extent(ax, r)
    lo, hi = (scene.y0 - box.y0) / dpi, (scene.y1 - box.y0) / dpi  # inches above the box's bottom
    legend_h, title_h = legend.get_window_extent(r).height / dpi, title.get_window_extent(r).height / dpi
    width = fig.get_figwidth()
    height = legend_h + (hi - lo) + title_h + 4 * pad
    fig.set_size_inches(width, height)
    bottom = legend_h + 2 * pad - lo
    ax.set_position((box.x0 / dpi / width, bottom / height, box.width / dpi / width, box.height / dpi / height))
    legend.set_bbox_to_anchor((0.5, pad / height), transform=fig.transFigure)
    title.set_y(1.0 - pad / height)


def classes_figure(plate) -> Figure:
    """Picture 3 as a Figure, as tall as the 3D view is drawn (:func:`fit_height`), the
    legend below it."""
    fig = Figure(figsize=(9.0, 6.4))
    ax = fig.add_axes((0.0, 0.1, 1.0, 0.87), projection="3d")  # not a subplot: fit_height moves it
    draw_classes(ax, plate, legend=False)
    legend = fig.legend(
        *ax.get_legend_handles_labels(),
        fontsize=LEGEND_FS,
        loc="lower center",
        bbox_to_anchor=(0.5, 0.0),
        ncol=2,
        frameon=False,
    )
    title = fig.suptitle(
        f"The largest fragment of each class with its bounding box (docs/model.md 10.6)\n{plate.title}",
        fontsize=TITLE_FS + 1,
        va="top",
    )
    fit_height(fig, ax, legend, title)
    return fig
