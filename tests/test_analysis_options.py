"""AnalysisOptions (engine/analysis/options.py): one frozen object, checked on construction,
that reaches the leaves of the analysis (issue 36, step 3)."""

import dataclasses

import numpy as np
import pytest
from fraglab.engine.analysis import critical_velocity, sweep_summary
from fraglab.engine.analysis.options import STANDALONE, AnalysisOptions, OptionsError
from fraglab.engine.analysis.synthetic import synthetic_sweep
from fraglab.engine.analysis.taureport import class_tau_reports, tau_report


@pytest.mark.parametrize(
    ("field", "value", "says"),
    [
        ("n_boot", -1, "[0, 100000]"),
        ("n_boot", 100_001, "[0, 100000]"),
        ("n_boot", 2.5, "[0, 100000]"),
        ("n_boot", True, "[0, 100000]"),
        ("seed", -3, "[0, 9223372036854775807]"),
        ("n_gof", 20_001, "[0, 20000]"),
        ("n_gof_classes", -1, "[0, 20000]"),
        ("collapse_boot", 10_001, "[0, 10000]"),
        ("include_singles", 1, "True or False"),
        ("compare", "yes", "True or False"),
        ("region_by", "radius", "r_plane, r_3d, depth"),
        ("regions", "8,4", "must increase"),
    ],
)
def test_an_invalid_option_names_its_field_and_range(field, value, says):
    with pytest.raises(OptionsError) as exc:
        AnalysisOptions(**{field: value})
    assert str(exc.value).startswith(f"{field} = ")
    assert says in str(exc.value)
    assert isinstance(exc.value, ValueError)


def test_options_are_frozen_and_replace_checks_too():
    o = AnalysisOptions()
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.n_boot = 5  # type: ignore[misc]
    assert o.replace(n_boot=5).n_boot == 5 and o.n_boot == 200
    with pytest.raises(OptionsError, match="n_gof = "):
        o.replace(n_gof=-1)
    assert AnalysisOptions(regions="0,8").regions == (0.0, 8.0)
    assert AnalysisOptions(regions="none").regions is None
    assert AnalysisOptions(n_gof=50, n_gof_classes=200).class_n_gof == 50


def test_the_defaults_are_those_of_the_summary_and_of_a_standalone_estimator():
    o = AnalysisOptions()
    assert (o.n_boot, o.seed, o.n_gof, o.n_gof_classes, o.collapse_boot) == (200, 0, 1000, 200, 30)
    assert (o.include_singles, o.compare, o.classes, o.regions, o.region_by, o.velocity_collapse) == (
        False,
        True,
        True,
        "auto",
        "r_plane",
        True,
    )
    assert STANDALONE == AnalysisOptions(n_boot=500)


def _ratios():
    rng = np.random.default_rng(4)
    v = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    f = 1.0 - (v - 0.3) ** 2 / 0.1
    return v, [fv * (1 + 0.3 * rng.standard_normal(8)) for fv in f]


def test_a_non_default_seed_changes_the_bootstrap_error_and_n_boot_is_recorded():
    v, ratios = _ratios()
    a = critical_velocity(v, ratios, AnalysisOptions(n_boot=64))
    b = critical_velocity(v, ratios, AnalysisOptions(n_boot=64, seed=7))
    assert a["v_c"] == b["v_c"]  # the estimate does not resample
    assert a["err_stat"] != b["err_stat"]
    assert a["n_boot"] == b["n_boot"] == 64
    assert critical_velocity(v, ratios)["n_boot"] == 500  # STANDALONE


def test_one_options_object_reaches_the_tau_reports_of_the_summary():
    points = synthetic_sweep(Hs=(3.0,), v0s=(0.1, 0.2, 0.3), realisations=4)
    opts = AnalysisOptions(n_boot=30, n_gof=40, n_gof_classes=25, collapse_boot=0, regions=None, seed=3)
    summ = sweep_summary(points, opts)
    row = summ["points"][0]
    assert row["tau_mle"]["n_boot"] <= 30
    assert row["tau_mle"]["gof"]["n_gof"] <= 40
    assert all(
        r["mle"] is None or r["mle"]["gof"] is None or r["mle"]["gof"]["n_gof"] <= 25
        for r in row["tau_classes"].values()
    )
    # the same seed reaches the leaves: the summary's whole-point report is tau_report's
    direct = tau_report(points[0], options=opts)
    assert direct["mle"]["err"] == pytest.approx(row["tau_mle"]["err"])
    other = tau_report(points[0], options=opts.replace(seed=4))
    assert other["mle"]["err"] != direct["mle"]["err"]
    reps = class_tau_reports(points[0], options=opts)
    assert set(reps) == set(row["tau_classes"])
