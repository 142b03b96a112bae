"""Critical velocity: maximum of <M2/M1>(v0) by a parabola through 3-5 points (docs/model.md 10.2)."""
import numpy as np
import pytest

from fraglab.engine.analysis import critical_velocity, parabola_peak


def test_parabola_vertex_exact():
    """y = 5 - 3 (v - 0.27)^2 on a grid: the least-squares parabola through the 5 points
    around the maximum is y itself, so the vertex v_c = 0.27 and the peak 5 are exact."""
    v = np.arange(0.1, 0.51, 0.05)
    pk = parabola_peak(v, 5 - 3 * (v - 0.27) ** 2)
    assert pk["v_c"] == pytest.approx(0.27, abs=1e-10)
    assert pk["peak"] == pytest.approx(5.0, abs=1e-10)
    assert len(pk["fit_points"]) == 5


def test_peak_at_grid_edge_is_flagged():
    """A monotone curve has no interior maximum: the grid maximum is returned and flagged."""
    v = np.linspace(0.1, 0.5, 5)
    out = critical_velocity(v, [np.full(4, x) + np.arange(4) * 1e-3 for x in v], n_boot=20)
    assert out["v_c"] == pytest.approx(0.5)
    assert not out["interior"]


def test_bootstrap_error_covers_the_true_peak():
    """Per-realisation ratios y_r(v) = f(v) (1 + 0.5 eps), f = 10 exp(-((v - 0.27)/0.2)^2),
    30 realisations per v0: over 40 seeded trials v_c lies within twice its bootstrap error of
    0.27 in most trials (the parabola's bias on this smooth peak is far below the error)."""
    rng = np.random.default_rng(21)
    v = np.arange(0.1, 0.51, 0.04)
    f = 10 * np.exp(-((v - 0.27) / 0.2) ** 2)
    hits, errs = 0, []
    for _ in range(40):
        ratios = [fv * (1 + 0.5 * rng.standard_normal(30)) for fv in f]
        out = critical_velocity(v, ratios, n_boot=200, seed=1)
        hits += abs(out["v_c"] - 0.27) < 2 * out["err"]
        errs.append(out["err"])
    assert hits >= 32
    assert 0.001 < np.median(errs) < 0.05
