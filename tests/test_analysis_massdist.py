"""Log-binned p(m) and its partial distributions (docs/model.md 10.4, 10.6)."""

import time

import numpy as np
import pytest
from fraglab.engine.analysis import PointData, bin_edges, class_mass_fractions, point_massdist
from fraglab.engine.analysis.synthetic import synthetic_point


def _random_point(seed=0, R=50):
    rng = np.random.default_rng(seed)
    masses, classes = [], []
    for _ in range(R):
        s = np.minimum(rng.zipf(1.9, size=rng.integers(5, 300)), 2000)
        masses.append(s * 1.0 * (1 + 0.02 * rng.standard_normal(s.size)))
        classes.append(rng.integers(0, 3, size=s.size))
    return PointData.from_arrays(3, 0.3, masses, classes=classes, total_mass=5000.0, mean_particle_mass=1.0)


def test_whole_distribution_integrates_to_one():
    """sum_k p_k (e_{k+1} - e_k) = 1: p_k = n_k / (N_total dm_k) over all fragments."""
    md = point_massdist(_random_point())
    assert np.sum(md.p["all"] * md.bin_widths) == pytest.approx(1.0, rel=1e-12)
    assert md.counts["all"].sum() == md.n_fragments


def test_partial_distributions_are_fractions_and_add_up():
    """Partial p_X use the same N_total (docs/model.md 10.6 item 6): integral of p_X = fraction of class X,
    and p_bulk + p_surface + p_spanning = p."""
    p = _random_point(1)
    md = point_massdist(p)
    total = 0.0
    for c, name in enumerate(("bulk", "surface", "spanning")):
        frac = np.mean(p.fragment_class == c)
        integral = np.sum(md.p[name] * md.bin_widths)
        assert integral == pytest.approx(frac, rel=1e-12)
        total += integral
    assert total == pytest.approx(1.0)
    np.testing.assert_allclose(md.p["bulk"] + md.p["surface"] + md.p["spanning"], md.p["all"], rtol=1e-12)


def test_small_sizes_get_integer_bins():
    """With m_p / M_tot = 1/1000 the first 10 bins are centred on s = 1..10 particles with
    edges (s +- 1/2) m_p / M_tot; above, edges grow by b = 10^0.1."""
    e = bin_edges(1e-3, 1.0, particle_fraction=1e-3)
    np.testing.assert_allclose(e[:11], (np.arange(1, 12) - 0.5) * 1e-3)
    ratios = e[12:] / e[11:-1]
    np.testing.assert_allclose(ratios, 10**0.1)
    assert e[-1] >= 1.0
    # fragments of s = 1..10 particles (masses +-7.5 %) each land in their own bin
    s = np.arange(1, 11)
    mu = s * 1e-3 * (1 + 0.075 * np.where(s % 2, 1, -1) / np.sqrt(s))
    k = np.searchsorted(e, mu, side="right") - 1
    np.testing.assert_array_equal(k, s - 1)


def test_density_of_a_continuous_power_law():
    """For mu = m/M_tot Pareto-distributed above mu0 with exponent tau, the density is
    p(mu) = (tau - 1) mu0^(tau-1) mu^-tau; the log-binned estimate agrees within Poisson errors
    once the bin average is accounted for (exact bin integral / width)."""
    rng = np.random.default_rng(5)
    tau, mu0 = 2.0, 1e-4
    mu = mu0 * (1 - rng.random(200000)) ** (-1 / (tau - 1))
    mu = mu[mu <= 1.0]
    p = PointData.from_arrays(3, 0.3, [mu], total_mass=1.0)
    md = point_massdist(p)
    e = md.bin_edges
    # expected counts per bin: N_total_raw * (F(e1) - F(e0)), F the Pareto CDF, truncated to <= 1
    F = lambda x: 1 - (np.maximum(x, mu0) / mu0) ** (1 - tau)
    expected = (F(e[1:]) - F(e[:-1])) / F(1.0) * mu.size
    ok = expected > 100
    z = (md.counts["all"][ok] - expected[ok]) / np.sqrt(expected[ok])
    assert np.all(np.abs(z) < 4.5)
    assert ok.sum() >= 20


def test_class_mass_fractions_sum_to_one():
    """Mass fractions by class (docs/model.md 10.6 item 7) add up to 1 when M_tot = sum of masses."""
    p = synthetic_point(3, 0.3, 10, L=12)
    f = class_mass_fractions(p)
    assert sum(f.values()) == pytest.approx(1.0)


def test_million_fragments_in_seconds():
    """Binning 1e6 fragments of 2000 realisations takes well under a few seconds."""
    rng = np.random.default_rng(0)
    R, n = 2000, 500
    s = np.minimum(rng.zipf(1.8, size=R * n), 3000)
    masses = np.split(s * 1.0, R)
    p = PointData.from_arrays(3, 0.3, masses, total_mass=3000.0, mean_particle_mass=1.0)
    t = time.perf_counter()
    md = point_massdist(p)
    dt = time.perf_counter() - t
    assert md.n_fragments == R * n
    assert dt < 5.0


def test_reclassify_with_another_tolerance():
    """Boxes in a sample box [0,10]x[0,10]x[0,3] (docs/model.md 10.6, axis-spanning rule):
    a box [4,5]x[4,5]x[1,2] is bulk for any delta < 1; [0.1,2]x[4,5]x[1,2] touches x = 0
    within 0.2 (surface); [0.3,2]x... is bulk at delta 0.2 and surface at 0.5;
    [0.1,9.9]x[4,5]x[1,2] spans x; [4,5]x[4,5]x[0.1,2.6] spans z only at delta 0.5."""
    from fraglab.engine.analysis.massdist import class_fractions_vs_delta, reclassify

    boxes = np.array(
        [
            [4, 5, 4, 5, 1, 2],
            [0.1, 2, 4, 5, 1, 2],
            [0.3, 2, 4, 5, 1, 2],
            [0.1, 9.9, 4, 5, 1, 2],
            [4, 5, 4, 5, 0.1, 2.6],
        ],
        float,
    )
    p = PointData.from_arrays(3, 0.3, [np.array([5.0, 4, 3, 2, 1])], mean_particle_mass=1.0)
    p.fragment_bbox = boxes
    p.sample_bbox = np.array([[0, 10, 0, 10, 0, 3]], float)
    np.testing.assert_array_equal(reclassify(p, 0.2), [0, 1, 0, 2, 1])
    np.testing.assert_array_equal(reclassify(p, 0.5), [0, 1, 1, 2, 2])
    f = class_fractions_vs_delta(p)
    assert f["0.2"]["number"] == {"bulk": 0.4, "surface": 0.4, "spanning": 0.2}
    assert f["0.5"]["mass"]["spanning"] == pytest.approx(3 / 15)
