"""Power-law exponent tau (docs/model.md 10.5; Clauset, Shalizi & Newman, SIAM Rev. 51, 661, 2009)."""

import warnings
import zlib

import numpy as np
import pytest
from fraglab.engine.analysis import (
    PointData,
    fit_tau_ls,
    mle_continuous,
    mle_discrete,
    mle_truncated,
    point_massdist,
    select_lower_bound_discrete,
    tau_mle_continuous,
    tau_mle_discrete,
)

powerlaw = pytest.importorskip("powerlaw")


def _continuous(rng, n, tau, xmin=1.0, xstar=None):
    """Pareto samples x >= xmin with density ~ x^-tau (inverse CDF x = xmin u^(-1/(tau-1)));
    with xstar, thinned by exp(-x/xstar) (rejection), i.e. density ~ x^-tau exp(-x/xstar)."""
    out = []
    while sum(o.size for o in out) < n:
        x = xmin * (1 - rng.random(2 * n)) ** (-1 / (tau - 1))
        if xstar is not None:
            x = x[rng.random(x.size) < np.exp(-x / xstar)]
        out.append(x)
    return np.concatenate(out)[:n]


def _discrete(rng, n, tau, smax=10000, sstar=None):
    """Exact samples of P(s) ~ s^-tau (times exp(-s/sstar)) on s = 1..smax."""
    s = np.arange(1, smax + 1)
    w = s ** (-float(tau)) * (np.exp(-s / sstar) if sstar else 1.0)
    return rng.choice(s, size=n, p=w / w.sum())


def _realisations(samples, R):
    return np.arange(0, samples.size + 1, samples.size // R)[: R + 1]


@pytest.mark.parametrize(
    "kind,tau,cut",
    [("continuous", 2.0, None), ("continuous", 1.6, 1e4), ("discrete", 1.8, None), ("discrete", 2.2, 2e4)],
)
def test_mle_recovers_tau_within_reported_error(kind, tau, cut):
    """In 60 seeded trials of 20 realisations each, the truncated MLE on the window
    [1, 100] (continuous) or s in [1, 200] (discrete) lies within its bootstrap-over-
    realisations error of the true tau in about 68 % of the trials (at least 50 %) and
    within twice the error in about 95 % (at least 85 %).  The cutoff x* (s*) is 100 times
    above the window, so its bias (local slope tau + x/x*) is far below the error."""
    rng = np.random.default_rng(zlib.crc32(f"{kind}{tau}".encode()))
    within1 = within2 = 0
    trials = 60
    ratios = []
    for _ in range(trials):
        if kind == "continuous":
            x = _continuous(rng, 4000, tau, xstar=cut)
            fit = tau_mle_continuous(x, _realisations(x, 20), lo=1.0, hi=100.0, n_boot=200, seed=1)
        else:
            x = _discrete(rng, 4000, tau, sstar=cut)
            fit = tau_mle_discrete(x, _realisations(x, 20), s_lo=1, s_hi=200, n_boot=200, seed=1)
        d = abs(fit["tau"] - tau)
        within1 += d < fit["err"]
        within2 += d < 2 * fit["err"]
        ratios.append(fit["err"] / fit["err_fisher"])
    assert within1 / trials >= 0.5
    assert within2 / trials >= 0.85
    # for independent realisations the bootstrap error estimates the Fisher error; one
    # bootstrap over 20 clusters scatters by ~1/sqrt(2*19) = 16 %, the mean of 60 by ~2 %
    assert np.mean(ratios) == pytest.approx(1.0, abs=0.1)


def test_continuous_closed_form_matches_powerlaw_package():
    """tau = 1 + n / sum ln(x/xmin), error (tau-1)/sqrt(n) (CSN eqs. 3.1, 3.2) equal
    powerlaw.Fit(xmin=...) to round-off."""
    rng = np.random.default_rng(11)
    x = _continuous(rng, 5000, 2.3, xmin=2.0)
    ours = mle_continuous(x, 2.0)
    fit = powerlaw.Fit(x, xmin=2.0, verbose=False)
    assert ours["tau"] == pytest.approx(fit.power_law.alpha, rel=1e-10)
    assert ours["err_fisher"] == pytest.approx(fit.power_law.standard_err, rel=1e-10)


def test_truncated_mle_matches_powerlaw_package():
    """Truncated continuous MLE on [1, 50] equals powerlaw's numerical likelihood maximum
    (Power_Law with xmax, force_numerical_fit) within a small fraction of the error."""
    rng = np.random.default_rng(12)
    x = _continuous(rng, 5000, 1.5)
    ours = mle_truncated(x, 1.0, 50.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pl = powerlaw.Power_Law(xmin=1.0, xmax=50.0, data=x, discrete=False, force_numerical_fit=True, verbose=False)
    assert abs(ours["tau"] - pl.alpha) < 0.05 * ours["err_fisher"]


def test_discrete_mle_matches_powerlaw_package():
    """Discrete truncated MLE, P(s) = s^-tau / sum_{s=a}^{b} s^-tau on [2, 300], equals
    powerlaw.Power_Law(discrete=True, xmin=2, xmax=300) within a small fraction of the error;
    the untruncated discrete MLE (b = infinity, Hurwitz zeta normaliser) too."""
    rng = np.random.default_rng(13)
    s = _discrete(rng, 20000, 1.9, smax=100000)
    ours = mle_discrete(s, 2, 300)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pl = powerlaw.Power_Law(xmin=2, xmax=300, data=s, discrete=True, verbose=False)
        pl_inf = powerlaw.Power_Law(xmin=3, data=s, discrete=True, estimate_discrete=False, verbose=False)
    assert abs(ours["tau"] - pl.alpha) < 0.05 * ours["err_fisher"]
    ours_inf = mle_discrete(s, 3, None)
    assert abs(ours_inf["tau"] - pl_inf.alpha) < 0.05 * ours_inf["err_fisher"]


def test_ks_selects_the_lower_bound():
    """Data flat below s0 = 6 and a power law tau = 2 above (CSN's test case in spirit): the
    KS-selected lower bound is near s0, tau is recovered, and powerlaw's own xmin search on
    the same data agrees within the error."""
    rng = np.random.default_rng(14)
    tail = _discrete(rng, 6000, 2.0, smax=20000)
    tail = tail[tail >= 6]
    head = rng.integers(1, 6, size=int(0.4 * tail.size))
    s = np.concatenate([head, tail])
    best = select_lower_bound_discrete(s, 1000)
    assert 5 <= best["s_lo"] <= 9
    assert best["tau"] == pytest.approx(2.0, abs=3 * best["err_fisher"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = powerlaw.Fit(s, discrete=True, xmax=1000, verbose=False)
    assert abs(fit.power_law.xmin - best["s_lo"]) <= 3
    assert abs(fit.power_law.alpha - best["tau"]) < 2 * best["err_fisher"]


def test_auto_window_continuous_reports_window():
    """tau_mle_continuous with lo='auto' reports the chosen window, KS distance and errors."""
    rng = np.random.default_rng(15)
    x = np.concatenate([rng.uniform(0.1, 1.0, 2000), _continuous(rng, 8000, 2.0)])
    rng.shuffle(x)
    fit = tau_mle_continuous(x, _realisations(x, 20), lo="auto", hi=1000.0, n_boot=200)
    assert 0.7 <= fit["lo"] <= 1.6 and fit["hi"] == 1000.0
    assert fit["tau"] == pytest.approx(2.0, abs=3 * fit["err"])
    assert {"tau", "err", "err_fisher", "lo", "hi", "n_tail", "ks", "method"} <= set(fit)


def test_least_squares_on_log_binned_density():
    """WLS of ln p on ln m (weights n_k) over a window inside a pure power law recovers tau
    within 3 bootstrap errors; the reported window is the one asked for."""
    rng = np.random.default_rng(16)
    R = 40
    masses = [_discrete(rng, 2000, 1.7, smax=5000) * 1.0 for _ in range(R)]
    p = PointData.from_arrays(3, 0.3, masses, total_mass=5000.0, mean_particle_mass=1.0)
    md = point_massdist(p)
    fit = fit_tau_ls(md, 4.5 / 5000, 500 / 5000, n_boot=300)
    assert fit["tau"] == pytest.approx(1.7, abs=3 * fit["err"])
    assert fit["lo"] == pytest.approx(4.5 / 5000) and fit["hi"] == pytest.approx(0.1)
    assert fit["n_bins"] >= 10
    # the bin average of s^-tau over a log bin biases the slope only at second order
    assert fit["err"] < 0.05


def test_mle_needs_enough_data():
    """Too few fragments in the window: no fit (None) rather than a number."""
    s = np.array([1, 2, 3, 1, 1])
    assert tau_mle_discrete(s, np.array([0, 5]), s_lo=1, s_hi=100, n_min=50) is None
