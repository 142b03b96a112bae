"""The paired comparison of two variants on the same seeds (engine/analysis/paired.py) on
synthetic points whose differences are known."""

from __future__ import annotations

import numpy as np
import pytest
from fraglab.engine.analysis.paired import paired_comparison
from fraglab.engine.analysis.point import PointData


def point(masses, seeds, n_broken, n_beams=100, total_mass=None):
    p = PointData.from_arrays(3.0, 0.2, masses, mean_particle_mass=1.0, total_mass=total_mass)
    p.realisations["seed"][:] = seeds
    p.realisations["n_broken"][:] = n_broken
    p.realisations["n_beams"][:] = n_beams
    return p


def plate(r: int, largest: float) -> list[float]:
    """A realisation of M_tot = 100: the largest fragment, then 10 fragments sharing the rest
    unequally (r shifts them, so that no two realisations are alike)."""
    w = np.arange(1, 11) + 0.1 * r
    return [largest, *((100.0 - largest) * w / w.sum())]


def test_the_same_runs_are_the_same():
    masses = [plate(r, 50.0) for r in range(12)]
    ref = point(masses, np.arange(12), np.arange(12) + 5)
    out = paired_comparison(ref, ref)
    assert out["n_pairs"] == 12 and out["same"] and out["rejected"] == []
    for o in out["observables"].values():
        assert o["diff"] == 0.0 and o["p"] == 1.0 and o["mean_ref"] == o["mean_test"]
    assert out["ks_statistic"] == 0.0 and out["ks_p"] == 1.0 and out["equivalent"]


def test_a_known_shift_is_found_and_measured():
    """m_max/M_tot larger by exactly 0.1 in every pair: the mean difference is 0.1 and its CI
    has zero width.  Broken beams larger by (r + 1)/100 in pair r: all n differences positive
    and distinct, so the exact two-sided Wilcoxon signed-rank p is 2 / 2^n (the one arrangement
    of signs with W- = 0, and its mirror, of the 2^n equally likely under H0; Wilcoxon 1945)."""
    n = 10
    ref = point([plate(r, 50.0) for r in range(n)], np.arange(n), np.full(n, 10))
    test = point([plate(r, 60.0) for r in range(n)], np.arange(n), 10 + np.arange(1, n + 1))
    out = paired_comparison(ref, test)
    lf = out["observables"]["largest_fraction"]
    assert lf["diff"] == pytest.approx(0.1, abs=1e-12) and lf["ci95"] == pytest.approx((0.1, 0.1), abs=1e-12)
    assert lf["mean_ref"] == pytest.approx(0.5) and lf["mean_test"] == pytest.approx(0.6)
    bf = out["observables"]["broken_fraction"]
    assert bf["diff"] == pytest.approx(np.mean(np.arange(1, n + 1)) / 100)
    assert bf["p"] == pytest.approx(2.0 / 2**n, rel=1e-9)
    assert out["observables"]["n_fragments"]["p"] == 1.0  # 11 fragments in both
    assert not out["same"] and {"largest_fraction", "broken_fraction"} <= set(out["rejected"])
    # a 20 % shift is outside a 5 % margin, inside a 30 % one; 11 fragments in both: equivalent
    assert lf["equivalent"] is False and out["observables"]["n_fragments"]["equivalent"] is True
    assert paired_comparison(ref, test, margin=0.3)["observables"]["largest_fraction"]["equivalent"] is True


def test_pairs_are_matched_by_seed():
    """The test's realisations in another order, one seed the reference lacks: the same pairs."""
    n = 10
    ref = point([plate(r, 50.0) for r in range(n)], np.arange(n), np.full(n, 10))
    order = np.r_[np.arange(n)[::-1], n]
    test = point([plate(int(r), 60.0) for r in order], order, 10 + order + 1)
    out = paired_comparison(ref, test)
    assert out["n_pairs"] == n
    assert out["observables"]["broken_fraction"]["p"] == pytest.approx(2.0 / 2**n, rel=1e-9)
    assert out["observables"]["largest_fraction"]["diff"] == pytest.approx(0.1, abs=1e-12)


def test_the_fragment_masses_are_compared_without_the_largest():
    """Equal largest fragments and M_tot, the others twice as heavy (in [0.2, 0.4] against
    [0.1, 0.2]): the KS distance of two samples whose supports do not overlap is 1, and of the
    2^8 swaps of the 8 pairs only the observed one and its mirror reach it, so the paired
    permutation p-value is 2 / 2^8 (estimated from 999 random swaps)."""
    rng = np.random.default_rng(3)
    small = [rng.uniform(0.1, 0.2, 40) for _ in range(8)]
    ref = point([[50.0, *m] for m in small], np.arange(8), np.full(8, 10), total_mass=100.0)
    test = point([[50.0, *(m * 2.0)] for m in small], np.arange(8), np.full(8, 10), total_mass=100.0)
    out = paired_comparison(ref, test)
    assert out["ks_statistic"] == 1.0 and out["ks_p"] == pytest.approx(2 / 2**8, abs=0.006)
    assert "p(m)" in out["rejected"] and not out["same"]


def test_too_few_finite_pairs_are_inconclusive():
    """No beams in the plates: the broken share is undefined, so no verdict is given."""
    ref = point([plate(r, 50.0) for r in range(4)], np.arange(4), np.zeros(4), n_beams=0)
    out = paired_comparison(ref, ref)
    bf = out["observables"]["broken_fraction"]
    assert bf["n"] == 0 and np.isnan(bf["p"]) and bf["equivalent"] is None
    assert out["same"] is None and out["equivalent"] is None


def test_bad_input_is_refused():
    ref = point([plate(0, 50.0), plate(1, 50.0)], [1, 2], [3, 4])
    other = point([plate(0, 50.0), plate(1, 50.0)], [2, 3], [3, 4])
    with pytest.raises(ValueError, match="1 seed"):
        paired_comparison(ref, other)
    with pytest.raises(ValueError, match="alpha"):
        paired_comparison(ref, ref, alpha=1.5)
