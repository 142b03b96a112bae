"""Issue 13 in the outputs: ``fraglab analyze`` (text and --json), ``fraglab plot --kind
massdist`` guide lines, and the per-point ``tau`` group of the HDF5 file."""

import json

import h5py
import numpy as np
import pytest
from fraglab.cli import analysis_cmd
from fraglab.cli.main import OneLineErrorParser
from fraglab.engine.analysis import gof, point_massdist
from fraglab.engine.analysis.options import AnalysisOptions
from fraglab.engine.analysis.stored import STORED_OPTIONS
from fraglab.engine.analysis.synthetic import discrete_power_law, sizes_point, with_debris
from fraglab.engine.analysis.taureport import tau_report
from fraglab.engine.figures import plots
from fraglab.engine.figures import standard as figures
from fraglab.engine.io.results_io import read_sweep_h5
from fraglab.engine.run.results_file import write_results


def run_cli(argv):
    parser = OneLineErrorParser(prog="fraglab")
    sub = parser.add_subparsers(dest="command", parser_class=OneLineErrorParser)
    analysis_cmd.register(sub)
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.fixture(scope="module")
def debris_file(tmp_path_factory):
    """Two points of tau = 2 fragments (10 realisations, M_tot = 3000 m_p so s_hi = 300),
    with 80 % single spheres added (a debris peak)."""
    rng = np.random.default_rng(31)
    pts = []
    for v0 in (0.2, 0.4):
        sizes = [with_debris(rng, discrete_power_law(rng, 1500, 2.0, s_max=3000), 0.8) for _ in range(10)]
        p = sizes_point(sizes, 3000, v0=v0)
        pts.append(p)
    path = tmp_path_factory.mktemp("debris") / "debris.h5"
    write_results(path, pts)
    return path


def test_analyze_text_shows_window_gof_lr_and_singles(debris_file, capsys):
    assert run_cli(["analyze", str(debris_file), "--boot", "50", "--gof", "50"]) == 0
    out = capsys.readouterr().out
    assert "tau diagnostics" in out and "s_lo >= 2" in out
    assert "goodness of fit p =" in out and "likelihood ratio power law vs log-normal" in out
    assert "s = 1: " in out and "-> debris excess" in out
    assert "power law, τ = " in out  # the verdict of each point (issue 20)


def test_analyze_json_fields_and_switches(debris_file, capsys):
    """--json carries the window, its choice, p, the ratios, the singles check and the
    agreement; --include-singles moves the search to s >= 1; --gof 0 gives no p."""
    assert run_cli(["analyze", str(debris_file), "--json", "--boot", "50", "--gof", "50"]) == 0
    d = json.loads(capsys.readouterr().out)
    row = d["points"][0]
    mle = row["tau_mle"]
    assert mle["s_min"] == 2 and mle["s_lo"] >= 2 and "KS" in mle["s_lo_method"]
    assert mle["tau"] == pytest.approx(2.0, abs=4 * mle["err"])
    assert 0 <= mle["p_gof"] <= 1 and mle["gof"]["n_gof"] == 50
    assert {"lognormal", "stretched_exponential", "exponential", "truncated_power_law"} <= set(mle["compare"])
    assert row["tau_singles"]["debris_peak"] is True
    assert set(row["tau_agreement"]) >= {"agree", "z", "reasons", "criterion"}
    assert "s_lo by KS distance over s >= 2" in d["windows"]["mle"]
    assert run_cli(["analyze", str(debris_file), "--json", "--boot", "20", "--gof", "0", "--include-singles"]) == 0
    d1 = json.loads(capsys.readouterr().out)
    assert "over s >= 1" in d1["windows"]["mle"] and d1["points"][0]["tau_mle"]["s_min"] == 1
    assert d1["points"][0]["tau_mle"]["p_gof"] is None


def test_analyze_gof_is_bounded(debris_file, capsys):
    with pytest.raises(SystemExit):
        run_cli(["analyze", str(debris_file), "--gof", str(gof.N_GOF_MAX + 1)])
    assert "out of range" in capsys.readouterr().err
    assert (analysis_cmd.N_GOF_DEFAULT, analysis_cmd.N_GOF_MAX) == (gof.N_GOF_DEFAULT, gof.N_GOF_MAX)


def test_guides_follow_the_data():
    """The MLE guide p(mu) = (n_window/N) s^-tau / Z / (m_p/M_tot) and the LS line exp(c)
    mu^-tau lie on the binned data inside their windows (pure tau = 1.8 power law: the
    count-weighted mean of ln(guide/p) within 3 %, every bin with >= 400 fragments, i.e.
    5 % counting noise, within 15 %), and each spans only its own window.  Compared on the
    integer-size bins and on log bins above s = 30: just above s = 10 a log bin holds 2 or 3
    integers for a width of 2.6, so the binned data zig-zag by +-14 % there."""
    rng = np.random.default_rng(32)
    p = sizes_point([discrete_power_law(rng, 3000, 1.8, s_max=4000) for _ in range(20)], 4000)
    md = point_massdist(p)
    rep = tau_report(p, md, AnalysisOptions(n_boot=50, n_gof=0, compare=False))
    for kind, fit in (("mle", rep["mle"]), ("ls", rep["ls"])):
        xs, ys = plots.mle_guide(fit, md.n_fragments, md.particle_fraction) if kind == "mle" else plots.ls_guide(fit)
        assert xs[0] == pytest.approx(fit["mu_lo"]) and xs[-1] == pytest.approx(fit["mu_hi"])
        c = md.bin_centres
        smooth = (np.arange(c.size) < md.n_integer_bins) | (c / md.particle_fraction > 30)
        use = (c >= fit["mu_lo"]) & (c <= fit["mu_hi"]) & (md.counts["all"] > 0) & smooth
        d = np.interp(np.log(c[use]), np.log(xs), np.log(ys)) - np.log(md.p["all"][use])
        nk = md.counts["all"][use]
        assert abs(np.sum(nk * d) / nk.sum()) < 0.03, kind
        assert (nk >= 400).sum() >= 3 and np.max(np.abs(d[nk >= 400])) < np.log(1.15), kind


def test_plot_massdist_labels(debris_file, tmp_path):
    """The massdist figure labels each guide with tau +- error (and the MLE's p)."""
    points, _ = read_sweep_h5(debris_file)
    fig = figures.plot_massdist(points, options=plots.MASSDIST_OPTIONS.replace(n_gof=20))
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert any(lab.strip().startswith("MLE τ =") and "±" in lab and "p =" in lab for lab in labels)
    assert any(lab.strip().startswith("LS τ =") and "±" in lab for lab in labels)
    fig.savefig(tmp_path / "m.png")
    assert (tmp_path / "m.png").stat().st_size > 10000


def test_hdf5_tau_group(debris_file):
    """Each point holds a tau group: scalar attributes for plain h5py readers and the
    whole report as JSON, equal to tau_report with the stored resample counts."""
    points, _ = read_sweep_h5(debris_file)
    with h5py.File(debris_file, "r") as f:
        g = f["points/p0000/tau"]
        assert g.attrs["n_gof"] == STORED_OPTIONS.n_gof and g.attrs["s_min"] == 2
        rep = json.loads(g["report_json"][()])
        assert g.attrs["mle_s_lo"] == rep["mle"]["s_lo"] >= 2
        assert g.attrs["mle_tau"] == pytest.approx(rep["mle"]["tau"])
        assert 0 <= g.attrs["mle_p_gof"] <= 1 and np.isfinite(g.attrs["lr_lognormal_R"])
        assert g.attrs["agree"] in (0, 1)
    again = tau_report(points[0], options=AnalysisOptions(n_boot=200, n_gof=STORED_OPTIONS.n_gof))
    assert again["mle"]["tau"] == pytest.approx(rep["mle"]["tau"], rel=1e-12)
    assert again["mle"]["p_gof"] == rep["mle"]["p_gof"]
