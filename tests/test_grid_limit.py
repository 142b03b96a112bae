"""The grid's length limit (issue 37 item 2): a range ``a:b:n`` with n above MAX_GRID_VALUES is
refused naming the field and the allowed range before anything is expanded, on every path (the
web form, the REST body, sweep files, the CLI's flags).  ``np.linspace`` is watched: no path may
ask it for more values than the limit (it used to be asked for 10^9 and fill 16 GB)."""

from __future__ import annotations

import html

import numpy as np
import pytest
from fastapi.testclient import TestClient
from fraglab.engine.run.sweepgrid import MAX_GRID_VALUES, SweepSpec, grid_from_flags, load_sweep_toml
from fraglab.engine.spec import SpecError
from fraglab.service.app import create_app
from fraglab.service.auth import read_token
from fraglab.service.config import Settings

HUGE = "0.1:0.5:1000000000"
LOCAL = ("127.0.0.1", 40000)
ALLOWED = f"at most {MAX_GRID_VALUES} are allowed (n in [1, {MAX_GRID_VALUES}] for a:b:n)"


@pytest.fixture
def asked(monkeypatch) -> list[int]:
    """The number of values each np.linspace call was asked for; a tiny array comes back, so
    that an unchecked path shows itself here instead of allocating gigabytes."""
    calls: list[int] = []
    real = np.linspace

    def linspace(start, stop, num=50, **kw):
        calls.append(int(num))
        return real(start, stop, min(int(num), 2), **kw)

    monkeypatch.setattr(np, "linspace", linspace)
    return calls


@pytest.fixture
def app(tmp_path):
    settings = Settings(data_dir=tmp_path, bind_host="127.0.0.1")
    client = TestClient(create_app(settings), base_url="http://127.0.0.1", client=LOCAL, follow_redirects=False)
    return client, read_token(tmp_path)


def n_sweeps(client) -> int:
    return len(client.get("/api/v1/sweeps").json()["sweeps"])


def test_the_web_form_refuses_a_huge_range_before_expanding_it(app, asked):
    client, token = app
    client.cookies.set("fraglab_token", token)
    page = client.get("/submit").text
    csrf = html.unescape(page.split('name="csrf" value="', 1)[1].split('"', 1)[0])
    form = {"csrf": csrf, "H": "3", "v0": HUGE, "realisations": "1", "L": "6"}
    r = client.post("/submit", data=form)
    assert r.status_code == 422, r.text
    assert f"velocities: range '{HUGE}' gives 1000000000 values: {ALLOWED}" in html.unescape(r.text)
    assert asked == [] and n_sweeps(client) == 0


def test_the_rest_body_has_the_same_limit(app, asked):
    """The schema's maxItems is the engine's limit; a range text is not a list there."""
    client, token = app
    auth = {"Authorization": f"Bearer {token}"}
    body = {"thicknesses": [3], "realisations": 1, "sample": {"L": 6}}
    schema = client.get("/api/v1/openapi.json").json()["components"]["schemas"]["SweepIn"]["properties"]
    assert schema["velocities"]["maxItems"] == schema["thicknesses"]["maxItems"] == MAX_GRID_VALUES
    many = [0.1 + 0.8 * i / MAX_GRID_VALUES for i in range(MAX_GRID_VALUES + 1)]
    r = client.post("/api/v1/sweeps", json={**body, "velocities": many}, headers=auth)
    assert r.status_code == 422 and r.json()["message"].startswith("velocities: "), r.text
    assert f"at most {MAX_GRID_VALUES} items" in r.json()["message"]
    r = client.post("/api/v1/sweeps", json={**body, "velocities": HUGE}, headers=auth)
    assert r.status_code == 422 and r.json()["message"].startswith("velocities: "), r.text
    assert asked == [] and n_sweeps(client) == 0


def test_a_sweep_file_with_a_huge_range_is_refused_naming_the_file_and_key(tmp_path, asked):
    f = tmp_path / "s.toml"
    f.write_text(f'H = [3]\nv0 = "{HUGE}"\nrealisations = 1\n')
    with pytest.raises(SpecError) as e:
        load_sweep_toml(f)
    assert str(e.value) == f"{f}: v0: range '{HUGE}' gives 1000000000 values: {ALLOWED}"
    assert asked == []


def test_a_listed_grid_above_the_limit_is_refused_by_the_spec(tmp_path):
    """A sweep file (or the Python API) may list the values: the spec refuses more than the limit."""
    f = tmp_path / "s.toml"
    f.write_text(f"thicknesses = [3]\nvelocities = {[0.1 + i / 2000 for i in range(MAX_GRID_VALUES + 1)]}\n")
    with pytest.raises(SpecError) as e:
        SweepSpec.from_dict({**load_sweep_toml(f), "realisations": 1}).validate()
    assert e.value.field == "velocities" and f"gives {MAX_GRID_VALUES + 1} values: at most" in str(e.value)


def test_the_ranges_of_one_field_count_together():
    with pytest.raises(SpecError) as e:
        grid_from_flags({}, v0=["0.1:0.2:600", "0.3:0.9:600"])
    assert e.value.field == "velocities"
    assert str(e.value) == (
        f"velocities: range '0.3:0.9:600' gives 600 values: at most {MAX_GRID_VALUES} are allowed "
        "(600 are given before it and 400 more fit)"
    )
    d = grid_from_flags({}, v0=["0.1:0.2:600", "0.3,0.4"], H=[f"2:20:{MAX_GRID_VALUES}"])
    assert len(d["velocities"]) == 602 and len(d["thicknesses"]) == MAX_GRID_VALUES


@pytest.mark.parametrize("command", ["submit", "sweep"])
def test_the_cli_flags_refuse_a_huge_range(command, asked, capsys, tmp_path, monkeypatch):
    """`fraglab submit` refuses before it looks for a server; `fraglab sweep` before it plans."""
    from fraglab.cli.main import main

    monkeypatch.chdir(tmp_path)
    where = ["--url", "http://127.0.0.1:1"] if command == "submit" else ["--out", "x.h5", "--dry-run"]
    with pytest.raises(SystemExit) as e:
        rc = main([command, "--H", "3", "--v0", HUGE, "-r", "1", *where])
        raise SystemExit(rc)
    assert e.value.code == 2
    assert (
        capsys.readouterr().err.strip()
        == f"fraglab: error: velocities: range '{HUGE}' gives 1000000000 values: {ALLOWED}"
    )
    assert asked == [] and not (tmp_path / "x.h5").exists()
