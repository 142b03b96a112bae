"""Critical velocity: maximum of <M2/M1>(v0) by a parabola through 3-5 points, and v_split,
where <m_max/M_tot> falls through 1/2 (docs/model.md 10.2)."""

import numpy as np
import pytest
from fraglab.engine.analysis import critical_velocity, first_crossing, parabola_peak, split_velocity
from fraglab.engine.analysis.options import AnalysisOptions


def test_parabola_vertex_exact():
    """y = 5 - 3 (v - 0.27)^2 on a grid: the least-squares parabola through the 5 points
    around the maximum is y itself, so the vertex v_c = 0.27 and the peak 5 are exact."""
    v = np.arange(0.1, 0.51, 0.05)
    pk = parabola_peak(v, 5 - 3 * (v - 0.27) ** 2)
    assert pk["v_c"] == pytest.approx(0.27, abs=1e-10)
    assert pk["peak"] == pytest.approx(5.0, abs=1e-10)
    assert len(pk["fit_points"]) == 5


def test_peak_at_grid_edge_places_no_v_c():
    """A monotone curve has no interior maximum: no v_c (NaN, no error at all: the bootstrap of an
    edge gave "± 2.8e-17"), and the reason names the edge; the helper still flags the grid maximum."""
    v = np.linspace(0.1, 0.5, 5)
    out = critical_velocity(v, [np.full(4, x) + np.arange(4) * 1e-3 for x in v], AnalysisOptions(n_boot=20))
    assert np.isnan(out["v_c"]) and not out["interior"]
    assert all(np.isnan(out[k]) for k in ("err", "err_stat", "err_grid"))
    assert "highest v0 of the grid (0.5 c): not a peak" in out["reason"] and out["err_stat_reason"] == out["reason"]
    assert parabola_peak(v, v)["v_c"] == pytest.approx(0.5) and parabola_peak(v, v)["cell"] is None
    low = critical_velocity(v, [np.full(4, 1 - x) for x in v], AnalysisOptions(n_boot=0))
    assert "lowest v0" in low["reason"] and np.isnan(low["v_c"])


@pytest.mark.parametrize(
    "v0s,ratios,words",
    [
        ([0.3], [np.ones(3)], "one v0 (0.3 c): a peak needs a lower and a higher v0"),
        ([0.1, 0.2, 0.3], [np.ones(3), np.array([]), np.ones(3)], "v0 = 0.2 c without a finite <M2/M1>"),
    ],
)
def test_no_v_c_without_a_grid_around_it(v0s, ratios, words):
    out = critical_velocity(v0s, ratios, AnalysisOptions(n_boot=10))
    assert np.isnan(out["v_c"]) and not out["interior"] and out["reason"] == words


def test_a_missing_bootstrap_error_says_why():
    """One v0 with a single realisation: the peak is placed (interior), its grid error stands,
    the statistical one is missing with its reason, and the total is missing too."""
    v = np.array([0.1, 0.2, 0.3, 0.4])
    ratios = [np.array([1.0, 1.1]), np.array([5.0]), np.array([3.0, 3.2]), np.array([1.0, 0.9])]
    out = critical_velocity(v, ratios, AnalysisOptions(n_boot=50))
    assert out["interior"] and 0.15 <= out["v_c"] <= 0.25 and out["reason"] is None
    assert np.isnan(out["err_stat"]) and np.isnan(out["err"]) and out["err_grid"] > 0
    assert out["err_stat_reason"] == "the bootstrap over realisations needs two at every v0: v0 = 0.2 c has one"
    assert (
        critical_velocity(v, ratios, AnalysisOptions(n_boot=0))["err_stat_reason"]
        == "no bootstrap asked for (n_boot = 0)"
    )


def test_bootstrap_error_covers_the_true_peak():
    """Per-realisation ratios y_r(v) = f(v) (1 + 0.5 eps), f = 10 exp(-((v - 0.27)/0.2)^2),
    30 realisations per v0: over 40 seeded trials v_c lies within twice its bootstrap error of
    0.27 in most trials (the parabola's bias on this smooth peak is far below the error)."""
    rng = np.random.default_rng(21)
    v = np.arange(0.1, 0.51, 0.04)
    f = 10 * np.exp(-(((v - 0.27) / 0.2) ** 2))
    hits, errs = 0, []
    for _ in range(40):
        ratios = [fv * (1 + 0.5 * rng.standard_normal(30)) for fv in f]
        out = critical_velocity(v, ratios, AnalysisOptions(n_boot=200, seed=1))
        hits += abs(out["v_c"] - 0.27) < 2 * out["err"]
        errs.append(out["err"])
    assert hits >= 32
    assert 0.001 < np.median(errs) < 0.05


def test_coarse_uneven_grid_keeps_v_c_at_the_maximum():
    """f(v) = 300 (v / 0.23) exp(1 - v / 0.23) has its maximum at v = 0.23 exactly (f' = 0
    there) and a long tail above it.  On the coarse, uneven grid 0.05, 0.25, 0.4, 0.7, 1 the
    5-point parabola's vertex lies near 0.5 (far outside the grid maximum's cell); v_c must
    stay in the cell [0.15, 0.325] of the grid maximum 0.25, with an error of at least the
    cell's w / sqrt(12) and the true 0.23 within two errors."""
    v = np.array([0.05, 0.25, 0.4, 0.7, 1.0])
    f = 300 * (v / 0.23) * np.exp(1 - v / 0.23)
    c2, c1, _ = np.polyfit(v, f, 2)
    assert -c1 / (2 * c2) > 0.325  # the old estimate's failure on this grid
    rng = np.random.default_rng(3)
    out = critical_velocity(
        v, [fv * (1 + 0.3 * rng.standard_normal(10)) for fv in f], AnalysisOptions(n_boot=300, seed=2)
    )
    assert out["interior"] and out["cell"] == pytest.approx([0.15, 0.325])
    assert 0.15 <= out["v_c"] <= 0.325
    assert out["err_grid"] == pytest.approx(0.175 / np.sqrt(12))
    assert out["err"] >= out["err_grid"] and out["err"] >= out["err_stat"]
    assert abs(out["v_c"] - 0.23) < 2 * out["err"]


def test_three_point_vertex_lies_between_the_midpoints():
    """For any three points with the middle one the largest, the interpolating parabola's
    vertex lies between the midpoints (divided differences, module docstring): checked on
    random uneven triples, each the whole grid so only the 3-point rule applies."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        v = np.sort(rng.uniform(0, 1, 3))
        y = rng.uniform(0, 1, 3)
        y[1] = y.max() + rng.uniform(1e-6, 1)
        pk = parabola_peak(v, y)
        assert pk["method"] == "parabola through 3 points"
        assert 0.5 * (v[0] + v[1]) <= pk["v_c"] <= 0.5 * (v[1] + v[2])
        assert pk["peak"] >= y[1] - 1e-12


def test_first_crossing_is_exact_on_a_straight_line():
    """y = 1 - v / (2 v*) falls through 1/2 at v = v* = 0.33; linear interpolation between the
    bracketing grid points 0.3 and 0.4 is exact for a straight line."""
    v = np.round(np.arange(0.1, 1.01, 0.1), 10)
    x, cell = first_crossing(v, 1 - v / (2 * 0.33), 0.5)
    assert x == pytest.approx(0.33, abs=1e-12)
    assert cell == pytest.approx([0.3, 0.4])


def test_no_crossing_inside_the_grid():
    """A curve that stays above 1/2, or one that starts below it, has no v_split."""
    v = np.linspace(0.1, 1.0, 10)
    assert np.isnan(first_crossing(v, 0.9 - 0.3 * v, 0.5)[0])
    x, cell = first_crossing(v, 0.45 - 0.3 * v, 0.5)
    assert np.isnan(x) and cell is None
    out = split_velocity(v, [np.full(5, 0.9 - 0.3 * x) + 0.01 * np.arange(5) for x in v], AnalysisOptions(n_boot=50))
    assert np.isnan(out["v_split"]) and out["cell"] is None


def test_split_velocity_bootstrap_error_matches_the_delta_method():
    """Per-realisation fractions y_r(v) = 1 - v/(2 v*) + 0.1 eps, 40 a point, v* = 0.33.  With
    x = v_a + dv (y_a - 1/2)/(y_a - y_b) of the sample means, first-order propagation gives
    sigma_x^2 = (dv (1/2 - y_b)/(y_a - y_b)^2 s_a)^2 + (dv (y_a - 1/2)/(y_a - y_b)^2 s_b)^2,
    s the standard error of each mean (ddof = 0, as the bootstrap sees it); the bootstrap
    error agrees with it to 15 %, and v_split lies within 3 sigma of 0.33."""
    rng = np.random.default_rng(5)
    v = np.round(np.arange(0.1, 1.01, 0.1), 10)
    fr = [1 - x / 0.66 + 0.1 * rng.standard_normal(40) for x in v]
    out = split_velocity(v, fr, AnalysisOptions(n_boot=4000, seed=2))
    a, b = 2, 3  # v = 0.3 and 0.4 bracket the crossing
    ya, yb = fr[a].mean(), fr[b].mean()
    sa, sb = fr[a].std() / np.sqrt(40), fr[b].std() / np.sqrt(40)
    d = (ya - yb) ** 2
    sigma = np.hypot(0.1 * (0.5 - yb) / d * sa, 0.1 * (ya - 0.5) / d * sb)
    assert out["cell"] == pytest.approx([0.3, 0.4])
    assert out["err"] == pytest.approx(sigma, rel=0.15)
    assert abs(out["v_split"] - 0.33) < 3 * sigma
    assert out["boot_without_crossing"] == 0.0
