"""Whole figures of a sweep at their standard sizes: what ``fraglab plot`` saves and the web
pages serve.

A thin layer over :mod:`fraglab.engine.figures.plots`, which draws each kind onto Axes or a
Figure that the caller owns: here the figure is created, drawn, laid out and returned.
The figures are plain :class:`matplotlib.figure.Figure` objects, outside pyplot: no
backend is chosen, nothing global is touched (so a server may draw in several threads),
and ``fig.savefig`` writes PNG through Agg.
"""

from __future__ import annotations

from matplotlib.figure import Figure

from ..analysis.options import AnalysisOptions
from . import plots as _eplots
from .regions import regions


def plot_massdist(points, H=None, *, options: AnalysisOptions = _eplots.MASSDIST_OPTIONS):
    fig = Figure(figsize=(6.4, 5.0))
    ax = fig.subplots()  # its legend goes to the right (saved with bbox "tight")
    _eplots.massdist(ax, points, H, options=options)
    return fig


def plot_moments(points, H=None):
    fit = _eplots.thickness_collapse_fit(points)
    ncol = 2 if fit is not None else 1
    fig = Figure(figsize=(6.0 * ncol, 4.6))
    axes = fig.subplots(1, ncol, squeeze=False)
    _eplots.moments(axes[0, 0], points, H, collapse_ax=axes[0, 1] if ncol == 2 else None, fit=fit)
    fig.tight_layout()
    return fig


def plot_subsets(points, H=None, *, options: AnalysisOptions = _eplots.SUBSETS_OPTIONS):
    """p_X(m) of the classes beside the whole at three v0 (:func:`fraglab.engine.figures.plots.subsets`)."""
    n = len(_eplots.subset_points(points, H)[1])
    fig = Figure(figsize=(4.4 * n, 4.2))
    _eplots.subsets(fig, points, H, options=options)
    fig.tight_layout()
    return fig


def plot_collapse(points, H=None):
    fig = Figure(figsize=(9.5, 7.5))
    _eplots.collapse(fig, points, H)
    fig.tight_layout()
    return fig


def plot_slope(points, H=None):
    fig = Figure(figsize=(7.2, 5.0))
    ax = fig.subplots()
    _eplots.slope(ax, points, H)
    return fig


def plot_regions(points, H=None):
    """p(m) per region of the plate at three v0 and the regions' shares against v0
    (:func:`fraglab.engine.figures.regions.regions`)."""
    n = len(_eplots.subset_points(points, H)[1]) + 1
    fig = Figure(figsize=(4.6 * n, 4.4))
    regions(fig, points, H)
    fig.tight_layout()
    return fig


def make_figure(kind, points, H=None) -> Figure:
    """The figure of ``kind`` (one of :data:`fraglab.engine.figures.plots.KINDS`) for ``points``."""
    return {
        "massdist": plot_massdist,
        "moments": plot_moments,
        "subsets": plot_subsets,
        "collapse": plot_collapse,
        "slope": plot_slope,
        "regions": plot_regions,
    }[kind](points, H)


__all__ = [
    "plot_massdist",
    "plot_moments",
    "plot_subsets",
    "plot_collapse",
    "plot_slope",
    "plot_regions",
    "make_figure",
]
