"""Bad sweep input (issue 38 item 3): a thickness, velocity, realisation count or seed outside the
engine's bounds is refused on every path (the flags of `fraglab sweep` and `fraglab submit`, sweep
files, the Python API, the REST body and the web form) before a seed is derived, naming the flag,
the file's key or the field and the allowed range; a sweep file's unknown key is named, with the
key it may misspell.  (`fraglab run --out`: tests/test_cli_run.py.)"""

from __future__ import annotations

import html

import numpy as np
import pytest
from fastapi.testclient import TestClient
from fraglab.cli.main import main
from fraglab.engine.run.sweepgrid import FILE_KEYS, MAX_REALISATIONS, SweepSpec
from fraglab.engine.spec import H_BOUND, V0_BOUND, SpecError
from fraglab.service.app import create_app
from fraglab.service.auth import read_token
from fraglab.service.config import Settings

SEED_RANGE = "must be an integer in [0, 2^63)"
REALISATIONS_RANGE = f"must be an integer in [1, {MAX_REALISATIONS}]"
GOOD_FLAGS = {"--H": "3", "--v0": "0.2", "--realisations": "1"}
LOCAL = ("127.0.0.1", 40000)


@pytest.fixture
def no_seeds(monkeypatch):
    """A refused sweep derives no seed: numpy's SeedSequence, where the bad values used to end in
    a traceback, is not reached."""

    def refuse(*args, **kw):
        raise AssertionError("a seed was derived from a sweep that is refused")

    monkeypatch.setattr(np.random, "SeedSequence", refuse)


def cli(command: str, argv: list[str], tmp_path, monkeypatch, capsys) -> tuple[int, list[str]]:
    """Exit code and stderr lines of `fraglab COMMAND ARGV`: `sweep` as a dry run, `submit` to a
    port where no server listens (a refusal must come before it is asked)."""
    monkeypatch.chdir(tmp_path)
    where = ["--url", "http://127.0.0.1:1"] if command == "submit" else ["--out", "x.h5", "--dry-run"]
    try:
        rc = main([command, *argv, *where])
    except SystemExit as e:
        rc = e.code
    return rc, capsys.readouterr().err.strip().splitlines()


@pytest.mark.parametrize("command", ["sweep", "submit"])
@pytest.mark.parametrize(
    "flag, value, allowed",
    [
        ("--H", "-3", f"must be {H_BOUND.text()}"),
        ("--H", "1:3:3", f"must be {H_BOUND.text()}"),  # a range's values, one by one
        ("--v0", "9", f"must be {V0_BOUND.text()}"),
        ("--v0", "0", f"must be {V0_BOUND.text()}"),
        ("--realisations", "0", REALISATIONS_RANGE),
        ("--seed", "-1", SEED_RANGE),
        ("--seed", str(2**63), SEED_RANGE),
    ],
)
def test_a_flag_out_of_range_is_refused_naming_it(
    command, flag, value, allowed, no_seeds, tmp_path, monkeypatch, capsys
):
    argv = [x for k, v in {**GOOD_FLAGS, flag: value}.items() for x in (k, v)]
    rc, err = cli(command, argv, tmp_path, monkeypatch, capsys)
    shown = value.split(":")[0]
    assert rc == 2 and err == [f"fraglab: error: {flag} = {shown} is out of range: {allowed}"]


def test_the_message_is_the_one_of_fraglab_run(tmp_path, monkeypatch, capsys):
    """`fraglab run --H -3` and `fraglab sweep --H -3` say the same (but for argparse's prefix)."""
    rc, err = cli("sweep", ["--H", "-3", "--v0", "0.2", "-r", "1"], tmp_path, monkeypatch, capsys)
    assert rc == 2 and err == ["fraglab: error: --H = -3 is out of range: must be in [2, 200] <d>"]
    with pytest.raises(SystemExit) as e:
        main(["run", "--H", "-3"])
    assert e.value.code == 2 and capsys.readouterr().err.strip().endswith(err[0].removeprefix("fraglab: error: "))


BASE = "thicknesses = [3]\nvelocities = [0.2]\nrealisations = 1\n"


@pytest.mark.parametrize("command", ["sweep", "submit"])
@pytest.mark.parametrize(
    "text, message",
    [
        (
            "thicknesses = [-3]\nvelocities = [0.2]\nrealisations = 1\n",
            f"thicknesses = -3 is out of range: must be {H_BOUND.text()}",
        ),
        ('H = [3]\nv0 = "0:1:3"\nrealisations = 1\n', f"v0 = 0 is out of range: must be {V0_BOUND.text()}"),
        ("H = [3, 3.0]\nv0 = [0.2]\nrealisations = 1\n", "value 3.0 is repeated in H: each value must be given once"),
        (BASE.replace("= 1", "= 0"), f"realisations = 0 is out of range: {REALISATIONS_RANGE}"),
        (BASE + "seed = -1\n", f"seed = -1 is out of range: {SEED_RANGE}"),
        (BASE + "seed = 1.5\n", f"seed = 1.5 is out of range: {SEED_RANGE}"),
        (
            "thicknesses = 3\nvelocities = [0.2]\nrealisations = 1\n",
            f"thicknesses = 3 is not valid: must be a list of values {H_BOUND.text()}",
        ),
        (BASE.replace("velocities", "velocites"), "unknown key 'velocites': did you mean 'velocities'?"),
        (BASE + "foo = 1\n", f"unknown key 'foo': allowed are {', '.join(FILE_KEYS)}"),
        ('out = "x.h5"\n[sweep]\n' + BASE, "'out' is outside [sweep]: with a [sweep] table every key goes under it"),
        (BASE + "sample = 3\n", "sample = 3 is not valid: must be a table ([sample])"),
    ],
)
def test_a_bad_sweep_file_is_refused_naming_the_key(command, text, message, no_seeds, tmp_path, monkeypatch, capsys):
    f = tmp_path / "s.toml"
    f.write_text(text)
    rc, err = cli(command, ["--spec", str(f)], tmp_path, monkeypatch, capsys)
    assert rc == 2 and err == [f"fraglab: error: --spec {f}: {message}"]


def test_the_service_keys_of_a_file_are_kept_for_submit_and_left_by_sweep(tmp_path):
    """docs/service.md's spec file (``name = ...``) is known to both commands: `submit` sends it,
    a local sweep has no use for it."""
    from fraglab.cli.client_cmd import build_body
    from fraglab.cli.main import build_parser
    from fraglab.cli.sweep_cmd import build_sweep_spec

    f = tmp_path / "s.toml"
    f.write_text('name = "thin plates"\npriority = 3\n' + BASE)
    spec, _, _ = build_sweep_spec(build_parser().parse_args(["sweep", "--spec", str(f)]))
    body = build_body(build_parser().parse_args(["submit", str(f)]))
    assert body["name"] == "thin plates" and body["priority"] == 3
    assert SweepSpec.from_dict({k: v for k, v in body.items() if k not in ("name", "priority")}).validate() == spec


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("thicknesses", [-3.0], f"thicknesses = -3 is out of range: must be {H_BOUND.text()}"),
        ("velocities", [0.2, float("nan")], f"velocities = nan is out of range: must be {V0_BOUND.text()}"),
        ("seed", -1, f"seed = -1 is out of range: {SEED_RANGE}"),
        ("seed", True, f"seed = True is out of range: {SEED_RANGE}"),
    ],
)
def test_the_python_api_refuses_before_deriving_a_seed(field, value, message, no_seeds):
    sweep = SweepSpec(**{"thicknesses": [3], "velocities": [0.2], "realisations": 1, field: value})
    with pytest.raises(SpecError) as e:
        sweep.validate()
    assert e.value.field == field and str(e.value) == message


@pytest.fixture
def service(tmp_path):
    client = TestClient(
        create_app(Settings(data_dir=tmp_path, bind_host="127.0.0.1")),
        base_url="http://127.0.0.1",
        client=LOCAL,
        follow_redirects=False,
    )
    return client, read_token(tmp_path)


@pytest.mark.parametrize(
    "field, label, value, rule",
    [
        ("thicknesses", "H", -3, f"greater than or equal to {H_BOUND.lo:g}"),
        ("velocities", "v0", 9, f"less than or equal to {V0_BOUND.hi:g}"),
        ("realisations", "realisations", 0, "greater than or equal to 1"),
        ("seed", "seed", -1, "greater than or equal to 0"),
    ],
)
def test_the_rest_body_and_the_web_form_refuse_the_same_values(field, label, value, rule, service, no_seeds):
    """The request model holds the spec's bounds: a 422 naming the field and its bound, no sweep."""
    client, token = service
    grid = field in ("thicknesses", "velocities")
    body = {"thicknesses": [3], "velocities": [0.2], "realisations": 1, "sample": {"L": 6}}
    body[field] = [value] if grid else value
    r = client.post("/api/v1/sweeps", json=body, headers={"Authorization": f"Bearer {token}"})
    where = f"{field}.0" if grid else field
    assert r.status_code == 422 and r.json()["message"] == f"{where}: Input should be {rule}", r.text
    client.cookies.set("fraglab_token", token)
    csrf = html.unescape(client.get("/submit").text.split('name="csrf" value="', 1)[1].split('"', 1)[0])
    form = {"csrf": csrf, "H": "3", "v0": "0.2", "realisations": "1", "L": "6", label: str(value)}
    r = client.post("/submit", data=form)
    shown = f"{label} = {value}" if grid else label
    assert r.status_code == 422 and f"{shown}: Input should be {rule}" in html.unescape(r.text)
    assert client.get("/api/v1/sweeps").json()["sweeps"] == []
