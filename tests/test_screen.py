"""Issue 33 item 2: a screen of the model's open choices through a command of the product: a
TOML of variants x thicknesses x velocities, run with the same seeds into one sweep file per
variant, resumable, compared by ``fraglab report``."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import h5py
import pytest
from fraglab.engine.analysis.options import AnalysisOptions
from fraglab.engine.report import build_report
from fraglab.engine.report.screen import two_point_alpha
from fraglab.engine.run.screen import ATTR_VARIANT, load_screen_toml, run_screen
from fraglab.engine.run.sweepgrid import SweepFileError

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "fraglab.cli.main"]

TINY = """
[sweep]
H = [3, 4]
v0 = [0.2, 0.6]
realisations = 2
seed = 5
sample = { L = 6 }
impact = { sound_speed = 1.5 }
control = { max_steps = 1500 }

[variants.base]

[variants.no-losses]
material = { zeta_n = 0.0, gamma_t = 0.0 }
"""


def _write(tmp_path, text: str) -> Path:
    p = tmp_path / "tiny.toml"
    p.write_text(text)
    return p


def test_the_example_screen_reads_and_each_variant_lays_its_overrides_over_the_grid():
    screen = load_screen_toml(ROOT / "examples" / "screen_contacts.toml")
    sweeps = dict((v.name, s) for v, s in screen.sweeps())
    assert list(sweeps) == ["model-6", "no-normal-damping", "no-viscous-friction", "no-contact-losses"]
    assert sweeps["no-contact-losses"].material == {"zeta_n": 0.0, "gamma_t": 0.0}
    assert sweeps["model-6"].material == {} and sweeps["model-6"].sample == {"L": 30}
    # the same grid and seeds: the realisations are paired across variants
    seeds = {name: [t.seed for *_, t in s.tasks()] for name, s in sweeps.items()}
    assert len({tuple(v) for v in seeds.values()}) == 1


@pytest.mark.parametrize(
    "text, message",
    [
        (TINY.replace("[variants.base]", "[variants.base]\nmaterail = { mu = 0.1 }"), "did you mean 'material'"),
        (TINY.replace("[variants.base]", '[variants."a b"]'), "variant name 'a b' is not valid"),
        (TINY.replace("zeta_n = 0.0", "zeta_n = -1.0"), "variant 'no-losses': material.zeta_n"),
        (TINY.replace("seed = 5", 'seed = 5\nout = "x.h5"'), "not a key of a screen's grid"),
        (TINY.split("[variants.base]")[0], "at least one [variants.NAME]"),
        (TINY.replace("[sweep]", "[sweeps]"), "unknown key 'sweeps'"),
    ],
)
def test_a_bad_screen_file_is_refused_naming_the_key(tmp_path, text, message):
    with pytest.raises(SweepFileError, match=message.replace("[", r"\[").replace(".", r"\.")):
        load_screen_toml(_write(tmp_path, text))


def test_two_point_alpha_of_a_known_power_law():
    """v = A H^alpha with alpha = 1/2: v(2) = 0.1, v(8) = 0.2 gives alpha = ln 2 / ln 4 = 0.5, and
    relative errors of 10 % at both ends sigma_alpha = sqrt(0.1^2 + 0.1^2) / ln 4."""
    rows = [
        {"H": 2.0, "v_c": 0.1, "v_c_err": 0.01},
        {"H": 4.0, "v_c": None, "v_c_err": None},
        {"H": 8.0, "v_c": 0.2, "v_c_err": 0.02},
    ]
    a = two_point_alpha(rows, "v_c")
    assert a["alpha"] == pytest.approx(0.5, rel=1e-12) and a["H"] == [2.0, 8.0]
    assert a["err"] == pytest.approx(math.sqrt(0.02) / math.log(4.0), rel=1e-12)
    assert two_point_alpha(rows[:2], "v_c")["alpha"] is None


@pytest.mark.timeout(900)
def test_a_tiny_screen_runs_resumes_and_is_compared_by_the_report(tmp_path):
    screen = load_screen_toml(_write(tmp_path, TINY))
    out = tmp_path / "screen"
    reports = run_screen(screen, out, jobs=1, progress=False)
    assert [(v.name, r.done, r.failed) for v, r in reports] == [("base", 8, []), ("no-losses", 8, [])]
    with h5py.File(out / "no-losses.h5") as f:
        assert f.attrs[ATTR_VARIANT] == "no-losses" and json.loads(f.attrs["screen_overrides"]) == {
            "material": {"gamma_t": 0.0, "zeta_n": 0.0}
        }
        seeds_b = sorted(int(s) for p in f["points"].values() for s in p["realisations/seed"][()])
    with h5py.File(out / "base.h5") as f:
        seeds_a = sorted(int(s) for p in f["points"].values() for s in p["realisations/seed"][()])
    assert seeds_a == seeds_b  # paired
    again = run_screen(screen, out, only=["base"], jobs=1, progress=False)
    assert [(v.name, r.done, r.skipped) for v, r in again] == [("base", 0, 8)]  # resumed, nothing recomputed

    rep = build_report(out, tmp_path / "report", AnalysisOptions(n_boot=20))
    names = [v["name"] for v in rep["numbers"]["variants"]]
    assert names == ["base", "no-losses"] and [Path(p).name for p in rep["figures"]] == ["screen.png"]
    for v in rep["numbers"]["variants"]:
        assert [r["H"] for r in v["rows"]] == [3.0, 4.0]
        for r in v["rows"]:  # two velocities: the maximum is at an edge, so no v_c, with a reason
            assert r["v_c"] is None and r["v_c_reason"]
        assert v["alpha_v_c"]["alpha"] is None and v["alpha_v_c"]["reason"]
    text = Path(rep["markdown"][0]).read_text()
    assert "| base |" in text and "not placed" in text
    cli = [*CLI, "report", str(out), "-o", str(tmp_path / "cli-report"), "--boot", "20"]
    r = subprocess.run(cli, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "compared the 2 variants of screen" in r.stdout and "base, no-losses" in r.stdout
    assert (tmp_path / "cli-report" / "screen.md").read_text() == text


def test_the_screen_command_dry_run_and_its_refusals(tmp_path):
    f = _write(tmp_path, TINY)
    r = subprocess.run([*CLI, "screen", str(f), "-o", str(tmp_path / "o"), "--dry-run"], capture_output=True, text=True)
    assert r.returncode == 0 and "variant base" in r.stdout and "variant no-losses" in r.stdout, r.stderr
    assert not (tmp_path / "o").exists()
    r = subprocess.run(
        [*CLI, "screen", str(f), "-o", str(tmp_path / "o"), "--variants", "nope"], capture_output=True, text=True
    )
    assert r.returncode == 2 and "'nope' is not a variant" in r.stderr
