"""The overrides of ``POST /sweeps`` (``sample``, ``material``, ``impact``, ``control``) are what the
schema says (issue 37 item 7): the schema lists the engine's fields of each part, but those the grid
sets, with ``additionalProperties: false``; the server takes every key the schema lists and refuses
every other one with a 422 naming it."""

from __future__ import annotations

import dataclasses

import pytest
from fastapi.testclient import TestClient
from fraglab.engine.spec import ControlSpec, ImpactSpec, MaterialSpec, SampleSpec
from fraglab.service.app import create_app
from fraglab.service.auth import read_token
from fraglab.service.config import Settings

API = "/api/v1"
BODY = {"thicknesses": [3.0], "velocities": [0.2], "realisations": 1, "sample": {"L": 6.0}}
PARTS = {"sample": SampleSpec, "material": MaterialSpec, "impact": ImpactSpec, "control": ControlSpec}
GRID = {"sample": {"H"}, "impact": {"v0"}}


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    data = tmp_path_factory.mktemp("data")
    client = TestClient(create_app(Settings(data_dir=data)), client=("127.0.0.1", 40000))
    auth = {"Authorization": f"Bearer {read_token(data)}"}
    parts = client.get(f"{API}/openapi.json").json()["components"]["schemas"]["SweepIn"]["properties"]
    return client, auth, parts


@pytest.mark.parametrize("part", sorted(PARTS))
def test_the_schema_lists_the_engines_fields_and_no_other(env, part):
    _, _, parts = env
    schema = parts[part]
    assert schema["type"] == "object" and schema["additionalProperties"] is False
    assert set(schema["properties"]) == {f.name for f in dataclasses.fields(PARTS[part])} - GRID.get(part, set())


@pytest.mark.parametrize("part", sorted(PARTS))
def test_the_server_takes_every_key_the_schema_lists(env, part):
    """Each listed key, given its engine default, is a sweep the server accepts."""
    client, auth, parts = env
    defaults = {f.name: f.default for f in dataclasses.fields(PARTS[part])}
    for key in parts[part]["properties"]:
        body = {**BODY, part: {**BODY.get(part, {}), key: defaults[key]}}
        r = client.post(f"{API}/sweeps", json=body, headers=auth)
        assert r.status_code in (200, 201), (part, key, r.text)


@pytest.mark.parametrize(
    "part, key, message",
    [
        ("sample", "shape", "sample.shape: Extra inputs are not permitted"),
        ("control", "dt_max", "control.dt_max: Extra inputs are not permitted"),
        ("sample", "H", "sample: Value error, sample.H comes from thicknesses: it is not an override"),
        ("impact", "v0", "impact: Value error, impact.v0 comes from velocities: it is not an override"),
    ],
)
def test_a_key_the_schema_does_not_list_is_a_422_naming_it(env, part, key, message):
    client, auth, parts = env
    assert key not in parts[part]["properties"]
    r = client.post(f"{API}/sweeps", json={**BODY, part: {key: 1}}, headers=auth)
    assert r.status_code == 422 and r.json()["message"] == message, r.text
