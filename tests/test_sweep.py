"""Sweep specs from TOML and the command line (no engine needed)."""

import pytest
from fraglab.cli import sweep_cmd
from fraglab.cli.main import OneLineErrorParser
from fraglab.engine.run.sweep import load_sweep_toml
from fraglab.engine.run.sweepgrid import SweepSpec
from fraglab.engine.spec import SpecError


def parse(argv):
    parser = OneLineErrorParser(prog="fraglab")
    sub = parser.add_subparsers(dest="command", parser_class=OneLineErrorParser)
    sweep_cmd.register(sub)
    return parser.parse_args(["sweep"] + argv)


def test_example_specs_load_and_validate():
    """Both example files give valid SweepSpecs (ranges "a:b:n" expanded)."""
    for name, n in (
        ("examples/sweep_small.toml", 2 * 9 * 20),
        ("examples/sweep_tiny.toml", 3 * 4),
        ("examples/transition_H3.toml", 6 * 3),
    ):
        spec, out, jobs = sweep_cmd.build_sweep_spec(parse(["--spec", name]))
        assert spec.n_tasks == n and out.endswith(".h5")
    d = load_sweep_toml("examples/sweep_small.toml")
    assert d["velocities"] == pytest.approx([0.1 + 0.05 * i for i in range(9)])


def test_command_line_overrides_file():
    spec, out, jobs = sweep_cmd.build_sweep_spec(
        parse(
            [
                "--spec",
                "examples/sweep_small.toml",
                "--H",
                "7",
                "--v0",
                "0.2",
                "0.3:0.5:3",
                "--realisations",
                "3",
                "--L",
                "12",
                "--sound-speed",
                "1.5",
                "--set",
                "control.n_quiet=500",
                "--out",
                "x.h5",
                "--jobs",
                "2",
            ]
        )
    )
    assert spec.thicknesses == (7.0,) and spec.velocities == pytest.approx((0.2, 0.3, 0.4, 0.5))
    assert spec.realisations == 3 and spec.sample["L"] == 12 and spec.impact["sound_speed"] == 1.5
    assert spec.control["n_quiet"] == 500 and out == "x.h5" and jobs == 2


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["--H", "3", "--v0", "0.2", "--out", "x.h5"], "--realisations is required"),
        (["--H", "3", "--v0", "0.2", "--realisations", "0", "--out", "x.h5"], "realisations = 0 is out of range"),
        (["--H", "40", "--v0", "0.2", "--realisations", "2", "--out", "x.h5"], "sample.H = 40.0 is out of range"),
        (["--H", "3", "--v0", "9", "--realisations", "2", "--out", "x.h5"], "--v0 = 9 is out of range"),
        (["--H", "3", "--v0", "0.1:0.2:x", "--realisations", "2", "--out", "x.h5"], "is not valid: use a:b:n"),
        (
            ["--H", "3", "--v0", "0.2", "--realisations", "2", "--set", "impact.bogus=1", "--out", "x.h5"],
            "unknown field",
        ),
        (["--H", "3", "--v0", "0.2", "--realisations", "2"], "--out is required"),
        (
            ["--H", "3", "--v0", "0.2", "--realisations", "2", "--out", "x.h5", "--jobs", "0"],
            "--jobs = 0 is out of range",
        ),
        (["--spec", "does/not/exist.toml"], "cannot be read"),
    ],
)
def test_bad_arguments_give_one_line(argv, needle, capsys, tmp_path, monkeypatch):
    """Every bad value gives one line naming the argument and its allowed range, exit 2."""
    monkeypatch.chdir(tmp_path)  # nothing may ever be written into the repository
    assert sweep_cmd.cmd_sweep(parse(argv)) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and needle in err, err


def test_dry_run(capsys):
    assert sweep_cmd.cmd_sweep(parse(["--spec", "examples/sweep_tiny.toml", "--dry-run"])) == 0
    assert "12 realisations" in capsys.readouterr().out


def test_the_cost_model_follows_the_time_step():
    """realisation_seconds: the packing's share is fixed, the stepping's goes as 1/dt (its step
    count; the caps and quiet windows are times), and the whole as N^1.43 with N ~ L^2 H."""
    from fraglab.engine.run.sweepgrid import COST_REF_S, PACKING_SHARE, SweepSpec, realisation_seconds

    assert realisation_seconds(30.0, 3.0) == pytest.approx(COST_REF_S)
    assert realisation_seconds(30.0, 3.0, dt=0.04) == pytest.approx(
        COST_REF_S * (PACKING_SHARE + (1 - PACKING_SHARE) / 2)
    )
    assert realisation_seconds(30.0, 15.0) / realisation_seconds(30.0, 3.0) == pytest.approx(5**1.43)
    fast = SweepSpec([3.0, 15.0], [0.2, 0.4], 3, control={"dt": 0.04})
    slow = SweepSpec([3.0, 15.0], [0.2, 0.4], 3)
    assert fast.core_seconds() / slow.core_seconds() == pytest.approx(PACKING_SHARE + (1 - PACKING_SHARE) / 2)


def test_bad_toml(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text("thicknesses = [3\n")
    assert sweep_cmd.cmd_sweep(parse(["--spec", str(p)])) == 2
    assert "is not valid TOML" in capsys.readouterr().err


def test_foreign_output_file_is_not_overwritten(tmp_path, capsys):
    """Resuming into a file of another sweep is refused (its realisations are not part of
    this sweep), naming --out; --overwrite is the way to start over."""
    from fraglab.engine.analysis.synthetic import synthetic_point
    from fraglab.engine.run.results_file import write_results

    out = tmp_path / "other.h5"
    write_results(out, [synthetic_point(3, 0.2, 2, L=8)])
    before = out.read_bytes()
    rc = sweep_cmd.cmd_sweep(
        parse(
            [
                "--H",
                "3",
                "--v0",
                "0.2",
                "--realisations",
                "1",
                "--L",
                "6",
                "--sound-speed",
                "1.5",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
    )
    assert rc == 2 and "not part of this sweep" in capsys.readouterr().err
    assert out.read_bytes() == before


def test_grid_from_flags_is_the_one_reading_of_the_grid_flags():
    """fraglab sweep, fraglab submit and the web form build the grid through grid_from_flags:
    ranges parsed (a:b:n, a,b,c), flags over the spec file, overrides applied."""
    from fraglab.engine.run.sweepgrid import grid_from_flags

    base = {"thicknesses": [9.0], "sample": {"dd": 0.1}, "realisations": 4}
    d = grid_from_flags(
        base, H=["3:5:2"], v0=["0.1,0.2", "0.5"], seed=7, L=20.0, sound_speed=1.5, overrides=["control.n_quiet=100"]
    )
    assert d == {
        "thicknesses": [3.0, 5.0],
        "velocities": [0.1, 0.2, 0.5],
        "realisations": 4,
        "seed": 7,
        "sample": {"dd": 0.1, "L": 20.0},
        "impact": {"sound_speed": 1.5},
        "control": {"n_quiet": 100},
    }
    assert base == {"thicknesses": [9.0], "sample": {"dd": 0.1}, "realisations": 4}  # not modified


@pytest.mark.parametrize(
    "d,field",
    [
        ({"thicknesses": [3, 3.0], "velocities": [0.1], "realisations": 1}, "thicknesses"),
        ({"thicknesses": [3], "velocities": [0.1, 0.1], "realisations": 1}, "velocities"),
        ({"thicknesses": [3], "velocities": [0.1], "realisations": 0}, "realisations"),
        ({"thicknesses": [3], "velocities": [0.1], "realisations": 1, "sample": {"L": -3}}, "sample.L"),
        ({"thicknesses": [3], "velocities": [0.1], "realisations": 1, "sample": {"H": 3}}, "sample"),
    ],
)
def test_spec_errors_carry_the_field_they_name(d, field):
    with pytest.raises(SpecError) as exc:
        SweepSpec.from_dict(d).validate()
    assert exc.value.field == field and field.split(".")[-1] in str(exc.value)
