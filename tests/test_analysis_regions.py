"""Regions of the plate (engine/analysis/regions.py, docs/analysis.md "Regions of the plate"):
places from the impact site, the bounding-box fallback, the destroyed-zone rule, tau per
region on planted regions with known exponents, and a small realisation whose centres of
mass are known by construction."""

import numpy as np
import pytest
from fraglab.engine import RealisationSpec, run_realisation
from fraglab.engine.analysis.options import AnalysisOptions
from fraglab.engine.analysis.point import PointData
from fraglab.engine.analysis.regions import (
    SOURCE_BBOX,
    SOURCE_COM,
    destroyed_zone,
    fragment_places,
    parse_regions,
    region_index,
    region_names,
    region_split,
)
from fraglab.engine.analysis.synthetic import region_point
from fraglab.engine.io.results_io import read_sweep_h5
from fraglab.engine.model.fragments import identify
from fraglab.engine.run.golden import SPECS
from fraglab.engine.run.results_file import write_results


@pytest.fixture(scope="module")
def planted():
    """tau = 3.0 inside r < 8 (83 % single spheres, 1/zeta(3) truncated), 1.6 outside (about 46 %)."""
    return region_point(10, r_d=8.0, tau_inner=3.0, tau_outer=1.6, seed=1)


def test_places_from_a_known_centre_and_site():
    """Two fragments of one realisation: r_plane = |(dx, dy)|, r_3d = |d|, depth from the face x1 = X1 - x."""
    p = PointData.from_arrays(3.0, 0.3, [np.array([2.0, 1.0])])
    p.fragment_com = np.array([[7.0, 5.0, 2.0], [10.0, 1.0, 1.0]])
    p.impact_site = np.array([[10.0, 5.0, 1.0]])
    p.sample_bbox = np.array([[0.0, 10.0, 0.0, 10.0, 0.0, 3.0]])
    p.realisations["impact_face"] = np.array(["x1"], dtype=object)
    pl = fragment_places(p)
    assert pl["source"] == SOURCE_COM
    np.testing.assert_allclose(pl["r_plane"], [3.0, 4.0])
    np.testing.assert_allclose(pl["r_3d"], [np.sqrt(10.0), 4.0])
    np.testing.assert_allclose(pl["depth"], [3.0, 0.0])


def test_bbox_fallback_uses_box_centres_and_the_face_centre():
    """Without a recorded centre of mass: the box centre, and the centre of the face x0 of the
    sample box as the site; the face, not recorded, is the default and the text says so."""
    p = PointData.from_arrays(3.0, 0.3, [np.array([2.0, 1.0])])
    p.fragment_bbox = np.array([[2.0, 4.0, 4.0, 8.0, 0.0, 2.0], [1.0, 1.0, 6.0, 6.0, 1.0, 1.0]])
    p.sample_bbox = np.array([[0.0, 10.0, 0.0, 12.0, 0.0, 2.0]])
    pl = fragment_places(p)
    assert pl["source"] == SOURCE_BBOX and "x0, the default, assumed" in pl["site_source"]
    np.testing.assert_allclose(pl["r_plane"], [3.0, 1.0])  # centres (3, 6, 1), (1, 6, 1); site (0, 6, 1)
    np.testing.assert_allclose(pl["depth"], [3.0, 1.0])


def test_boundaries_are_parsed_and_checked():
    assert parse_regions("0,8,16") == (0.0, 8.0, 16.0)
    assert parse_regions("8, 16") == (0.0, 8.0, 16.0)
    assert parse_regions("auto") == "auto" and parse_regions("none") is None
    for bad in ("8,4", "x", "-1,2", "0,0", "nan"):
        with pytest.raises(ValueError, match="regions"):
            parse_regions(bad)
    np.testing.assert_array_equal(region_index([0.0, 7.9, 8.0, 30.0], (0.0, 8.0, 16.0)), [0, 0, 1, 2])
    assert region_names((0.0, 8.0)) == ["r_plane in [0, 8)", "r_plane >= 8"]


def test_destroyed_zone_rule_on_a_planted_step(planted):
    """Single-sphere fraction 0.83 for r < 8 and about 0.46 beyond: with rings of 2 <d> the ring
    [6, 8) is all inside and [8, 10) all outside, so the rule's interpolation between their
    centres puts r_d in [7, 9]; the bootstrap error is far below the ring width."""
    dz = destroyed_zone(planted, n_boot=100)
    assert 7.0 <= dz["r_d"] <= 9.0
    assert 0 < dz["err"] < 1.0
    prof = dict(zip(dz["profile"]["r"], dz["profile"]["single_fraction"]))
    assert prof[1.0] > 0.78 and prof[11.0] < 0.55


def test_destroyed_zone_is_not_placed_without_a_drop():
    """One population everywhere (tau = 3, 83 % single spheres): no ring falls below 0.75."""
    p = region_point(5, tau_inner=3.0, tau_outer=3.0, seed=2)
    assert destroyed_zone(p, n_boot=0)["r_d"] is None
    split = region_split(p, AnalysisOptions(n_boot=10, n_gof=0, compare=False))
    assert split["boundaries"] == [0.0] and len(split["regions"]) == 1


def test_tau_per_region_recovers_the_planted_exponents(planted):
    """Given boundaries at the planted radius: each region's verdict is a power law with the
    planted tau within 2 bootstrap errors; the shares are those of the construction (600 and
    400 fragments per realisation); the whole point's p(m) is the sum of two slopes."""
    split = region_split(planted, AnalysisOptions(regions=(0.0, 8.0), n_boot=100, n_gof=100))
    inner, outer = split["regions"]
    assert split["source"] == SOURCE_COM and split["rule"] == "given"
    for reg, tau in ((inner, 3.0), (outer, 1.6)):
        v = reg["verdict"]
        assert v["kind"] == "power_law", v["text"]
        assert abs(v["tau"] - tau) < 2 * v["err"], (v["tau"], v["err"], tau)
    assert inner["fragment_share"] == pytest.approx(0.6) and outer["fragment_share"] == pytest.approx(0.4)
    rid = planted.realisation_index
    inside = fragment_places(planted)["r_plane"] < 8.0
    want = np.mean(np.bincount(rid[inside], planted.fragment_mass[inside], 10) / 5000.0)
    assert inner["mass_share"] == pytest.approx(want)
    assert inner["single_fraction"] > outer["single_fraction"] + 0.3


def test_auto_regions_recover_the_planted_exponents(planted):
    """The automatic boundary (r_d of the rule, in [7, 9]) leaves each region dominated by one
    population: tau within 2 errors of 3.0 and 1.6 (a few outer fragments of the ring at r_d
    move in or out)."""
    split = region_split(planted, AnalysisOptions(n_boot=100, n_gof=0))
    assert split["destroyed_zone"]["r_d"] == split["boundaries"][1]
    for reg, tau in zip(split["regions"], (3.0, 1.6)):
        assert abs(reg["verdict"]["tau"] - tau) < 2 * reg["verdict"]["err"]


def test_realisation_records_centres_of_mass_and_site(tmp_path):
    """A golden realisation: the mass-weighted mean of the fragment centres is the sample's centre
    of mass (sum_f m_f c_f = sum_i m_i r_i); a single sphere's centre is its box centre; the
    site is the t = 0 centre of a sphere on the face x0; all of it survives the HDF5 file, and
    the fallback read of the same fragments agrees exactly for single spheres."""
    r = run_realisation(RealisationSpec.from_dict(SPECS[0]))
    assert r.impact_face == "x0" and r.fragment_com.shape == (r.n_fragments, 3)
    one = r.fragment_size == 1
    bb = r.fragment_bbox
    np.testing.assert_allclose(r.fragment_com[one], 0.5 * (bb[one, 0::2] + bb[one, 1::2]), atol=1e-12)
    assert r.sample_bbox[0] <= r.impact_site[0] < r.sample_bbox[0] + 0.6
    path = tmp_path / "one.h5"
    write_results(path, [(3.0, 0.3, [r])])
    (p,), _ = read_sweep_h5(path)
    np.testing.assert_array_equal(p.fragment_com, r.fragment_com)
    np.testing.assert_array_equal(p.impact_site[0], r.impact_site)
    old = PointData.from_results(3.0, 0.3, [r])
    old.fragment_com = old.impact_site = None  # a file of format 1
    assert fragment_places(old)["source"] == SOURCE_BBOX
    np.testing.assert_allclose(fragment_places(old)["depth"][one], fragment_places(p)["depth"][one], atol=1e-12)


def test_identify_centres_of_mass_by_construction():
    """Four spheres on a line, the beam 1-2 broken: fragments {0, 1} and {2, 3}, centres the
    mass-weighted means of their positions."""
    pos = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0]])
    mass = np.array([1.0, 3.0, 2.0, 2.0])
    fr = identify(pos, mass, np.array([0, 1, 2]), np.array([1, 2, 3]), np.array([True, False, True]))
    np.testing.assert_allclose(fr.com[:, 0], [0.75, 2.5])
    np.testing.assert_allclose(fr.mass, [4.0, 4.0])


def test_cli_analyze_json_and_plot_give_the_region_split(tmp_path, planted, capsys):
    """``fraglab analyze --json`` gives each point its regions with tau and verdict; a bad
    --regions is a usage error naming it; ``fraglab plot --kind regions`` draws the figure."""
    import json

    from fraglab.cli.main import main

    path = tmp_path / "planted.h5"
    write_results(path, [planted])
    assert main(["analyze", str(path), "--json", "--boot", "20", "--gof", "0", "--no-classes", "--regions", "0,8"]) == 0
    (pt,) = json.loads(capsys.readouterr().out)["points"]
    regs = pt["regions"]["regions"]
    assert [r["name"] for r in regs] == ["r_plane in [0, 8)", "r_plane >= 8"]
    assert all(r["verdict"]["kind"] == "power_law" and r["tau"]["mle"]["tau"] for r in regs)
    assert abs(regs[0]["verdict"]["tau"] - 3.0) < 0.6 and abs(regs[1]["verdict"]["tau"] - 1.6) < 0.1
    assert main(["analyze", str(path), "--regions", "8,4"]) == 2
    assert "--regions" in capsys.readouterr().err
    out = tmp_path / "regions.png"
    assert main(["plot", str(path), "--kind", "regions", "-o", str(out)]) == 0 and out.stat().st_size > 0


def test_report_item_9_for_every_thickness(tmp_path):
    """``fraglab report`` on planted regions at H = 3 and 5: item 9 has every point with r_d in
    [7, 9] (the rule on the planted step at 8), both regions with their verdicts, and one
    figure per thickness."""
    from fraglab.engine.report import build_report

    for H in (3.0, 5.0):
        write_results(tmp_path / f"H{H:g}.h5", [region_point(6, H=H, v0=v, seed=3) for v in (0.2, 0.3, 0.4)])
    rep = build_report(tmp_path, tmp_path / "out", AnalysisOptions(n_boot=10, n_gof=0, collapse_boot=0))
    it = rep["numbers"]["items"]["9"]
    assert {(r["H"], r["v0"]) for r in it["rows"]} == {(H, v) for H in (3.0, 5.0) for v in (0.2, 0.3, 0.4)}
    for r in it["rows"]:
        assert 7.0 <= r["r_d"] <= 9.0 and len(r["regions"]) == 2
        assert r["regions"][0]["single_fraction"] > r["regions"][1]["single_fraction"]
    assert it["how"]["source"] == SOURCE_COM
    text = (tmp_path / "out" / "9_regions.md").read_text(encoding="utf-8")
    assert "regions_H3.png" in text and "regions_H5.png" in text and "power law, τ = " in text
    assert (tmp_path / "out" / "regions_H5.png").stat().st_size > 0


def test_cli_copies_of_the_region_names_agree():
    """The CLI keeps its own copies (its --help does not import the analysis): they must agree."""
    from fraglab.cli import analysis_cmd
    from fraglab.engine.analysis import regions
    from fraglab.engine.figures import plots

    assert analysis_cmd.REGION_VARIABLES == regions.VARIABLES
    assert set(analysis_cmd.PLOT_KINDS) == set(plots.KINDS)
