"""Moments M_k with the largest fragment removed (docs/model.md 10.2), on hand-computed cases."""

import numpy as np
import pytest
from fraglab.engine.analysis import PointData, mean_stderr, point_moments, realisation_moments


def test_moments_hand_computed():
    """Realisation A: masses 5, 3, 2 -> M1 = 3 + 2 = 5, M2 = 9 + 4 = 13, M2/M1 = 2.6.
    Realisation B: one fragment (7) -> M1 = M2 = 0 and M2/M1 := 0 (docs/model.md 10.2).
    Realisation C: 4, 4, 1 (tie for the maximum, only one copy removed) -> M1 = 5, M2 = 17."""
    masses = np.array([5.0, 3.0, 2.0, 7.0, 4.0, 4.0, 1.0])
    offsets = np.array([0, 3, 4, 7])
    m = realisation_moments(masses, offsets)
    np.testing.assert_allclose(m["M1"], [5.0, 0.0, 5.0])
    np.testing.assert_allclose(m["M2"], [13.0, 0.0, 17.0])
    np.testing.assert_allclose(m["m_max"], [5.0, 7.0, 4.0])
    np.testing.assert_allclose(m["m_second"], [3.0, 0.0, 4.0])
    np.testing.assert_allclose(m["ratio"], [2.6, 0.0, 3.4])
    np.testing.assert_array_equal(m["n_fragments"], [3, 1, 3])


def test_moments_unsorted_and_empty_realisation():
    """Order within a realisation does not matter; an empty realisation gives zeros."""
    masses = np.array([2.0, 5.0, 3.0])
    m = realisation_moments(masses, np.array([0, 0, 3]))
    np.testing.assert_allclose(m["ratio"], [0.0, 13.0 / 5.0])
    np.testing.assert_array_equal(m["n_fragments"], [0, 3])


def test_moments_match_realisation_result_property():
    """The vectorised moments equal RealisationResult.m2_over_m1 realisation by realisation."""
    rng = np.random.default_rng(3)
    masses = [np.sort(rng.pareto(1.0, rng.integers(1, 40)) + 1)[::-1] for _ in range(30)]
    p = PointData.from_arrays(3, 0.2, masses, mean_particle_mass=1.0)
    m = realisation_moments(p.fragment_mass, p.realisation_offsets)
    for r, res in enumerate(p.to_results()):
        assert m["ratio"][r] == pytest.approx(res.m2_over_m1, rel=1e-12, abs=1e-300)


def test_point_moments_units_and_stderr():
    """<M2/M1> in m_p units is the raw ratio / m_p, in M_tot units the raw ratio / M_tot;
    the error is std(ddof=1)/sqrt(R).  Two realisations with ratios 2.6 and 3.4 (masses in
    units m_p = 0.5): mean 3.0, stderr 0.4/sqrt(2)*sqrt(2) = 0.4."""
    p = PointData.from_arrays(
        3, 0.2, [[5.0, 3.0, 2.0], [4.0, 4.0, 1.0]], total_mass=[10.0, 9.0], mean_particle_mass=0.5
    )
    s = point_moments(p)
    assert s["M2_over_M1"] == pytest.approx(3.0)
    assert s["M2_over_M1_err"] == pytest.approx(0.4)
    assert s["M2_over_M1_mp"] == pytest.approx(6.0)
    assert s["M2_over_M1_Mtot"] == pytest.approx((2.6 / 10 + 3.4 / 9) / 2)
    assert s["largest_fraction"] == pytest.approx((0.5 + 4 / 9) / 2)
    assert s["n_fragments"] == pytest.approx(3.0)


def test_mean_stderr():
    """mean and std(ddof=1)/sqrt(n); one value has no error."""
    assert mean_stderr(np.array([1.0, 3.0])) == pytest.approx((2.0, 1.0))
    m, e = mean_stderr(np.array([4.0]))
    assert m == 4.0 and np.isnan(e)
