"""The report on small inputs (issue 38 item 4): the walkthrough's kind of file, a few v0 with
three realisations, pooled with a point of one realisation (a ``fraglab run --out``).  Every
missing error says why, the collapse figure quotes the gamma and the error of ``fraglab
analyze``, a destroyed zone that is not determined gets no share, and a figure with nothing
to show is said in words.  Synthetic points (engine.analysis.synthetic) stand in for runs."""

from __future__ import annotations

import numpy as np
import pytest
from fraglab.cli.analysis_cmd import format_table
from fraglab.engine.analysis import sweep_summary
from fraglab.engine.analysis.options import AnalysisOptions
from fraglab.engine.analysis.synthetic import synthetic_point
from fraglab.engine.figures import style
from fraglab.engine.figures.regions import region_shares
from fraglab.engine.figures.standard import make_figure
from fraglab.engine.report import figures as report_figures
from fraglab.engine.report.build import compute_items
from fraglab.engine.report.tables import md_critical, md_tau, md_velocity
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

V0S = (0.1, 0.15, 0.2, 0.25, 0.3, 0.5)
ONE = 0.22  # the one-realisation point
FEW = AnalysisOptions(n_boot=20, n_gof=0, classes=False, regions=None)


def _points(with_one: bool):
    pts = [synthetic_point(3, v, 3, L=10, seed=k) for k, v in enumerate(V0S)]
    return pts + ([synthetic_point(3, ONE, 1, L=10, seed=9)] if with_one else [])


class _Pooled:
    """What compute_items reads of the pooling (engine.report.pooling.Pooled)."""

    def __init__(self, points):
        self.points, self.files, self.duplicates_by_file = points, [], {}


@pytest.fixture(scope="module")
def small():
    pts = _points(with_one=True)
    summ = sweep_summary(pts, FEW.replace(collapse_boot=5))
    return pts, summ, compute_items(_Pooled(pts), summ)


def test_v_c_s_missing_statistical_error_says_why(small):
    _, summ, items = small
    (t,) = summ["thickness"]
    assert t["interior"] and t["v_c_err_stat"] is None and t["v_c_err_grid"] > 0
    why = f"the bootstrap over realisations needs two at every v0: v0 = {ONE:g} c has one"
    assert t["v_c_err_stat_reason"] == why
    assert f"not determined ({why}), {t['v_c_err_grid']:.2g}" in md_critical(items["1"])
    line = next(ln for ln in format_table(summ, {}).splitlines() if ln.startswith("  H = 3: v_c"))
    assert line.endswith(f"; stat not determined: {why})")  # fraglab analyze


def test_gamma_s_error_says_how_it_was_found(small):
    """No bootstrap with a one-realisation point: gamma's error is the cost's half-width, and the
    table says so and why (it said "± 0.016 (0 resamples)")."""
    _, _, items = small
    (e,) = items["5"]["by_H"]
    fitted = [g for g in e["classes"].values() if g["gamma"] is not None]
    assert fitted and all(g["n_boot"] == 0 for g in fitted)
    table = md_velocity(items["5"])
    assert "resamples)" not in table
    assert table.count(f"cost rise by 10 % above the minimum; no bootstrap: v0 = {ONE:g} c has one realisation") == len(
        fitted
    )
    # and fraglab analyze says it too, on each fitted class's line
    lines = [ln for ln in format_table(small[1], {}).splitlines() if "velocity collapse" in ln and "gamma =" in ln]
    assert len(lines) == len(fitted) and all(f"no bootstrap: v0 = {ONE:g} c has one realisation" in ln for ln in lines)


def test_the_collapse_figure_quotes_analyze_s_gamma():
    """``fraglab plot --kind collapse`` and ``fraglab analyze`` (sweep_summary with its defaults) on one
    file: the same v0, the same gamma and the same bootstrap error per class."""
    pts = _points(with_one=False)
    (e,) = sweep_summary(pts, FEW)["velocity_collapse"]
    fig = make_figure("collapse", pts)
    titles = {ax.get_title().split(":")[0]: ax.get_title() for ax in fig.axes}
    fitted = {c: g for c, g in e["classes"].items() if g["gamma"] is not None}
    assert fitted and all(g["n_boot"] > 1 for g in fitted.values())
    for cls, g in fitted.items():
        assert f"γ = {style.pm(g['gamma'], g['gamma_err'])}\n" in titles[cls], (cls, titles[cls])
        assert f"bootstrap over realisations, {g['n_boot']} resamples" in titles[cls].replace("\n", " ")
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert legend[: len(e["v0"])] == [f"v0/c = {v:.3g}" for v in e["v0"]]


def _split(r_d, shares):
    regions = [{"name": f"r{j}", "fragment_share": s, "mass_share_without_largest": s} for j, s in enumerate(shares)]
    return {"destroyed_zone": {"r_d": r_d}, "regions": regions}


def test_a_destroyed_zone_not_determined_gets_no_share():
    """r_d not determined: the point's one region holds every fragment; the shares panel drew it as
    the destroyed zone's share, a spike to 1.0.  Now that v0 has no share and the legend names it;
    r_d = 0 is an empty zone (share 0)."""
    fig = Figure()
    ax = fig.subplots()
    region_shares(ax, [(0.1, _split(3.0, [0.4, 0.6])), (0.2, _split(None, [1.0])), (0.3, _split(0.0, [1.0]))])
    zone, outside = ax.lines[0], ax.lines[2]  # fragments' shares of the zone and of the rest
    assert zone.get_label() == "destroyed zone: fragments" and outside.get_label() == "outside it: fragments"
    np.testing.assert_array_equal(zone.get_ydata(), [0.4, np.nan, 0.0])
    np.testing.assert_array_equal(outside.get_ydata(), [0.6, np.nan, 1.0])
    assert "r_d not determined (no share) at v0/c = 0.2" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_no_tau_is_said_in_words_not_drawn(small, tmp_path):
    _, _, items = small
    it3 = dict(items["3"], tau_v0=[dict(r, verdict={"kind": "curved"}) for r in items["3"]["tau_v0"]])
    assert report_figures.fig_tau_v0(it3, tmp_path) is None and not (tmp_path / "tau_v0.png").exists()
    assert "No verdict quotes a τ at any point, so τ(v0) has no figure." in md_tau(it3)


def test_the_v_c_panel_has_an_error_bar_clear_of_its_legend(small, tmp_path, monkeypatch):
    """v_c with a one-realisation point: the total error is not determined, so the bar is the
    grid cell's part (the legend says so), and the legend does not cover the point."""
    pts, summ, items = small
    drawn = []
    monkeypatch.setattr(report_figures, "_save", lambda fig, out_dir, name: drawn.append(fig) or name)
    report_figures.fig_critical(pts, items["1"], tmp_path)
    bx = drawn[0].axes[1]
    (t,) = summ["thickness"]
    bars = [c for c in bx.containers if c.get_label().startswith("v_c(H)")]
    (bar,) = bars
    (seg,) = bar.lines[2][0].get_segments()
    assert seg[1][1] - seg[0][1] == pytest.approx(2 * t["v_c_err_grid"])
    assert "the bar is the grid cell's part only" in bar.get_label()
    r = FigureCanvasAgg(drawn[0]).get_renderer()
    drawn[0].draw(r)
    point = bx.transData.transform((t["H"], t["v_c"]))
    assert not bx.get_legend().get_window_extent(r).contains(*point)
