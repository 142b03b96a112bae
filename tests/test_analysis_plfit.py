"""Power-law fits a referee would accept (issue 13): the KS window over s >= 2, the CSN
goodness of fit, Vuong's model comparison, the cut-off fit, the single-sphere
diagnostic and the MLE/LS agreement flag, on synthetic samples with known answers.

References: Clauset, Shalizi & Newman, SIAM Rev. 51, 661 (2009) ("CSN"); Vuong,
Econometrica 57, 307 (1989); Alstott, Bullmore & Plenz, PLoS ONE 9, e85777 (2014)
(the ``powerlaw`` package used for the cross-checks).
"""

import warnings
import zlib

import numpy as np
import pytest
from fraglab.engine.analysis.compare import DiscreteWindow, compare_discrete, vuong
from fraglab.engine.analysis.gof import gof_discrete
from fraglab.engine.analysis.options import AnalysisOptions
from fraglab.engine.analysis.synthetic import discrete_lognormal, discrete_power_law, sizes_point, with_debris
from fraglab.engine.analysis.tau import select_lower_bound_discrete, tau_mle_discrete
from fraglab.engine.analysis.taureport import singles_diagnostic, tau_report

powerlaw = pytest.importorskip("powerlaw")

#: recovered exponents printed by the tests (pytest -s) for the report
RECOVERED = {}


def _offsets(n, R):
    return np.linspace(0, n, R + 1).astype(np.int64)


@pytest.mark.parametrize("tau", [1.5, 2.0, 2.6])
def test_default_window_recovers_tau_with_coverage(tau):
    """Pure discrete power law P(s) ~ s^-tau on s = 1..5000; the default fit (s_lo by KS
    distance over s >= 2, CSN section 3.3; discrete MLE on [s_lo, 200], CSN eq. 3.5;
    error = bootstrap over 20 realisations with s_lo chosen again in each resample) in 30
    seeded draws: |tau_hat - tau| < 2 err in at least 25 of 30 draws (95 % expected; 25 is
    3 binomial sigma below) and < err in at least half (68 % expected)."""
    rng = np.random.default_rng(zlib.crc32(f"cover{tau}".encode()))
    trials, in1, in2, est, errs = 30, 0, 0, [], []
    for k in range(trials):
        s = discrete_power_law(rng, 12000, tau, s_max=2000)
        fit = tau_mle_discrete(s, _offsets(s.size, 20), s_lo="auto", s_hi=200, n_boot=100, seed=k)
        assert fit["s_min"] == 2 and fit["s_lo"] >= 2 and fit["s_lo_method"].startswith("KS")
        d = abs(fit["tau"] - tau)
        in1 += d < fit["err"]
        in2 += d < 2 * fit["err"]
        est.append(fit["tau"])
        errs.append(fit["err"])
    RECOVERED[f"pure tau={tau}"] = (float(np.mean(est)), float(np.std(est)), float(np.mean(errs)))
    print(
        f"tau = {tau}: mean tau_hat = {np.mean(est):.4f}, spread {np.std(est):.4f}, mean err "
        f"{np.mean(errs):.4f}, within 1 err {in1}/{trials}, within 2 err {in2}/{trials}"
    )
    assert in2 >= 25
    assert in1 / trials >= 0.5
    assert np.mean(est) == pytest.approx(tau, abs=3 * np.mean(errs) / np.sqrt(trials) + 0.005)


@pytest.fixture(scope="module")
def debris_point():
    """tau = 2.0 on s = 1..5000, 20 realisations of 2000 fragments, plus single spheres up
    to 80 % of all fragments; M_tot = 5000 m_p, so s_hi = 0.1 N = 500."""
    rng = np.random.default_rng(21)
    sizes = [with_debris(rng, discrete_power_law(rng, 2000, 2.0, s_max=5000), 0.8) for _ in range(20)]
    return sizes_point(sizes, 5000)


def test_debris_peak_default_window_recovers_tau(debris_point):
    """80 % single spheres on a tau = 2 power law: the default window (s >= 2) recovers tau
    within 3 bootstrap errors and says so (s_min = 2); the singles diagnostic (the s >= 2
    MLE extrapolated to s = 1, n1_expected = n(2..b) / sum_{s=2}^{b} s^-tau) sees the peak."""
    rep = tau_report(debris_point, options=AnalysisOptions(n_boot=200, n_gof=100))
    mle = rep["mle"]
    RECOVERED["debris tau=2.0 default"] = (mle["tau"], mle["err"], mle["s_lo"])
    print(f"debris peak, default window: tau = {mle['tau']:.4f} +- {mle['err']:.4f}, s_lo = {mle['s_lo']}")
    assert rep["s_min"] == 2 and not rep["include_singles"]
    assert mle["s_lo"] >= 2 and mle["tau"] == pytest.approx(2.0, abs=3 * mle["err"])
    assert not any("debris" in f for f in mle["flags"])
    sg = rep["singles"]
    assert sg["debris_peak"] and sg["excess"] > 2 and sg["fraction_of_fragments"] == pytest.approx(0.8, abs=0.01)
    assert rep["agreement"] is not None and rep["ls"]["s_lo"] == 5


def test_debris_peak_window_from_one_is_flagged(debris_point):
    """The same data with the window forced to start at s = 1 (the debris peak inside):
    the MLE is flagged with the debris peak, and it disagrees with least squares (over
    s >= 5) with the debris peak as the first reason.  With ``include_singles`` and the
    KS choice the reported search starts at s = 1."""
    rep = tau_report(debris_point, options=AnalysisOptions(n_boot=200, n_gof=50, include_singles=True), s_lo=1)
    mle = rep["mle"]
    RECOVERED["debris tau=2.0 from s=1"] = (mle["tau"], mle["err"], mle["s_lo"])
    assert mle["s_lo"] == 1 and any("debris peak" in f for f in mle["flags"])
    assert mle["tau"] > 2.3
    ag = rep["agreement"]
    assert not ag["agree"] and "debris peak" in ag["reasons"][0]
    auto = tau_report(debris_point, options=AnalysisOptions(n_boot=50, n_gof=0, include_singles=True))
    assert auto["s_min"] == 1 and auto["mle"]["s_min"] == 1


def test_singles_continuing_the_power_law_are_not_a_peak():
    """Without added debris the s = 1 count is what the power law of s >= 2 predicts:
    excess within a few per cent of 1, no debris peak."""
    rng = np.random.default_rng(22)
    s = discrete_power_law(rng, 40000, 2.0, s_max=5000)
    sg = singles_diagnostic(s, 500)
    assert not sg["debris_peak"] and sg["excess"] == pytest.approx(1.0, abs=0.05)


def test_gof_null_is_not_rejected_and_matches_exact_fit():
    """CSN section 4.1: under the null (pure tau = 2.2 power law) the p-value is roughly
    uniform: in 15 draws at most 5 have p <= 0.1 (1.5 expected) and the mean p is above
    0.25.  The data's own fit inside the bootstrap (Newton on E_tau[ln s] = mean ln s)
    equals the exact KS selection (Brent) of select_lower_bound_discrete."""
    rng = np.random.default_rng(23)
    ps = []
    for k in range(15):
        s = discrete_power_law(rng, 3000, 2.2, s_max=3000)
        g = gof_discrete(s, 300, n_gof=100, seed=k)
        exact = select_lower_bound_discrete(s, 300)
        assert g["s_lo"] == exact["s_lo"]
        assert g["tau"] == pytest.approx(exact["tau"], abs=1e-8)
        assert g["ks"] == pytest.approx(exact["ks"], abs=1e-9)
        ps.append(g["p"])
    ps = np.array(ps)
    assert np.sum(ps <= 0.1) <= 5 and ps.mean() > 0.25


def test_lognormal_is_rejected_and_ranked_below():
    """Discrete log-normal data (round(exp(N(1.5, 1)))): the power law is rejected by the
    CSN p-value (p <= 0.1) and ranked below the log-normal by Vuong's ratio (R < 0, p < 0.1);
    the fitted log-normal recovers mu, sigma."""
    rng = np.random.default_rng(24)
    s = discrete_lognormal(rng, 20000, 1.5, 1.0, s_max=5000)
    pt = sizes_point(np.split(s, 20), 5000)
    rep = tau_report(pt, options=AnalysisOptions(n_boot=100, n_gof=100))
    mle = rep["mle"]
    assert mle["p_gof"] <= 0.1
    ln = mle["compare"]["lognormal"]
    assert ln["R"] < 0 and ln["p"] < 0.1 and ln["verdict"] == "lognormal"
    assert any("lognormal fits better" in f for f in mle["flags"])
    assert any("rejected" in f for f in mle["flags"])
    # the power law is fitted on its KS window; refit the log-normal from s = 1 to see mu, sigma
    w = DiscreteWindow(s, 1, 500)
    par, _ = w.lognormal()
    assert par["mu"] == pytest.approx(1.5, abs=0.05) and par["sigma"] == pytest.approx(1.0, abs=0.05)


def test_truncated_power_law_recovers_tau_and_cutoff():
    """P(s) ~ s^-1.7 exp(-s/150) on s >= 2 (the discrete truncated power law, an exponential
    family in (ln s, s), CSN appendix B / table 1): the MLE on [2, 2000] recovers tau and
    s* within 3 Fisher errors (inverse of n Cov[(ln s, s)]); the nested likelihood ratio
    (Wilks, p = P(chi2_1 > 2|R|)) prefers it to the pure power law."""
    rng = np.random.default_rng(25)
    s = discrete_power_law(rng, 40000, 1.7, s_max=20000, s_star=150.0)
    c = compare_discrete(s, 2, 2000)
    t = c["truncated_power_law"]
    RECOVERED["cutoff tau=1.7 s*=150"] = (t["tau"], t["tau_err"], t["s_star"], t["s_star_err"])
    print(f"cut-off: tau = {t['tau']:.4f} +- {t['tau_err']:.4f}, s* = {t['s_star']:.1f} +- {t['s_star_err']:.1f}")
    assert t["tau"] == pytest.approx(1.7, abs=3 * t["tau_err"])
    assert t["s_star"] == pytest.approx(150.0, abs=3 * t["s_star_err"])
    assert t["nested"] and t["R"] < 0 and t["p"] < 1e-6 and t["verdict"] == "truncated_power_law"
    # on a pure power law the cut-off stays at (or near) 1/s* = 0 and the test is inconclusive
    pure = compare_discrete(discrete_power_law(rng, 20000, 2.0, s_max=5000), 2, 500)["truncated_power_law"]
    assert pure["verdict"] == "inconclusive"


def _pl_dists(a, b, c, s):
    """powerlaw distributions with our fitted parameters on the same window."""
    kw = dict(xmin=a, discrete=True, verbose=False)
    se = c["stretched_exponential"]
    tp = c["truncated_power_law"]
    return {
        "power_law": powerlaw.Power_Law(xmax=b, parameters=[c["power_law"]["tau"]], **kw),
        "lognormal": powerlaw.Lognormal(
            xmax=b, discrete_normalization="sum", parameters=[c["lognormal"]["mu"], c["lognormal"]["sigma"]], **kw
        ),
        "stretched_exponential": powerlaw.Stretched_Exponential(
            xmax=b, discrete_normalization="sum", parameters=[se["lambda"] ** (1 / se["beta"]), se["beta"]], **kw
        ),
        # powerlaw's closed-form discrete normalisers with xmax sum over [xmin, xmax - 1]
        "exponential": powerlaw.Exponential(xmax=b + 1, parameters=[c["exponential"]["lambda"]], **kw),
        "truncated_power_law": powerlaw.Truncated_Power_Law(xmax=b + 1, parameters=[tp["tau"], tp["inv_s_star"]], **kw),
    }


def test_vuong_matches_powerlaw_package():
    """Vuong's R = sum [ln P_pl - ln P_alt] and p = erfc(|R| / sqrt(2 n sigma^2)) (nested:
    chi2_1) equal powerlaw.loglikelihood_ratio on the log-likelihoods of powerlaw's own
    discrete distributions with our parameters (round-off), and powerlaw.Fit's
    distribution_compare with its own fits (discrete_normalization='sum') to 1e-4 in R."""
    rng = np.random.default_rng(26)
    s = np.concatenate(
        [
            discrete_lognormal(rng, 15000, 1.5, 1.0, s_max=5000),
            discrete_power_law(rng, 5000, 1.8, s_max=5000, s_star=300.0),
        ]
    )
    a, b = 3, 300
    c = compare_discrete(s, a, b)
    data = s[(s >= a) & (s <= b)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d = _pl_dists(a, b, c, data)
        ll_pl = d["power_law"].loglikelihoods(data)
        for alt in ("lognormal", "stretched_exponential", "exponential", "truncated_power_law"):
            R, p = powerlaw.loglikelihood_ratio(ll_pl, d[alt].loglikelihoods(data), nested=alt == "truncated_power_law")
            assert c[alt]["R"] == pytest.approx(R, rel=1e-8), alt
            # (powerlaw computes the nested p as 1 - chi2.cdf, which rounds to 0 below 1e-16)
            assert c[alt]["p"] == pytest.approx(p, rel=1e-6, abs=1e-15), alt
        fit = powerlaw.Fit(data, xmin=a, xmax=b, discrete=True, discrete_normalization="sum", verbose=False)
        for alt in ("lognormal", "stretched_exponential"):
            R, p = fit.distribution_compare("power_law", alt)
            assert c[alt]["R"] == pytest.approx(R, rel=1e-4), alt
    # the histogram form of the statistic equals the per-fragment form
    w = DiscreteWindow(s, a, b)
    _, l1 = w.power_law()
    _, l2 = w.exponential()
    v = vuong(w.h, l1, l2)
    dd = (l1 - l2)[data - a]
    assert v["R"] == pytest.approx(dd.sum(), rel=1e-12)
    assert v["R_normalised"] == pytest.approx(dd.sum() / np.sqrt(dd.size * dd.var()), rel=1e-10)


def test_gof_bounded_and_progress():
    """n_gof is bounded (ValueError above the cap); the progress callable sees every batch
    up to n_gof; the same seed gives the same p."""
    rng = np.random.default_rng(27)
    s = discrete_power_law(rng, 2000, 2.0, s_max=2000)
    with pytest.raises(ValueError, match="n_gof"):
        gof_discrete(s, 200, n_gof=10**6)
    seen = []
    g1 = gof_discrete(
        s, 200, n_gof=60, seed=3, progress=lambda done, total: seen.append((done, total)), max_elements=20000
    )
    g2 = gof_discrete(s, 200, n_gof=60, seed=3)
    assert seen[-1] == (60, 60) and len(seen) > 1
    assert g1["p"] == g2["p"] and g1["n_gof"] == 60
