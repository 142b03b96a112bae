"""The figures' common style: the class colours and markers, the font sizes, the end of the
sequential colour maps, numbers with errors in labels, and log axes whose labels never
overlap.  Every figure module of :mod:`fraglab.engine.figures` draws with these."""

from __future__ import annotations

import functools

import matplotlib
import numpy as np

from .. import textfmt

# Okabe-Ito colours (readable with the common colour-vision deficiencies) and one marker
# per class, so that the subsets differ by more than their colour.
CLASS_COLOURS = {"all": "black", "bulk": "#0072B2", "surface": "#E69F00", "spanning": "#009E73"}
CLASS_MARKERS = {"all": "o-", "bulk": "s--", "surface": "^--", "spanning": "D:"}

#: the smallest font a figure uses (points): readable at the web pages' 100 dpi as in print
LEGEND_FS, TITLE_FS = 7.5, 9
#: sequential colour maps end here, before their pale end: every curve keeps a contrast of at
#: least 2:1 against the white background (viridis and plasma at 1.0 are pale yellow, 1.2:1)
CMAP_END = 0.75

#: ``x ± err`` for titles and legends: "?" for a non-finite x, no ± where the error is unknown
pm = functools.partial(textfmt.pm, missing="?")


def decades_inside(lo: float, hi: float) -> int:
    """How many powers of ten lie in [lo, hi] (lo > 0)."""
    return int(np.floor(np.log10(hi) + 1e-9) - np.ceil(np.log10(lo) - 1e-9) + 1)


def log_axes(ax, y: bool = True) -> None:
    """Log scales with labels that cannot overlap and at least two of them: on an axis
    holding fewer than two powers of ten the majors are 1, 2, 5 x 10^k, written as plain
    numbers (0.2, not 2 x 10^-1), and the minor ticks carry no label."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    ax.set_xscale("log")
    if y:
        ax.set_yscale("log")
    for axis, lim in ((ax.xaxis, ax.get_xlim()),) + (((ax.yaxis, ax.get_ylim()),) if y else ()):
        lo, hi = sorted(lim)
        if lo > 0 and decades_inside(lo, hi) < 2:
            axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
            axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        axis.set_minor_formatter(NullFormatter())


def curve_colour(j: int, n: int, name: str = "viridis"):
    """The colour of curve ``j`` of ``n`` along the colour map ``name``, from its dark end to
    CMAP_END."""
    return matplotlib.colormaps[name](CMAP_END * j / max(n - 1, 1))
