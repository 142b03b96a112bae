"""The figures say what they can show and plainly what they cannot (issue 23, item 5):
no NaN in any text, power-law guides that end at the data, log axes whose labels cannot
overlap, and no velocity collapse from a single v0.  Synthetic sweeps (fraglab.engine.
analysis.synthetic) stand in for simulations."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from fraglab.engine import plots  # noqa: E402
from fraglab.engine.analysis.synthetic import synthetic_point  # noqa: E402
from fraglab.engine.figures.standard import make_figure  # noqa: E402
from matplotlib.ticker import NullFormatter  # noqa: E402


def _texts(fig):
    """Every string the figure shows: titles, axis labels, legend entries and titles, text."""
    out = [t.get_text() for t in fig.findobj(matplotlib.text.Text)]
    return [t for t in out if t]


@pytest.fixture(scope="module")
def sweeps():
    one = [synthetic_point(3, 0.3, 2, L=8, seed=1)]  # one v0, two realisations
    few = [synthetic_point(3, v, 3, L=10, seed=k) for k, v in enumerate((0.1, 0.2, 0.3, 0.5))]
    return {"one v0": one, "four v0": few}


@pytest.mark.parametrize("kind", ["massdist", "moments", "subsets", "collapse", "slope"])
@pytest.mark.parametrize("which", ["one v0", "four v0"])
def test_no_nan_in_any_text(sweeps, kind, which):
    fig = make_figure(kind, sweeps[which])
    try:
        texts = _texts(fig)
        assert texts
        bad = [t for t in texts if "nan" in t.lower().replace("nano", "")]
        assert not bad, bad
    finally:
        plt.close(fig)


def test_collapse_from_one_v0_is_not_drawn(sweeps):
    """A velocity collapse needs two v0 above v_c: with one v0 there is no v_c, every panel says
    so and plots nothing."""
    fig = make_figure("collapse", sweeps["one v0"])
    try:
        assert sum("no v_c is placed (one v0 (0.3 c)" in t for t in _texts(fig)) == 4
        assert not any(ax.lines for ax in fig.axes)
    finally:
        plt.close(fig)


def test_guides_end_at_the_largest_fragment():
    """mle_guide / ls_guide / cutoff_guide stop at x_max when the window's end lies beyond the
    data (the bulk guide of the subsets figure ran two decades past its points)."""
    tau = {"mu_lo": 1e-3, "mu_hi": 0.1, "tau": 2.0, "n_tail": 50, "s_lo": 2, "s_hi": 200}
    xs, ys = plots.mle_guide(tau, 100, 5e-4, x_max=3e-3)
    assert xs[0] == pytest.approx(1e-3) and xs[-1] == pytest.approx(3e-3) and np.all(np.isfinite(ys))
    xs, _ = plots.ls_guide({"lo": 1e-3, "hi": 0.1, "tau": 2.0, "intercept": 0.0}, x_max=3e-3)
    assert xs[-1] == pytest.approx(3e-3)
    cut = {**tau, "s_star": 50.0}
    xs, _ = plots.cutoff_guide(cut, 100, 5e-4, x_max=0.01)
    assert xs[-1] == pytest.approx(0.01)


def test_narrow_log_axis_has_unlabelled_minor_ticks():
    """On an axis of less than 1.5 decades the minor ticks carry no label (they overlapped)
    and the majors are 1, 2, 5 x 10^k; a wide axis keeps matplotlib's decades."""
    fig, (a, b) = plt.subplots(1, 2)
    try:
        a.plot([4e-4, 3e-3], [1, 1e3])
        b.plot([1e-4, 1.0], [1, 1e3])
        plots.log_axes(a)
        plots.log_axes(b)
        fig.canvas.draw()
        assert isinstance(a.xaxis.get_minor_formatter(), NullFormatter)
        assert len([t for t in a.get_xticklabels() if t.get_text()]) >= 2
        assert list(a.xaxis.get_major_locator()._subs) == [1.0, 2.0, 5.0]
        assert list(b.xaxis.get_major_locator()._subs) == [1.0]
    finally:
        plt.close(fig)


def test_pm_writes_no_nan():
    assert plots.pm(0.5, float("nan")) == "0.5"
    assert plots.pm(float("nan")) == "?"
    assert plots.pm(1.2345, 0.01) == "1.23 ± 0.01"
