"""Data collapses (docs/model.md 10.3 and 10.7) on synthetic families with known exponents."""

import numpy as np
import pytest
from fraglab.engine.analysis import (
    PointData,
    collapse_cost,
    fit_master_curve,
    fit_thickness_collapse,
    fit_velocity_collapse,
    point_massdist,
    power_law_fit,
)


def phi(x):
    """A peaked scaling function: a log-normal bump on a small background."""
    return np.exp(-(((np.log(x) - np.log(0.1)) / 0.5) ** 2)) + 0.05


def _thickness_family(rng, alpha, beta, Hs=(3.0, 5.0, 11.0, 15.0), R=30, noise=0.3):
    """Per-realisation values y_r(v, H) = H^beta phi(v / H^alpha) (1 + noise eps) on one v grid."""
    v = np.linspace(0.05, 0.6, 23)
    per = [[H**beta * phi(vv / H**alpha) * (1 + noise * rng.standard_normal(R)) for vv in v] for H in Hs]
    return list(Hs), v, per


def test_cost_zero_for_a_perfect_collapse():
    """Curves that are exact rescalings collapse to cost 0 at the true exponents and to a
    positive cost elsewhere (Var over curves of ln y on the common grid)."""
    Hs = [3.0, 5.0, 11.0]
    v = np.linspace(0.05, 0.6, 40)
    ys = [H**1.5 * phi(v / H**0.3) for H in Hs]
    curves = lambda a, b: [(v / H**a, y / H**b) for H, y in zip(Hs, ys)]
    assert collapse_cost(curves(0.3, 1.5)) < 1e-4
    assert collapse_cost(curves(0.5, 1.5)) > 1e-2
    assert collapse_cost(curves(0.3, 1.0)) > 1e-2


@pytest.mark.parametrize("alpha,beta", [(0.3, 1.5), (-0.2, 0.5), (0.5, -0.7)])
def test_thickness_collapse_recovers_alpha_beta(alpha, beta):
    """<M2/M1> = H^beta phi(v0/H^alpha) with 30 % noise per realisation (30 per point):
    the collapse fit recovers alpha and beta within 3 bootstrap errors and within 0.05 and 0.1."""
    rng = np.random.default_rng(31)
    Hs, v, per = _thickness_family(rng, alpha, beta)
    means = [np.array([r.mean() for r in curve]) for curve in per]
    boots = []
    for _ in range(20):
        boots.append([np.array([r[rng.integers(0, r.size, r.size)].mean() for r in curve]) for curve in per])
    fit = fit_thickness_collapse(Hs, [v] * len(Hs), means, boot_curves=boots)
    assert fit["err_method"] == "bootstrap over realisations"
    assert abs(fit["alpha"] - alpha) < max(3 * fit["alpha_err"], 1e-3) and abs(fit["alpha"] - alpha) < 0.05
    assert abs(fit["beta"] - beta) < max(3 * fit["beta_err"], 1e-3) and abs(fit["beta"] - beta) < 0.1
    assert fit["alpha_halfwidth"] > 0 and fit["beta_halfwidth"] > 0


def test_direct_estimates_agree():
    """v_c ~ H^alpha and peak ~ H^beta by least squares on logs: exact for exact data."""
    Hs = np.array([3.0, 5.0, 11.0, 15.0])
    out = power_law_fit(Hs, 0.1 * Hs**0.37)
    assert out["exponent"] == pytest.approx(0.37, abs=1e-10)


def _sample_psi(rng, n, tau, xstar, kappa, xmin):
    """Samples of Psi(x) ~ x^-tau exp(-(x/x*)^kappa), x >= xmin (Pareto + rejection)."""
    out = []
    while sum(o.size for o in out) < n:
        x = xmin * (1 - rng.random(4 * n)) ** (-1 / (tau - 1))
        out.append(x[rng.random(x.size) < np.exp(-((x / xstar) ** kappa))])
    return np.concatenate(out)[:n]


def test_velocity_collapse_recovers_gamma_and_master_curve():
    """If X ~ Psi and m/M_tot = X v0^-gamma then p(m) = v0^gamma Psi(m v0^gamma) exactly
    (docs/model.md 10.7).  For gamma = 1.3 over v0 = 0.3..0.8 the collapse recovers gamma within
    0.05; the master-curve fit Psi = A x^-tau exp(-(x/x*)^kappa) of the collapsed points
    recovers tau = 1.5, kappa = 1 and x* = 0.02 within 3 errors (and 10 %, 20 %, 20 %)."""
    rng = np.random.default_rng(41)
    gamma, tau, xstar, kappa, xmin = 1.3, 1.5, 0.02, 1.0, 1e-5
    v0s = [0.3, 0.4, 0.5, 0.6, 0.8]
    mds = []
    for v in v0s:
        masses = [_sample_psi(rng, 4000, tau, xstar, kappa, xmin) * v ** (-gamma) for _ in range(10)]
        mds.append(point_massdist(PointData.from_arrays(3, v, masses, total_mass=1.0)))
    # drop the partially filled bins next to each curve's lower edge (x >= 3 xmin)
    xs = [m.bin_centres for m in mds]
    ps = [np.where(m.bin_edges[:-1] * v**gamma >= 3 * xmin, m.p["all"], 0.0) for m, v in zip(mds, v0s)]
    g = fit_velocity_collapse(v0s, xs, ps, counts_list=[m.counts["all"] for m in mds])
    assert g["gamma"] == pytest.approx(gamma, abs=0.05)
    X = np.concatenate([x * v ** g["gamma"] for x, v in zip(xs, v0s)])
    Y = np.concatenate([p * v ** (-g["gamma"]) for p, v in zip(ps, v0s)])
    N = np.concatenate([np.where(p > 0, m.counts["all"], 0) for p, m in zip(ps, mds)])
    m = fit_master_curve(X, Y, N)
    assert m is not None and m["constrained"]
    assert abs(m["tau"] - tau) < max(3 * m["tau_err"], 0.01) and abs(m["tau"] - tau) < 0.15
    assert abs(m["kappa"] - kappa) < max(3 * m["kappa_err"], 0.02) and abs(m["kappa"] - kappa) < 0.2
    assert abs(m["x_star"] - xstar) < max(3 * m["x_star_err"], 1e-4) and abs(m["x_star"] / xstar - 1) < 0.2


def test_velocity_collapse_with_noise_bootstrap():
    """gamma's bootstrap error from resampled distributions covers the truth (gamma = -0.8)."""
    rng = np.random.default_rng(42)
    gamma = -0.8
    v0s = [0.3, 0.45, 0.6, 0.9]
    pts = [
        PointData.from_arrays(
            3, v, [_sample_psi(rng, 1500, 1.8, 0.05, 1.0, 1e-4) * v ** (-gamma) for _ in range(12)], total_mass=1.0
        )
        for v in v0s
    ]
    mds = [point_massdist(p) for p in pts]
    edges_ok = [m.bin_edges[:-1] * v**gamma >= 3e-4 for m, v in zip(mds, v0s)]
    xs = [m.bin_centres for m in mds]
    ps = [np.where(ok, m.p["all"], 0.0) for m, ok in zip(mds, edges_ok)]
    boots = []
    for _ in range(15):
        bl = []
        for p, ok in zip(pts, edges_ok):
            q = p.select(rng.integers(0, p.n_realisations, p.n_realisations))
            mb = point_massdist(q, edges=mds[pts.index(p)].bin_edges)
            bl.append(np.where(ok, mb.p["all"], 0.0))
        boots.append(bl)
    g = fit_velocity_collapse(v0s, xs, ps, boot_lists=boots, counts_list=[m.counts["all"] for m in mds])
    assert g["n_boot"] == 15
    assert abs(g["gamma"] - gamma) < max(3 * g["gamma_err"], 0.02)
    assert abs(g["gamma"] - gamma) < 0.1


def test_weighted_power_law_fit_reports_its_chi2():
    """With errors, the fit's quality: chi2 of the residuals in ln y, dof = n - 2, its p-value
    (exact data: chi2 = 0, p = 1; one point off by 3 of its errors: chi2 near 9, less what the
    fit absorbs; the relative error of ln y is err/y of the data)."""
    from scipy.stats import chi2 as chi2_dist

    H = np.array([3.0, 5.0, 7.0, 11.0, 15.0])
    y = 0.2 * (H / 3) ** 0.3
    err = 0.05 * y
    exact = power_law_fit(H, y, err)
    assert exact["exponent"] == pytest.approx(0.3) and exact["dof"] == 3
    assert exact["chi2"] == pytest.approx(0.0, abs=1e-12) and exact["p_chi2"] == pytest.approx(1.0)
    off = y * np.exp(np.array([0, 0, 3 * 0.05, 0, 0]))
    fit = power_law_fit(H, off, err)
    r = np.log(off) - np.log(fit["prefactor"]) - fit["exponent"] * np.log(H)
    assert fit["chi2"] == pytest.approx(np.sum((r / (err / off)) ** 2)) and 3 < fit["chi2"] < 10
    assert fit["p_chi2"] == pytest.approx(chi2_dist.sf(fit["chi2"], 3)) and fit["chi2_red"] == fit["chi2"] / 3
    assert "chi2" not in power_law_fit(H, y)  # unweighted: no quality measure


def test_common_range_of_curves():
    """common_range: the mean over consecutive curves of (min upper end - max lower end) /
    (max upper - min lower) in ln x: ln-ranges [0, 2] and [1, 3] share 1 of 3; disjoint ones
    share nothing; [0, 2], [1, 3], [0, 2] share 1/3 pair by pair."""
    import numpy as np
    from fraglab.engine.analysis.collapse import common_range

    e = np.exp
    a = (e(np.linspace(0, 2, 20)), np.ones(20))
    b = (e(np.linspace(1, 3, 20)), np.ones(20))
    c = (e(np.linspace(5, 6, 20)), np.ones(20))
    assert common_range([a, b], log_x=True) == pytest.approx(1 / 3)
    assert common_range([a, c], log_x=True) == 0.0
    assert common_range([a, a], log_x=True) == pytest.approx(1.0)
    assert common_range([a, b, a], log_x=True) == pytest.approx(1 / 3)


def test_collapse_determined_flag():
    """p_j(x) = v_j^g Psi(x v_j^g) with g = 0.5 on a common grid is recovered, its rescaled
    curves share most of their range, and it is `determined`; three curves on disjoint
    ranges of x cannot collapse (the cost has no overlap anywhere near gamma = 0) and are
    not (issue 23, item 5: a spanning gamma of -4.3 was quoted)."""
    import numpy as np
    from fraglab.engine.analysis.collapse import fit_velocity_collapse

    x = np.geomspace(1e-3, 1, 40)
    psi = lambda u: u**-1.5 * np.exp(-u / 0.05)
    v0s = [0.4, 0.7, 1.0]
    good = fit_velocity_collapse(v0s, [x] * 3, [v**0.5 * psi(x * v**0.5) for v in v0s])
    assert good["determined"] and good["gamma"] == pytest.approx(0.5, abs=0.02)
    assert good["common_range"] > 0.8
    xs = [np.geomspace(1e-6, 1e-5, 10), np.geomspace(1e-3, 1e-2, 10), np.geomspace(1, 10, 10)]
    apart = fit_velocity_collapse(v0s, xs, [u**-2.0 for u in xs])
    assert not apart["determined"]
