"""Issue 20: a verdict per point that a referee accepts, on synthetic samples with known
answers (:data:`fraglab.engine.analysis.synthetic.VERDICT_CASES`).

References: Clauset, Shalizi & Newman, SIAM Rev. 51, 661 (2009) ("CSN": discrete MLE eq.
3.5, KS choice of s_lo section 3.3, Fisher error eq. 3.6, likelihood ratios section 5);
Vuong, Econometrica 57, 307 (1989) (nested: Wilks' chi2_1).  The larger coverage run is
``validation/tau_verdict.py`` (table in docs/analysis.md).
"""

import numpy as np
import pytest
from fraglab.engine.analysis.compare import DiscreteWindow, compare_discrete, vuong
from fraglab.engine.analysis.options import AnalysisOptions
from fraglab.engine.analysis.shape import extrapolated_count, local_slope, shape_tests
from fraglab.engine.analysis.synthetic import VERDICT_CASES, discrete_power_law, sizes_point, with_excess
from fraglab.engine.analysis.taureport import singles_diagnostic, tau_report
from fraglab.engine.analysis.verdict import N_QUOTE, assess_shape

#: seeds of the coverage check in the suite, sized to stay fast; validation/tau_verdict.py
#: runs the same check on 40 seeds (table in docs/analysis.md)
SEEDS = 10


def _report(name, seed, **kw):
    desc, kind, tau, build = VERDICT_CASES[name]
    return tau_report(
        build(np.random.default_rng([seed, len(name)])),
        options=AnalysisOptions(n_boot=100, n_gof=0, compare=False, **kw),
    )


@pytest.mark.parametrize(
    "name",
    [
        "power law 2.0",
        "cut-off",
        "residue",
        "debris at s = 1, 2",
        "log-normal",
        "upward mixture",
        "downward bend",
        "too steep",
    ],
)
def test_coverage_and_verdict(name):
    """Over 10 seeds (40 in validation/tau_verdict.py): the verdict is the known one in >= 90 %
    of the runs, and where a tau is quoted the 2-error interval holds the true tau in >= 90 %
    of them (issue 20)."""
    desc, kind, tau, _ = VERDICT_CASES[name]
    right = quoted = covered = 0
    for k in range(SEEDS):
        v = _report(name, k)["verdict"]
        right += v["kind"] == kind
        if v["tau"] is not None:
            quoted += 1
            covered += tau is not None and abs(v["tau"] - tau) < 2 * v["err"]
    assert right >= 0.9 * SEEDS, (name, right)
    if tau is not None:
        assert quoted >= 0.9 * SEEDS and covered >= 0.9 * quoted, (name, quoted, covered)
    else:
        assert quoted <= 0.1 * SEEDS


@pytest.mark.parametrize("tau", [1.5, 2.6])
def test_pure_power_laws_quoted(tau):
    """tau = 1.5 and 2.6 (2.0 is in the coverage test): the verdict is a power law over a
    window that ends at 0.1 N, the quoted tau within 2 errors, text and numbers agree."""
    rep = _report(f"power law {tau}", 0)
    v = rep["verdict"]
    assert v["kind"] == "power_law" and abs(v["tau"] - tau) < 2 * v["err"]
    assert v["s_hi"] == v["upper_end"]["s_hi_max"] == 500 and v["upper_end"]["rule"] == "0.1 N"
    assert v["text"].startswith(f"power law, τ = {v['tau']:.3g} ± ") and f"[{v['s_lo']}, 500]" in v["text"]
    assert v["n"] >= N_QUOTE and v["tau"] == rep["mle"]["tau"]


def test_cutoff_reports_the_truncated_power_law():
    """s^-1.7 exp(-s/60): the truncated power law is the reported fit, its tau and s* near the
    truth (3 bootstrap errors), and the text says so."""
    rep = _report("cut-off", 0)
    v = rep["verdict"]
    assert v["kind"] == "cutoff" and "truncated power law reported" in v["text"]
    assert abs(v["tau"] - 1.7) < 3 * v["err"] and abs(v["s_star"] - 60) < 3 * v["s_star_err"]
    assert rep["cutoff"]["err_method"].startswith("bootstrap over realisations")


def test_residue_ends_the_window():
    """One residue per realisation in s = 80..200 (a hump of large fragments): the upper end
    is chosen below it, and the text names the hump."""
    ends = [_report("residue", k)["verdict"] for k in range(5)]
    assert sum(v["upper_end"]["rule"] == "hump" for v in ends) >= 3
    for v in ends:
        if v["upper_end"]["rule"] == "hump":
            assert v["s_hi"] < 199 and "hump of large fragments" in v["text"]


def test_debris_excess_at_one_and_two():
    """3x the single spheres and 2x the pairs on s^-2: the fit that excludes s = 1, 2 sees both
    excesses (extrapolation with its own error); the verdict is the power law from s >= 3."""
    rep = _report("debris at s = 1, 2", 0)
    sg = rep["singles"]
    assert sg["fit_window"][0] == 3
    by = {b["s"]: b for b in sg["by_size"]}
    assert by[1]["excess"] == pytest.approx(3.0, rel=0.1) and by[1]["label"] == "debris excess"
    assert by[2]["excess"] == pytest.approx(2.0, rel=0.1) and by[2]["label"] == "debris excess"
    assert sg["debris_peak"] and rep["verdict"]["s_lo"] >= 3


def test_singles_of_a_pure_power_law_continue_it():
    """On a pure power law (no debris) the z of s = 1 and 2, with the extrapolation's own
    error, is of order 1 in 20 draws (|z| < 3 in at least 19), and the label says so: the
    z = -4.7 of issue 20 came from the missing extrapolation error."""
    rng = np.random.default_rng(41)
    zs = []
    for _ in range(20):
        sg = singles_diagnostic(discrete_power_law(rng, 40000, 2.0, s_max=5000), 500)
        zs.extend(b["z"] for b in sg["by_size"])
        assert all(b["label"] != "deficit" for b in sg["by_size"])
    assert np.sum(np.abs(zs) < 3) >= 38 and abs(np.mean(zs)) < 0.5


def test_deficit_is_labelled_a_deficit():
    """Half the single spheres removed: labelled "deficit", not "continues the power law"."""
    rng = np.random.default_rng(42)
    s = with_excess(rng, discrete_power_law(rng, 40000, 2.0, s_max=5000), {1: 0.5})
    sg = singles_diagnostic(s, 500)
    assert sg["label"] == "deficit" and sg["excess"] == pytest.approx(0.5, rel=0.1) and not sg["debris_peak"]


def test_extrapolated_count_error_is_the_scatter():
    """The extrapolation's error (delta method on the Fisher error, CSN eq. 3.6) matches the
    scatter of n_obs - n_exp over draws within 25 % (40 draws), and z has unit spread."""
    rng = np.random.default_rng(43)
    z, d, e = [], [], []
    for _ in range(40):
        r = extrapolated_count(discrete_power_law(rng, 20000, 2.0, s_max=5000), 3, 500, 1, 1)
        z.append(r["z"])
        d.append(r["n_obs"] - r["n_exp"])
        e.append(np.sqrt(r["n_exp"] + r["n_exp_err"] ** 2))
    assert np.std(d) == pytest.approx(np.mean(e), rel=0.25)
    assert np.std(z) == pytest.approx(1.0, abs=0.3)


def test_too_few_reasons_are_right():
    """The stated reason matches the cause: 0.1 N < 20 (no decade from s >= 2) although a
    thousand fragments have s >= 2; a too steep p(s); a window of fewer than 100 fragments."""
    rng = np.random.default_rng(44)
    small = sizes_point([discrete_power_law(rng, 3000, 2.0, s_max=150) for _ in range(2)], 150)
    v = tau_report(small, options=AnalysisOptions(n_boot=20, n_gof=0, compare=False))["verdict"]
    assert int(np.sum(small.fragment_size >= 2)) > 1000
    assert v["kind"] == "too_few" and "0.1 N = 15 < 20: no window from s >= 2 spans a decade" in v["reason"]
    steep = _report("too steep", 0)["verdict"]
    assert steep["kind"] == "too_few" and "span less than a decade" in steep["reason"]
    few = sizes_point([discrete_power_law(rng, 45, 2.0, s_max=2000) for _ in range(4)], 2000)
    vf = tau_report(few, options=AnalysisOptions(n_boot=20, n_gof=0, compare=False))["verdict"]
    assert vf["kind"] == "too_few" and vf["tau"] is None and "a tau needs at least 100" in vf["reason"]


def test_out_of_range_exponent_is_not_quoted():
    """A window whose exponent lies below 1 (P(s) ~ s^-0.6 on s <= 500) is not quoted as tau."""
    rng = np.random.default_rng(45)
    p = sizes_point([discrete_power_law(rng, 1000, 0.6, s_max=500) for _ in range(10)], 5000)
    v = tau_report(p, options=AnalysisOptions(n_boot=20, n_gof=0, compare=False))["verdict"]
    assert v["kind"] == "out_of_range" and v["tau"] is None and "outside (1, 4)" in v["text"]


def test_curvature_sees_both_directions():
    """The quadratic term of ln p in ln s (model ``curved``) has the sign of the bend: c < 0
    on the upward mixture, c > 0 on the downward bend, each far beyond its Fisher error, and
    the change of local slope across the window has the right sign."""
    for name, sign in (("upward mixture", -1), ("downward bend", 1)):
        p = VERDICT_CASES[name][3](np.random.default_rng(46))
        t = shape_tests(p.fragment_size, 3, 199)["curvature"]
        assert np.sign(t["c"]) == sign and abs(t["c"]) > 5 * t["c_err"] and t["significant"], name
        assert t["direction"] == ("upward" if sign < 0 else "downward")
        assert np.sign(t["slope_change"]) == sign


def test_collapsed_alternatives_are_indistinguishable():
    """On pure power laws a log-normal or cut-off fit that collapsed onto the power law (c2 = 0
    or 1/s* = 0, or R at rounding level) is "indistinguishable", never "fits better" (issue 20:
    R = -4.8e-13 with p = 0.0095 in 3 of 100 runs): in 100 draws every "fits better" has a
    parameter off its bound and |R| far above rounding; vuong() treats noise-sized differences
    as collapsed (p = 1)."""
    rng = np.random.default_rng(47)
    n_indist = 0
    for _ in range(100):
        s = discrete_power_law(rng, 3000, 2.0, s_max=3000)
        c = compare_discrete(s, 2, 300)
        for alt in ("lognormal", "truncated_power_law"):
            r = c[alt]
            if r["at_power_law"] or r["collapsed"]:
                assert r["verdict"] == "indistinguishable"
                n_indist += 1
            if r["verdict"] == alt:
                assert not r["at_power_law"] and abs(r["R"]) > 1e-3
    assert n_indist >= 50  # half the draws bend the wrong way: the alternative sits at its bound
    w = DiscreteWindow(s, 2, 300)
    _, ll = w.power_law()
    noise = ll * (1 + 1e-15 * np.random.default_rng(0).standard_normal(ll.size))
    v = vuong(w.h, ll, noise)
    assert v["collapsed"] and v["p"] == 1.0


def test_local_slope_band_holds_tau():
    """The sliding-window MLE on a pure tau = 2 power law: every window's 16-84 % bootstrap
    band is finite, and the band holds 2 in about 68 % of the windows (at least half)."""
    rng = np.random.default_rng(48)
    sizes = [discrete_power_law(rng, 2000, 2.0, s_max=5000) for _ in range(20)]
    p = sizes_point(sizes, 5000)
    prof = local_slope(p.fragment_size, p.realisation_offsets, 2, 500, n_boot=200)
    assert len(prof) >= 8
    inside = [q["band"][0] <= 2.0 <= q["band"][1] for q in prof]
    assert np.mean(inside) >= 0.5
    assert prof[0]["s_lo"] >= 2 and prof[-1]["s_hi"] <= 500


def test_assess_shape_fixed_lower_end():
    """A fixed s_lo is used for every window (no KS choice)."""
    rng = np.random.default_rng(49)
    s = discrete_power_law(rng, 20000, 2.0, s_max=5000)
    sh = assess_shape(s, 500, 20, s_lo=4)
    assert sh["kind"] == "power_law" and sh["s_lo"] == 4 and sh["windows"]["flexible_window"][0] == 4
