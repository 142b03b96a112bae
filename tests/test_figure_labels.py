"""Figures a referee would print (issue 38 item 5), read from the returned matplotlib Figures
(their artists, labels and ticks, not pixels): log axes with at least two labelled ticks, every
v0 drawn or named, mathtext where a formula is written, and no curve too pale for white paper.
Synthetic sweeps (engine.analysis.synthetic) stand in for simulations."""

from __future__ import annotations

import pytest
from fraglab.engine.analysis.synthetic import synthetic_point
from fraglab.engine.figures import plots, style
from fraglab.engine.figures.standard import make_figure
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.mathtext import MathTextParser

V0S = (0.1, 0.15, 0.2, 0.25, 0.3, 0.5)


@pytest.fixture(scope="module")
def six():
    return [synthetic_point(3, v, 3, L=10, seed=k) for k, v in enumerate(V0S)]


def _labelled_ticks(fig, axis) -> list[str]:
    """The labelled major ticks of ``axis`` that lie inside its Axes' limits, once drawn."""
    FigureCanvasAgg(fig).draw()
    lo, hi = sorted(axis.get_view_interval())
    return [t.get_text() for t in axis.get_majorticklabels() if t.get_text() and lo <= t.get_position()[0] <= hi]


def test_a_log_axis_with_one_power_of_ten_gets_1_2_5_ticks():
    """1.9 decades holding one power of ten (0.01): matplotlib's decades labelled only it."""
    fig = Figure()
    ax = fig.subplots()
    ax.plot([1.2e-3, 9e-2], [1, 2])
    ax.set_xlim(1.2e-3, 9e-2)
    style.log_axes(ax, y=False)
    assert _labelled_ticks(fig, ax.xaxis) == ["0.002", "0.005", "0.01", "0.02", "0.05"]
    assert style.decades_inside(1.2e-3, 9e-2) == 1 and style.decades_inside(1e-3, 0.1) == 3


def test_the_slope_plot_names_every_v0_it_does_not_draw(six):
    fig = make_figure("slope", six)
    ax = fig.axes[0]
    assert len(_labelled_ticks(fig, ax.xaxis)) >= 2
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    drawn = [v for v in V0S if any(t.startswith(f"v0/c = {v:.3g}:") for t in legend)]
    assert len(drawn) + 2 == len(V0S) and len(drawn) == plots.SLOPE_MAX_V0
    left = [v for v in V0S if v not in drawn]
    assert f"v0/c = {', '.join(f'{v:.3g}' for v in left)} not drawn (at most 4 v0 per figure)" in legend


def test_the_collapse_titles_write_psi_in_mathtext():
    """The master curve's formula is mathtext (it printed "x^-τ exp(-(x/x*)^κ)" raw) and parses."""
    text = plots._master_text(None)
    assert "x^-τ" not in text and plots.PSI_TEX in text
    MathTextParser("agg").parse(plots.PSI_TEX)
    assert "$\\Psi$" in plots._master_text({"constrained": False})


def _contrast_on_white(colour) -> float:
    """WCAG contrast ratio of ``colour`` against white."""
    lin = [c / 12.92 if c <= 0.03928 else ((c + 0.055) / 1.055) ** 2.4 for c in to_rgba(colour)[:3]]
    return 1.05 / (0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2] + 0.05)


@pytest.mark.parametrize("kind", ["massdist", "slope", "collapse"])
def test_no_curve_is_too_pale_for_white_paper(six, kind):
    """The last of a colour-map sequence (the highest v0) was viridis' pale yellow (1.26:1 on white):
    every curve and marker keeps at least 2:1."""
    fig = make_figure(kind, six)
    colours = [ln.get_color() for ax in fig.axes for ln in ax.lines if ln.get_visible() and len(ln.get_xdata())]
    assert len(colours) >= 3
    pale = [c for c in colours if _contrast_on_white(c) < 2.0]
    assert not pale, pale
