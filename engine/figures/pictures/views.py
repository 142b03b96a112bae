"""Spheres of a reassembled plate drawn onto a caller's Axes: the views (from the impact
face, from above, in 3D), the colours of the fragments and the wire-frame boxes.

Every drawing function returns the per-sphere RGBA colours it used, so that a test can
read what was drawn (not the PNG).  Never imports ``matplotlib.pyplot``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.collections import EllipseCollection
from matplotlib.colors import to_rgba
from matplotlib.ticker import MaxNLocator

#: Distinct colours for the largest fragments (tab10 without its grey, then the pale tab20 halves).
DISTINCT = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#bcbd22",
    "#17becf",
    "#aec7e8",
    "#ffbb78",
    "#98df8a",
)
SINGLE_GREY = (0.86, 0.86, 0.86, 1.0)
SITE_STYLE: dict[str, Any] = {
    "marker": "*",
    "s": 160,
    "color": "red",
    "edgecolor": "black",
    "linewidths": 0.6,
    "zorder": 10,
}

#: view -> (horizontal axis, vertical axis, depth axis, depth drawn last is the larger one, title)
VIEWS = {
    "top": (0, 1, 2, True, "from above (x-y)"),
    "face": (1, 2, 0, False, "from the impact face (y-z)"),
}
AXIS_NAMES = "xyz"


def fragment_colours(plate, n_distinct: int = len(DISTINCT), min_size: int = 2):
    """(N, 4) colour of every sphere by its fragment, and the fragments given distinct colours.

    The ``n_distinct`` largest fragments of at least ``min_size`` spheres get the colours of
    ``DISTINCT``; other fragments of several spheres get greys (shade varying with the
    fragment, so that neighbours differ); single spheres the light ``SINGLE_GREY``.
    """
    fr = plate.fragments
    n_distinct = min(n_distinct, len(DISTINCT))
    distinct = [k for k in range(min(n_distinct, fr.n)) if fr.size[k] >= min_size]
    table = np.empty((fr.n, 4))
    shade = 0.35 + 0.4 * ((np.arange(fr.n) * 0.618034) % 1.0)
    table[:, :3] = shade[:, None]
    table[:, 3] = 1.0
    table[fr.size == 1] = SINGLE_GREY
    for k in distinct:
        table[k] = to_rgba(DISTINCT[k])
    return table[plate.labels], distinct


def sphere_patches(ax, xy, radius, colours, order):
    """Discs of the spheres' radii at ``xy`` (data units), painted in ``order`` (the last on top)."""
    coll = EllipseCollection(
        2 * radius[order],
        2 * radius[order],
        np.zeros(order.size),
        units="xy",
        offsets=xy[order],
        offset_transform=ax.transData,
        facecolors=colours[order],
        edgecolors=(0, 0, 0, 0.35),
        linewidths=0.15,
    )
    ax.add_collection(coll)
    return coll


def draw_spheres(ax, plate, colours, view: str = "top", *, site: bool = True, labels: bool = True):
    """Spheres at their t = 0 positions in a 2D ``view`` ("top" or "face"), painted with
    ``colours`` (N, 4), the nearer spheres over the farther; the impact site as a red star."""
    if view not in VIEWS:
        raise ValueError(f"view = {view!r}: must be one of {sorted(VIEWS)} (or '3d' for draw_plate)")
    h, v, d, last_high, title = VIEWS[view]
    pos, r = plate.pos0, plate.radius
    order = np.argsort(pos[:, d] if last_high else -pos[:, d], kind="stable")
    sphere_patches(ax, pos[:, [h, v]], r, np.asarray(colours), order)
    lo, hi = pos.min(axis=0) - r.max(), pos.max(axis=0) + r.max()
    ax.set_xlim(lo[h], hi[h])
    ax.set_ylim(lo[v], hi[v])
    ax.set_aspect("equal")
    if site:
        ax.scatter([plate.site[h]], [plate.site[v]], label="impact site", **SITE_STYLE)
    if labels:
        ax.set_xlabel(f"{AXIS_NAMES[h]} [<d>]")
        ax.set_ylabel(f"{AXIS_NAMES[v]} [<d>]")
        ax.set_title(title, fontsize=9)
    return ax


def marker_area(ax, plate, shrink: float = 0.75) -> np.ndarray:
    """Scatter areas [pt^2] that make 3D markers about as wide as the spheres."""
    fig = ax.figure
    width_pt = ax.get_position().width * fig.get_figwidth() * 72.0
    extent = float(np.ptp(plate.pos0[:, :2], axis=0).max()) + 1.0
    return (2 * plate.radius * width_pt / extent * shrink) ** 2


def draw_3d(ax, plate, colours, *, site: bool = True, alpha=None, sizes=None):
    """Spheres as markers in a 3D Axes (``projection="3d"``), true aspect ratio."""
    pos = plate.pos0
    colours = np.asarray(colours)
    if alpha is not None:
        colours = colours.copy()
        colours[:, 3] = alpha
    ax.scatter(
        pos[:, 0],
        pos[:, 1],
        pos[:, 2],
        c=colours,
        s=marker_area(ax, plate) if sizes is None else sizes,
        depthshade=True,
        linewidths=0,
    )
    ax.set_box_aspect(tuple(np.ptp(pos, axis=0) + 1.0))
    ax.view_init(elev=28, azim=-60)
    for name, setter in zip(AXIS_NAMES, (ax.set_xlabel, ax.set_ylabel, ax.set_zlabel)):
        setter(f"{name} [<d>]", fontsize=7, labelpad=-2)
    ax.tick_params(labelsize=6, pad=0)
    ax.zaxis.set_major_locator(MaxNLocator(3))
    if site:
        ax.scatter(*plate.site, label="impact site", **{**SITE_STYLE, "zorder": None})
    return ax


def box_edges(box):
    """The 12 edges of an axis-aligned box (x0, x1, y0, y1, z0, z1) as (12, 2, 3) points."""
    x0, x1, y0, y1, z0, z1 = box
    c = np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)])
    pairs = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    return np.array([[c[a], c[b]] for a, b in pairs])


def draw_box_3d(ax, box, colour, lw: float = 1.2, label=None, ls="-"):
    """Wire frame of ``box`` in a 3D Axes."""
    for k, (p, q) in enumerate(box_edges(box)):
        ax.plot(*zip(p, q), color=colour, lw=lw, ls=ls, label=label if k == 0 else None)
