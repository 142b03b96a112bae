"""The sweep summary and the analyze/plot commands on a synthetic sweep file (no engine)."""

import json

import pytest
from fraglab.cli import analysis_cmd
from fraglab.cli.main import OneLineErrorParser
from fraglab.engine.analysis import PointData, sweep_summary
from fraglab.engine.analysis.options import AnalysisOptions
from fraglab.engine.analysis.synthetic import synthetic_sweep
from fraglab.engine.io.results_io import read_sweep_h5
from fraglab.engine.run.results_file import write_results


def run_cli(argv):
    """The analyze/plot subcommands through their own parser (as fraglab.cli.main builds it)."""
    parser = OneLineErrorParser(prog="fraglab")
    sub = parser.add_subparsers(dest="command", parser_class=OneLineErrorParser)
    analysis_cmd.register(sub)
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.fixture(scope="module")
def synth_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("synth") / "synth.h5"
    pts = synthetic_sweep(Hs=(3.0, 5.0), v0s=(0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5), realisations=10, L=14)
    write_results(path, pts, {"sweep_seed": 0})
    return path


def test_summary_is_json_and_accepts_both_inputs(synth_file):
    """sweep_summary takes read_sweep_h5's points or (H, v0, list[RealisationResult]) triples,
    gives the same numbers, and is strict JSON (no NaN)."""
    points, attrs = read_sweep_h5(synth_file)
    # classes=False: the per-class tau reports (tests/test_analysis_classes_master.py) triple the cost
    a = sweep_summary(points, AnalysisOptions(n_boot=50, collapse_boot=5, classes=False))
    triples = [(p.H, p.v0, p.to_results()) for p in points]
    b = sweep_summary(triples, AnalysisOptions(n_boot=50, collapse_boot=5, classes=False))
    c = sweep_summary((points, attrs), AnalysisOptions(n_boot=50, collapse_boot=5, classes=False))
    text = json.dumps(a, allow_nan=False)
    assert json.dumps(b, allow_nan=False) == text == json.dumps(c, allow_nan=False)
    assert a["n_points"] == 14 and a["thicknesses"] == [3.0, 5.0]
    row = a["points"][0]
    for key in (
        "realisations",
        "n_fragments",
        "M2_over_M1_mp",
        "M2_over_M1_mp_err",
        "M2_over_M1_Mtot",
        "largest_fraction",
        "tau_mle",
        "tau_ls",
        "class_fraction",
        "class_mass_fraction",
    ):
        assert key in row
    assert row["realisations"] == 10
    mle = a["points"][3]["tau_mle"]
    assert {"tau", "err", "s_lo", "s_hi", "mu_lo", "mu_hi", "method"} <= set(mle)
    # the synthetic sizes follow s^-1.8 below the cutoff: the MLE sees it
    assert mle["tau"] == pytest.approx(1.8, abs=0.15)
    for t in a["thickness"]:
        assert t["interior"] and t["v_c"] is not None and t["v_c_err"] is not None
    assert "collapse" in a and {"mp", "Mtot"} <= set(a["collapse"]["fit"])
    # beta in M_tot units is beta in m_p units minus 1 (M_tot ~ N m_p ~ H), up to the v0 grid
    f = a["collapse"]["fit"]
    assert f["Mtot"]["beta"] == pytest.approx(f["mp"]["beta"] - 1.0, abs=0.05)


def test_summary_single_point_and_single_fragment():
    """Degenerate sweeps still summarise: one point, realisations with one fragment each."""
    p = PointData.from_arrays(3, 0.1, [[100.0], [99.0]], mean_particle_mass=1.0)
    s = sweep_summary([p])
    assert s["points"][0]["M2_over_M1_mp"] == 0.0
    assert s["points"][0]["tau_mle"] is None and "collapse" not in s
    json.dumps(s, allow_nan=False)


def test_analyze_table_and_json(synth_file, capsys):
    assert run_cli(["analyze", str(synth_file), "--boot", "20"]) == 0
    out = capsys.readouterr().out
    assert "v_c =" in out and "verdict on p(s)" in out and "collapse fit" in out
    assert run_cli(["analyze", str(synth_file), "--json", "--boot", "20", "--no-classes"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["n_points"] == 14 and data["file"]["format"] == "fraglab-sweep"
    assert "tau_classes" not in data["points"][0]


def test_analyze_errors_are_one_line(tmp_path, capsys):
    assert run_cli(["analyze", str(tmp_path / "missing.h5")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no such file" in err
    bad = tmp_path / "bad.h5"
    bad.write_text("not hdf5")
    assert run_cli(["analyze", str(bad)]) == 2
    assert capsys.readouterr().err.strip().count("\n") == 0


@pytest.mark.parametrize("kind", ["massdist", "moments", "subsets", "collapse"])
def test_plot_kinds(synth_file, tmp_path, kind, capsys):
    """Every figure kind renders to a non-trivial PNG."""
    out = tmp_path / f"{kind}.png"
    assert run_cli(["plot", str(synth_file), "--kind", kind, "-o", str(out)]) == 0
    assert out.stat().st_size > 10000
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_rejects_unknown_H(synth_file, tmp_path, capsys):
    assert run_cli(["plot", str(synth_file), "--H", "7", "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "--H = 7" in err and "3, 5" in err
