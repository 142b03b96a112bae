"""Issue 13, second part: the tau report per fragment class (bulk, surface, spanning) and the
parameter errors of the master-curve fit Psi(x) = A x^-tau exp(-(x/x*)^kappa), on synthetic
data with known answers (engine/analysis/synthetic.py).  Small samples, fixed seeds."""

import json

import h5py
import numpy as np
import pytest
from fraglab.engine.analysis import PointData, fit_master_curve
from fraglab.engine.analysis.options import AnalysisOptions
from fraglab.engine.analysis.synthetic import discrete_power_law, with_debris
from fraglab.engine.analysis.taureport import class_point, class_tau_reports
from fraglab.engine.run.results_file import write_results

#: Known exponents of the three classes (bulk with an 80 % debris peak of single spheres).
TAU_CLASS = {"bulk": 2.0, "surface": 2.6, "spanning": 1.5}
N_PART = 5000  # M_tot = N m_p, so the MLE window ends at s_hi = 0.1 N = 500


def class_sample(seed=5, R=10, n=(300, 250, 200)):
    """R realisations; per realisation n[c] fragments of class c drawn exactly from
    P(s) = s^-tau_c / sum_{k=1}^{500} k^-tau_c on s = 1 .. 500 (synthetic.discrete_power_law),
    the bulk ones with single spheres added until they are 80 % of the bulk fragments."""
    rng = np.random.default_rng(seed)
    sizes, classes = [], []
    for _ in range(R):
        parts, cl = [], []
        for c, (name, tau) in enumerate(TAU_CLASS.items()):
            s = discrete_power_law(rng, n[c], tau, s_max=N_PART // 10)
            if name == "bulk":
                s = with_debris(rng, s, 0.8)
            parts.append(s)
            cl.append(np.full(s.size, c, dtype=np.int8))
        sizes.append(np.concatenate(parts))
        classes.append(np.concatenate(cl))
    return PointData.from_arrays(
        3.0,
        0.3,
        [s * 1.0 for s in sizes],
        sizes=sizes,
        classes=classes,
        total_mass=float(N_PART),
        mean_particle_mass=1.0,
    )


@pytest.fixture(scope="module")
def class_reports():
    p = class_sample()
    return p, class_tau_reports(p, options=AnalysisOptions(n_boot=100, n_gof=100))


def test_class_point_keeps_realisations_and_windows():
    """A class's PointData has the class's fragments only, the same realisations and M_tot,
    and offsets that count each realisation's class fragments."""
    p = class_sample(R=3, n=(30, 20, 10))
    sub = class_point(p, "surface")
    assert sub.n_realisations == 3 and np.all(sub.fragment_class == 1)
    assert sub.n_fragments == int(np.sum(p.fragment_class == 1))
    np.testing.assert_array_equal(np.diff(sub.realisation_offsets), [20, 20, 20])
    np.testing.assert_array_equal(sub.realisations["total_mass"], p.realisations["total_mass"])


def test_class_tau_recovered_within_error(class_reports):
    """Each class's MLE tau (window by KS over s >= 2, error by bootstrap over realisations)
    lies within 3 errors of the class's true tau; the window is visible and the goodness of
    fit does not reject the (true) power law at p <= 0.01."""
    _, reps = class_reports
    for name, tau in TAU_CLASS.items():
        m = reps[name]["mle"]
        # the upper end is chosen by the data (issue 20): 0.1 N, or below an excess of large fragments
        assert m is not None and m["s_lo"] >= 2 and m["s_hi_max"] == N_PART // 10 >= m["s_hi"] >= 10 * m["s_lo"]
        assert abs(m["tau"] - tau) < 3 * m["err"], (name, m["tau"], m["err"])
        assert m["p_gof"] is not None and m["p_gof"] > 0.01
        assert reps[name]["ls"] is not None


def test_class_debris_peak_seen_and_kept_out(class_reports):
    """The bulk's 80 % single spheres are diagnosed as a debris peak (n1 far above the s >= 2
    power law) and kept out of the default window; the other classes have none."""
    _, reps = class_reports
    sg = reps["bulk"]["singles"]
    assert sg["debris_peak"] and sg["fraction_of_fragments"] > 0.75
    assert reps["bulk"]["mle"]["s_lo"] >= 2
    assert not reps["surface"]["singles"]["debris_peak"]
    assert not reps["spanning"]["singles"]["debris_peak"]


def test_class_reports_in_hdf5_and_analyze(tmp_path, class_reports, capsys):
    """The HDF5 tau group gets bulk/, surface/, spanning/ subgroups with the same attributes
    (additively: the whole-point attributes stay), and ``fraglab analyze`` prints a line per
    class in the text and a ``tau_classes`` entry in --json."""
    from tests.test_analysis_summary import run_cli

    p, _ = class_reports
    path = tmp_path / "cls.h5"
    write_results(path, [p])
    with h5py.File(path, "r") as f:
        tg = f["points"][list(f["points"])[0]]["tau"]
        assert np.isfinite(tg.attrs["mle_tau"])
        for name, tau in TAU_CLASS.items():
            cg = tg[name]
            assert cg.attrs["n_gof"] == tg.attrs["n_gof"] and cg.attrs["n_fragments"] > 0
            assert abs(cg.attrs["mle_tau"] - tau) < 4 * cg.attrs["mle_err"]
            assert "mle" in json.loads(cg["report_json"][()])
    assert run_cli(["analyze", str(path), "--boot", "30", "--gof", "50"]) == 0
    out = capsys.readouterr().out
    for name in TAU_CLASS:
        assert f"    {name} (" in out
    assert run_cli(["analyze", str(path), "--json", "--boot", "30", "--gof", "50", "--class-gof", "20"]) == 0
    data = json.loads(capsys.readouterr().out)
    tc = data["points"][0]["tau_classes"]
    assert set(tc) == set(TAU_CLASS) and tc["bulk"]["mle"]["gof"]["n_gof"] == 20


# ----------------------------------------------------------------------------------------
# master curve


PSI_TRUE = {"A": 1.0, "tau": 1.5, "x_star": 0.3, "kappa": 1.2}


def psi_true(x):
    return PSI_TRUE["A"] * x ** -PSI_TRUE["tau"] * np.exp(-((x / PSI_TRUE["x_star"]) ** PSI_TRUE["kappa"]))


def psi_sample(rng, R=20, n_total=2e5):
    """Collapsed data with a known scaling function: 30 log bins on x in [1e-3, 3], expected
    count per bin and realisation mu_k = n_total/R Psi(x_k) w_k / Z (x_k the geometric centre,
    w_k the width, Z = sum Psi w), Poisson counts per realisation.  Returns x, the per-
    realisation counts (R, K), the widths and the density psi_k = Z n_k / (n_total w_k) of the
    pooled counts, which estimates Psi(x_k) exactly in expectation."""
    e = np.geomspace(1e-3, 3.0, 31)
    x, w = np.sqrt(e[:-1] * e[1:]), np.diff(e)
    Z = float(np.sum(psi_true(x) * w))
    mu = n_total / R * psi_true(x) * w / Z
    cr = rng.poisson(mu, size=(R, x.size))
    n = cr.sum(axis=0)
    return x, cr, w, Z, n * Z / (n_total * w)


def test_master_curve_recovers_parameters_with_covariance_errors():
    """Weighted nonlinear least squares on ln Psi: tau, x*, kappa within 3 covariance errors of
    the truth; over 40 independent draws the 2-sigma intervals cover tau, x* and kappa in at
    least 85 % of them (nominal 95 %), and chi2/dof is near 1 (Poisson errors are right)."""
    rng = np.random.default_rng(7)
    cover = {k: 0 for k in ("tau", "x_star", "kappa")}
    chi = []
    draws = 40
    for i in range(draws):
        x, cr, w, Z, psi = psi_sample(rng)
        f = fit_master_curve(x, psi, cr.sum(axis=0))
        assert f is not None and f["constrained"] and f["err_method"].startswith("covariance")
        if i == 0:
            for k in cover:
                assert abs(f[k] - PSI_TRUE[k]) < 3 * f[f"{k}_err_cov"], (k, f[k], f[f"{k}_err_cov"])
        for k in cover:
            cover[k] += abs(f[k] - PSI_TRUE[k]) < 2 * f[f"{k}_err"]
        chi.append(f["chi2_red"])
    for k, c in cover.items():
        assert c >= 0.85 * draws, (k, c)
    assert 0.7 < np.median(chi) < 1.4


def test_master_curve_bootstrap_errors_match_covariance():
    """With resampled sets (bootstrap over the 20 realisations) the reported errors become the
    bootstrap standard deviations; for independent Poisson bins they agree with the covariance
    errors within a factor 1.6, and the truth lies within 3 bootstrap errors."""
    rng = np.random.default_rng(11)
    x, cr, w, Z, psi = psi_sample(rng)
    R = cr.shape[0]
    boot = []
    for _ in range(40):
        nb = cr[rng.integers(0, R, R)].sum(axis=0)
        boot.append((x, nb * Z / (nb.sum() * w), nb))
    f = fit_master_curve(x, psi, cr.sum(axis=0), boot=boot)
    assert f["err_method"] == "bootstrap over realisations" and f["n_boot"] >= 35
    for k in ("tau", "x_star", "kappa"):
        assert f[f"{k}_err"] == f[f"{k}_err_boot"]
        assert 1 / 1.6 < f[f"{k}_err_boot"] / f[f"{k}_err_cov"] < 1.6, (k, f[f"{k}_err_boot"], f[f"{k}_err_cov"])
        assert abs(f[k] - PSI_TRUE[k]) < 3 * f[f"{k}_err"]


def test_summary_master_curve_errors_by_bootstrap_over_realisations():
    """In the sweep summary the velocity collapse resamples each v0's realisations: gamma's
    error and the master curve's parameter errors come from that bootstrap (both error kinds
    reported), and the summary stays strict JSON."""
    from fraglab.engine.analysis import sweep_summary
    from fraglab.engine.analysis.synthetic import synthetic_sweep

    pts = synthetic_sweep(Hs=(3.0,), v0s=(0.15, 0.2, 0.25, 0.3, 0.4, 0.5), realisations=8, L=14)
    s = sweep_summary(pts, AnalysisOptions(n_boot=20, collapse_boot=10, classes=False, n_gof=0))
    json.dumps(s, allow_nan=False)
    g = s["velocity_collapse"][0]["classes"]["all"]
    assert g["err_method"] == "bootstrap over realisations" and g["n_boot"] >= 5
    m = g["master"]
    assert m["err_method"] == "bootstrap over realisations" and m["n_boot"] >= 5
    for k in ("tau", "x_star", "kappa", "A"):
        assert m[f"{k}_err"] == m[f"{k}_err_boot"] and m[f"{k}_err_cov"] > 0
    assert m["chi2_red"] > 0 and 0 <= m["p_chi2"] <= 1
