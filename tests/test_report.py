"""fraglab report (engine/report, cli/report_cmd.py) on synthetic sweep files with known
answers (engine.analysis.synthetic): a planted v_c(H) = 0.2 (H/3)^0.3 and tau = 2, files
of two model versions or two sound speeds refused, shared realisations counted once, and
the CLI writing every file of the report."""

import json
import math
import re

import numpy as np
import pytest
from fraglab.engine.analysis import stored
from fraglab.engine.analysis.options import AnalysisOptions
from fraglab.engine.analysis.synthetic import synthetic_point
from fraglab.engine.report import ITEM_FILES, ReportInputError, build_report, pool_sweeps
from fraglab.engine.report.cost import core_seconds, cost_by_thickness
from fraglab.engine.run.results_file import write_results

ALPHA, VC3, TAU = 0.3, 0.2, 2.0
#: velocities as multiples of each thickness's planted v_c
FACTORS = (0.4, 0.55, 0.7, 0.8, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0)
C = 1.9


def point(H, v0, R, *, seed=1, c=C, version=None, L=8.0):
    p = synthetic_point(H, v0, R, L=L, tau=TAU, v_c3=VC3, alpha=ALPHA, seed=seed)
    p.realisations["sound_speed"][:] = c
    p.realisations["wall_time"][:] = 36.0
    if version:
        p.realisations["model_version"][:] = version
    return p


def spec_attrs(H, v0s, R, seed=1):
    return {
        "sweep_spec": json.dumps(
            {
                "thicknesses": [H],
                "velocities": list(v0s),
                "realisations": R,
                "seed": seed,
                "sample": {"L": 8.0},
                "impact": {"sound_speed": C},
                "material": {},
                "control": {"n_quiet": 500},
            }
        )
    }


@pytest.fixture(scope="module")
def cheap_writes():
    """The tau reports that a results file stores with every point, at the smallest cost."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(stored, "STORED_OPTIONS", AnalysisOptions(n_boot=0, n_gof=0))
        yield


def write_campaign(d, Hs, factors, R):
    d.mkdir()
    for H in Hs:
        v0s = [round(VC3 * (H / 3) ** ALPHA * f, 4) for f in factors]
        write_results(d / f"H{H}.h5", [point(H, v, R) for v in v0s], attrs=spec_attrs(H, v0s, R))
    return d


@pytest.fixture(scope="module")
def planted(tmp_path_factory, cheap_writes):
    """Three thicknesses, 20 realisations at ten velocities each: the numbers (no figures)."""
    d = write_campaign(tmp_path_factory.mktemp("planted") / "campaign", (3, 6, 12), FACTORS, 20)
    return build_report(d, d.parent / "out", AnalysisOptions(n_boot=30, n_gof=0, collapse_boot=5), figures=False)


def test_planted_alpha_is_recovered(planted):
    it = planted["numbers"]["items"]
    assert it["1"]["fit_thicknesses"] == [3.0, 6.0, 12.0]
    fit = it["1"]["fit"]
    assert abs(fit["exponent"] - ALPHA) < 2 * fit["err"], fit
    assert fit["dof"] == 1 and 0 <= fit["p_chi2"] <= 1
    for t in it["1"]["v_c"]:
        assert t["interior"] and t["v_c_err"] > 0
    col = it["2"]["fit"]["mp"]
    assert col["alpha_err"] > 0 and it["2"]["alpha_agreement"]["z"] is not None
    row = next(r for r in it["8"]["rows"] if r["quantity"] == "alpha from v_c ~ H^alpha")
    assert row["value"] == fit["exponent"] and "chi2/dof" in row["note"]


def test_planted_split_velocity_scales_as_v_c(planted):
    """The synthetic residue holds 1 - f = exp(-(v0/v_c)^3) of the particles (engine.analysis.
    synthetic), far more than any other fragment near v_c, so <m_max/M_tot> = 1/2 at
    v_split = (ln 2)^(1/3) v_c = 0.885 v_c for every H (linear interpolation between the grid's
    0.8 and 0.9 v_c gives 0.8846), and v_split ~ H^alpha with the planted alpha."""
    it = planted["numbers"]["items"]["1"]
    for t in it["v_c"]:
        planted_vc = VC3 * (t["H"] / 3) ** ALPHA
        assert t["v_split"] / planted_vc == pytest.approx(0.8846, rel=0.02), t
        assert t["v_split_cell"] == pytest.approx([0.8 * planted_vc, 0.9 * planted_vc], rel=1e-3)
        assert t["v_split_err"] >= 0
    assert it["fit_split_thicknesses"] == [3.0, 6.0, 12.0]
    assert it["fit_split"]["exponent"] == pytest.approx(ALPHA, abs=0.02)
    row = next(r for r in planted["numbers"]["items"]["8"]["rows"] if r["quantity"] == "alpha from v_split ~ H^alpha")
    assert row["value"] == it["fit_split"]["exponent"]


def test_known_tau_is_recovered_where_the_verdict_is_a_power_law(planted):
    it = planted["numbers"]["items"]["3"]
    quoted = [a["verdict_at_v_c"] for a in it["at"] if a["verdict_at_v_c"]["kind"] == "power_law"]
    assert len(quoted) >= 2
    for v in quoted:
        assert abs(v["tau"] - TAU) < 3 * v["err"], v
    for r in it["tau_v0"]:  # a tau only where the verdict quotes one
        if r["verdict"]["kind"] not in ("power_law", "cutoff"):
            assert r["verdict"]["tau"] is None and r["ls_tau"] is None
    assert {r["H"] for r in it["mean_rescaling"]} == {3.0, 6.0, 12.0}


def test_no_nan_in_any_text(planted):
    out = planted["out_dir"]
    for name in ["report.md", *ITEM_FILES.values()]:
        text = open(f"{out}/{name}", encoding="utf-8").read()
        assert not re.search(r"\bnan\b|\binf\b", text, re.I), name
    json.loads(open(planted["json"]).read())  # strict JSON: no NaN
    assert "not determined" in open(f"{out}/5_velocity_collapse.md", encoding="utf-8").read()


def test_cost_and_commands(planted):
    it = planted["numbers"]["items"]["7"]
    assert [r["core_hours"] for r in it["by_H"]] == pytest.approx([200 * 36 / 3600] * 3)
    cmd = it["files"][0]["command"]
    assert cmd.startswith("fraglab sweep --H 12 --v0 ") and "--realisations 20 --seed 1 --L 8" in cmd
    assert "--sound-speed 1.9" in cmd and "--set control.n_quiet=500" in cmd and cmd.endswith("--out H12.h5")


def test_cost_counts_cpu_time_where_recorded_else_wall_time():
    """A realisation's core-seconds are its CPU time; files from before fraglab 0.6.2 hold 0 there
    and fall back to the wall time; one with neither is left untimed."""
    p = point(3, 0.2, 5)
    p.realisations["cpu_time"][:] = [10.0, 0.0, 20.0, np.nan, 0.0]
    p.realisations["wall_time"][:] = [36.0, 36.0, 36.0, 36.0, 0.0]
    seconds, by_cpu = core_seconds([p])
    assert sorted(seconds) == [10.0, 20.0, 36.0, 36.0] and by_cpu == 2
    row = cost_by_thickness([p])["by_H"][0]
    assert (row["realisations"], row["timed"], row["cpu_timed"]) == (5, 4, 2)
    assert row["core_hours"] == pytest.approx(102.0 / 3600)


def test_files_sharing_realisations_are_pooled_once(tmp_path, cheap_writes):
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    write_results(a, [point(3, 0.2, 4), point(3, 0.3, 4)])
    # b: the same 0.3 c realisations (one file seeded from the other) and 3 new ones at 0.2 c
    write_results(b, [point(3, 0.3, 4), point(3, 0.2, 3, seed=2)])
    pooled = pool_sweeps([tmp_path])
    assert [(p.v0, p.n_realisations) for p in pooled.points] == [(0.2, 7), (0.3, 4)]
    assert pooled.n_duplicates == 4 and pooled.duplicates_by_file == {str(a): 0, str(b): 4}
    assert len(set(np.concatenate([p.realisations["spec_hash"] for p in pooled.points]))) == 11
    assert pooled.points[0].fragment_mass.size == pooled.points[0].realisation_offsets[-1]


@pytest.mark.parametrize("kind", ["model version", "sound speed"])
def test_mixed_files_are_refused(tmp_path, cheap_writes, capsys, kind):
    from fraglab.cli.main import main

    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    write_results(a, [point(3, 0.2, 2, version="fraglab-model-5")])
    other = {"version": "fraglab-model-6"} if kind == "model version" else {"c": 1.7, "version": "fraglab-model-5"}
    write_results(b, [point(5, 0.2, 2, **other)])
    with pytest.raises(ReportInputError, match=kind.split()[-1]) as e:
        pool_sweeps([a, b])
    assert str(a) in str(e.value) and str(b) in str(e.value)
    assert ("fraglab-model-6" if kind == "model version" else "c = 1.7") in str(e.value)
    assert main(["report", str(a), str(b), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fraglab: error:") and str(b) in err[0]
    assert not (tmp_path / "out").exists()


def test_missing_input_is_a_usage_error(tmp_path, capsys):
    from fraglab.cli.main import main

    assert main(["report", str(tmp_path / "none.h5"), "-o", str(tmp_path / "out")]) == 2
    assert main(["report", str(tmp_path), "-o", str(tmp_path / "out")]) == 2  # a directory without *.h5
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "none.h5: no such file" in err[0] and "holds no sweep file" in err[1]


def test_cli_writes_every_file(tmp_path, cheap_writes, capsys):
    """Two thicknesses, five velocities, five realisations: every table, figure and the JSON."""
    from fraglab.cli.main import main

    d = write_campaign(tmp_path / "campaign", (3, 6), (0.4, 0.7, 1.0, 1.4, 2.0), 5)
    out = tmp_path / "report"
    assert main(["report", str(d), "-o", str(out), "--boot", "10", "--gof", "0", "--collapse-boot", "0"]) == 0
    text = capsys.readouterr().out
    expected = [
        "report.md",
        "report.json",
        *ITEM_FILES.values(),
        "critical_velocity.png",
        "thickness_collapse.png",
        "massdist_H3.png",
        "massdist_H6.png",
        "tau_v0.png",
        "mean_mass_rescaling.png",
        "subset_shares.png",
        "subsets_H3.png",
        "subsets_H6.png",
        "velocity_collapse_H3.png",
        "velocity_collapse_H6.png",
        "below_v_c.png",
        "below_v_c_massdist_H3.png",
        "below_v_c_massdist_H6.png",
        "regions_H3.png",
        "regions_H6.png",
    ]
    for name in expected:
        assert (out / name).stat().st_size > 0, name
        assert name in text
    assert "pooled 2 files: 10 points, 50 realisations" in text
    report = (out / "report.md").read_text(encoding="utf-8")
    for k in ITEM_FILES:
        assert f"\n## {k}. " in report
    pngs = {p.name for p in out.glob("*.png")}
    assert pngs <= {n for n in re.findall(r"\]\(([^)]+\.png)\)", report)}  # every figure is in the report
    numbers = json.loads((out / "report.json").read_text())
    assert set(numbers["items"]) == set("123456789") and numbers["inputs"]["sound_speed"] == C
    assert not math.isnan(numbers["items"]["7"]["total_core_hours"])


def test_a_sweep_under_way_is_reported_as_preliminary():
    """A resumable partial file (complete = False) is named in the inputs as under way, with its
    counts, and the report says its thicknesses are preliminary; a finished one is complete."""
    from fraglab.engine.report.build import md_inputs, sweep_state

    assert sweep_state({"complete": True, "n_done": 45, "n_tasks": 45}) == "complete"
    assert sweep_state({"complete": False, "n_done": 24, "n_tasks": 45}) == "under way: 24 of 45"
    assert sweep_state({}) == "not recorded"
    files = [
        {"path": "H3.h5", "points": 14, "realisations": 140, "duplicates_left_out": 0, "sweep_state": "complete"},
        {
            "path": "H11.h5",
            "points": 5,
            "realisations": 24,
            "duplicates_left_out": 0,
            "sweep_state": "under way: 24 of 45",
        },
    ]
    inp = {
        "files": files,
        "sound_speed": C,
        "model_version": "m",
        "thicknesses": [3.0, 11.0],
        "points": 19,
        "realisations": 164,
        "duplicates_left_out": 0,
        "parameters": {"n_boot": 1, "n_gof": 0, "n_gof_classes": 0, "collapse_boot": 0, "seed": 0},
    }
    text = md_inputs(inp)
    assert "| H11.h5 | 5 | 24 | 0 | under way: 24 of 45 |" in text and "**Preliminary**: H11.h5 is a sweep" in text
    assert "Preliminary" not in md_inputs({**inp, "files": files[:1]})
