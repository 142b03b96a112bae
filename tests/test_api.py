"""REST API contract (FastAPI TestClient on a real SQLite data directory): every
endpoint, every 4xx path, auth.  Results come from synthetic realisations stored
through the real queue (the engine is exercised by the end-to-end test)."""

from __future__ import annotations

import json
import random

import h5py
import pytest
from fastapi.testclient import TestClient
from fraglab.engine.io.results_io import read_sweep_h5
from fraglab.service.app import create_app
from fraglab.service.auth import read_token, rotate_token
from fraglab.service.config import Settings
from fraglab.service.queue import Queue

from tests.service_helpers import JOB_WAIT_S, job_worker, synthetic_result

API = "/api/v1"
LOCAL = ("127.0.0.1", 40000)
REMOTE = ("192.0.2.7", 40000)

BODY = {
    "thicknesses": [3],
    "velocities": [0.2, 0.3],
    "realisations": 2,
    "seed": 1,
    "sample": {"L": 6},
    "impact": {"sound_speed": 1.5},
    "name": "tiny",
    "priority": 3,
}


def make_env(tmp_path):
    """(TestClient on loopback, the token's header, settings, app) on a fresh data dir."""
    settings = Settings(
        data_dir=tmp_path, max_realisations=50, max_tasks=200, max_body_bytes=20_000, export_wait_s=JOB_WAIT_S
    )
    app = create_app(settings)
    client = TestClient(app, client=LOCAL)
    token = read_token(tmp_path)
    return client, {"Authorization": f"Bearer {token}"}, settings, app


@pytest.fixture
def env(tmp_path):
    return make_env(tmp_path)


@pytest.fixture
def env_jobs(tmp_path):
    """:func:`make_env` with a worker thread that runs its exports and summaries."""
    with job_worker(tmp_path):
        yield make_env(tmp_path)


def n_sweeps(client):
    return len(client.get(f"{API}/sweeps").json()["sweeps"])


def test_health_is_open(env):
    client, _, settings, app = env
    for c in (client, TestClient(app, client=REMOTE)):
        r = c.get(f"{API}/health")
        assert r.status_code == 200
        body = r.json()
        assert body["status"] == "ok" and body["schema_version"] >= 1 and "queued" in body["tasks"]


def test_submit_created_then_existing(env):
    client, auth, *_ = env
    r = client.post(f"{API}/sweeps", json=BODY, headers=auth)
    assert r.status_code == 201, r.text
    created = r.json()
    assert created["created"] is True and created["n_tasks"] == 4 and len(created["id"]) == 12
    assert created["counts"]["queued"] == 4 and created["url"] == f"{API}/sweeps/{created['id']}"
    # identical spec (name and priority are not part of it; 6 and 6.0 are the same L)
    again = {**BODY, "name": "other", "priority": -1, "sample": {"L": 6.0}, "thicknesses": [3.0]}
    r2 = client.post(f"{API}/sweeps", json=again, headers=auth)
    assert r2.status_code == 200 and r2.json()["id"] == created["id"] and r2.json()["created"] is False
    assert n_sweeps(client) == 1
    r3 = client.post(f"{API}/sweeps", json={**BODY, "seed": 2}, headers=auth)
    assert r3.status_code == 201 and r3.json()["id"] != created["id"]


@pytest.mark.parametrize(
    "headers", [{}, {"Authorization": "Bearer wrong"}, {"Authorization": "Basic abc"}, {"Authorization": "Bearer "}]
)
def test_writes_need_the_token(env, headers):
    client, auth, *_ = env
    r = client.post(f"{API}/sweeps", json=BODY, headers=headers)
    assert r.status_code == 401 and "token" in r.json()["message"]
    assert r.headers["www-authenticate"] == "Bearer"
    # even an invalid body gets 401 first, and nothing is created
    assert client.post(f"{API}/sweeps", json={"x": 1}, headers=headers).status_code == 401
    assert n_sweeps(client) == 0
    sid = client.post(f"{API}/sweeps", json=BODY, headers=auth).json()["id"]
    assert client.post(f"{API}/sweeps/{sid}/cancel", headers=headers).status_code == 401
    assert client.get(f"{API}/sweeps/{sid}").json()["state"] == "queued"


def test_token_rotation_takes_effect_at_once(env, tmp_path):
    client, auth, *_ = env
    new = rotate_token(tmp_path)
    assert client.post(f"{API}/sweeps", json=BODY, headers=auth).status_code == 401
    assert client.post(f"{API}/sweeps", json=BODY, headers={"Authorization": f"Bearer {new}"}).status_code == 201


BAD = [
    ({**BODY, "thicknesses": [-1]}, "thicknesses.0", "greater than or equal to 2"),
    ({**BODY, "thicknesses": []}, "thicknesses", "at least 1"),
    ({**BODY, "thicknesses": [40]}, "thicknesses", "sample.L"),  # H above L
    ({**BODY, "velocities": [0]}, "velocities.0", "greater than 0"),
    ({**BODY, "velocities": [7.5]}, "velocities.0", "less than or equal to 5"),
    ({**BODY, "velocities": "fast"}, "velocities", "list"),
    ({**BODY, "realisations": 0}, "realisations", "greater than or equal to 1"),
    ({**BODY, "realisations": 51}, "realisations", "[1, 50]"),  # configured limit
    ({**BODY, "realisations": "2"}, "realisations", "integer"),
    ({**BODY, "velocities": [0.1 + 0.01 * i for i in range(30)], "realisations": 10}, "realisations", "<= 200"),
    ({**BODY, "seed": -1}, "seed", "greater than or equal to 0"),
    ({**BODY, "priority": 1000}, "priority", "less than or equal to 100"),
    ({**BODY, "name": "x" * 201}, "name", "at most 200"),
    ({**BODY, "colour": "red"}, "colour", "Extra inputs"),
    ({**BODY, "sample": {"L": -3}}, "sample.L", "[2, 200]"),
    ({**BODY, "sample": {"L": "big"}}, "sample.L", "[2, 200]"),
    ({**BODY, "sample": {"shape": 1}}, "sample.shape", "Extra inputs"),  # issue 37 item 7: as the schema says
    ({**BODY, "sample": {"H": 3}}, "sample", "sample.H comes from thicknesses"),
    ({**BODY, "material": {"eps_th": 0}}, "material.eps_th", "> 0"),
    ({**BODY, "impact": {"face": "z9"}}, "impact.face", "one of"),
    ({**BODY, "control": {"n_quiet": 0.5}}, "control.n_quiet", "integer"),
    ({**BODY, "sample": [1, 2]}, "sample", "dictionary"),
    ({k: v for k, v in BODY.items() if k != "velocities"}, "velocities", "Field required"),
    # issue 9 item 2: a repeated grid value was a 500 (UNIQUE constraint on tasks)
    ({**BODY, "thicknesses": [2, 2]}, "thicknesses", "repeated"),
    ({**BODY, "thicknesses": [3, 4, 3.0]}, "thicknesses", "3.0 is repeated"),
    ({**BODY, "velocities": [0.2, 0.3, 0.2]}, "velocities", "0.2 is repeated"),
    # issue 9 item 10: numbers are strict (a string or a boolean is not a number)
    ({**BODY, "thicknesses": ["2"]}, "thicknesses.0", "valid number"),
    ({**BODY, "thicknesses": [True]}, "thicknesses.0", "valid number"),
    ({**BODY, "velocities": ["0.2"]}, "velocities.0", "valid number"),
    ({**BODY, "sample": {"L": "6"}}, "sample.L", "[2, 200]"),
]


@pytest.mark.parametrize("body,field,text", BAD, ids=[f"{i}-{b[1]}" for i, b in enumerate(BAD)])
def test_bad_bodies_get_422_naming_field_and_range(env, body, field, text):
    client, auth, *_ = env
    r = client.post(f"{API}/sweeps", json=body, headers=auth)
    assert r.status_code == 422, r.text
    out = r.json()
    assert text in out["message"], out
    locs = [".".join(str(x) for x in d["loc"][1:]) or "body" for d in out["detail"]]
    assert field in locs or out["message"].startswith(field), out
    assert n_sweeps(client) == 0  # nothing half-created


@pytest.mark.parametrize(
    "raw",
    [
        b"{not json",
        b"[1, 2]",
        b"null",
        b'"text"',
        b"",
        b'{"thicknesses": [NaN], "velocities": [0.1], "realisations": 1}',
        b'{"thicknesses": [3], "velocities": [Infinity], "realisations": 1}',
        b'{"thicknesses": [3], "velocities": [0.1], "realisations": 1e400}',
    ],
)
def test_malformed_json_gets_422(env, raw):
    client, auth, *_ = env
    r = client.post(f"{API}/sweeps", content=raw, headers={**auth, "content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert r.json()["message"]
    assert n_sweeps(client) == 0


def test_body_size_limit(env):
    client, auth, settings, _ = env
    big = json.dumps({**BODY, "name": "x" * (settings.max_body_bytes + 10)}).encode()
    r = client.post(f"{API}/sweeps", content=big, headers={**auth, "content-type": "application/json"})
    assert r.status_code == 413 and "limit" in r.json()["message"]

    def chunks():  # no Content-Length: streamed body
        for _ in range(30):
            yield b" " * 1000

    r = client.post(f"{API}/sweeps", content=chunks(), headers={**auth, "content-type": "application/json"})
    assert r.status_code == 413
    assert n_sweeps(client) == 0


def test_random_junk_never_gives_500(env):
    client, auth, *_ = env
    rng = random.Random(4)
    values = [None, True, -1, 0, 1, 2.5, 1e308, -1e308, "", "x", [], {}, [1], {"a": 1}, [3, "a"], 2**70]
    keys = list(BODY) + ["material", "control", "other"]
    for _ in range(150):
        body = {k: rng.choice(values) for k in rng.sample(keys, rng.randint(0, len(keys)))}
        if rng.random() < 0.5:
            body = {**BODY, **body}
        r = client.post(f"{API}/sweeps", json=body, headers=auth)
        assert r.status_code in (200, 201, 422), (body, r.status_code, r.text)


def test_get_list_cancel_and_404s(env):
    client, auth, *_ = env
    sid = client.post(f"{API}/sweeps", json=BODY, headers=auth).json()["id"]
    v = client.get(f"{API}/sweeps/{sid}").json()
    assert v["state"] == "queued" and v["n_tasks"] == 4 and v["name"] == "tiny" and v["priority"] == 3
    assert set(v["counts"]) == {"queued", "running", "succeeded", "failed", "cancelled"}
    assert {"progress", "rate_per_s", "eta_s", "running", "errors", "spec"} <= set(v)
    lst = client.get(f"{API}/sweeps").json()["sweeps"]
    assert [s["id"] for s in lst] == [sid]
    assert client.get(f"{API}/sweeps", params={"state": "queued"}).json()["sweeps"][0]["id"] == sid
    assert client.get(f"{API}/sweeps", params={"state": "succeeded"}).json()["sweeps"] == []
    assert client.get(f"{API}/sweeps", params={"state": "bogus"}).status_code == 422
    assert client.get(f"{API}/sweeps", params={"limit": 0}).status_code == 422
    assert client.get(f"{API}/sweeps", params={"limit": "many"}).status_code == 422
    for path in ("/sweeps/nope", "/sweeps/nope/results.h5", "/sweeps/nope/summary"):
        r = client.get(API + path)
        assert r.status_code == 404 and "nope" in r.json()["message"]
    assert client.post(f"{API}/sweeps/nope/cancel", headers=auth).status_code == 404
    assert client.get(f"{API}/nothing").status_code == 404
    assert client.put(f"{API}/sweeps/{sid}", headers=auth).status_code == 405
    r = client.delete(f"{API}/sweeps/{sid}", headers=auth)  # queued: cancel first (tests/test_removal.py)
    assert r.status_code == 409 and "cancel it first" in r.json()["message"]
    r = client.post(f"{API}/sweeps/{sid}/cancel", headers=auth)
    assert r.status_code == 200 and r.json()["state"] == "cancelled" and r.json()["counts"]["cancelled"] == 4
    # resubmitting a cancelled sweep resumes it
    r = client.post(f"{API}/sweeps", json=BODY, headers=auth)
    assert r.status_code == 200 and r.json()["state"] == "queued"


def complete_some(data_dir, n):
    q = Queue(data_dir)
    for _ in range(n):
        t = q.claim("test-worker", 30)
        q.complete(t, synthetic_result(t.spec_hash, seed=t.id))
    q.close()


def test_results_h5_and_summary(env_jobs, tmp_path):
    client, auth, *_ = env_jobs
    sid = client.post(f"{API}/sweeps", json=BODY, headers=auth).json()["id"]
    complete_some(tmp_path, 3)  # partial: 3 of 4
    r = client.get(f"{API}/sweeps/{sid}/results.h5")
    assert r.status_code == 200 and r.headers["content-type"] == "application/x-hdf5"
    path = tmp_path / "partial.h5"
    path.write_bytes(r.content)
    points, attrs = read_sweep_h5(path)
    assert sorted(p.n_realisations for p in points) == [1, 2] and attrs["sweep_id"] == sid
    assert attrs["complete"] is False or attrs["complete"] == 0
    complete_some(tmp_path, 1)
    r = client.get(f"{API}/sweeps/{sid}/results.h5")
    path.write_bytes(r.content)
    with h5py.File(path, "r") as f:  # plain h5py
        assert f.attrs["n_realisations"] == 4
    points, attrs = read_sweep_h5(path)
    assert [p.n_realisations for p in points] == [2, 2] and attrs["n_succeeded"] == 4
    s = client.get(f"{API}/sweeps/{sid}/summary")
    assert s.status_code == 200
    body = s.json()
    assert body["state"] == "succeeded" and len(body["summary"]["points"]) == 2
    assert body["summary"]["points"][0]["realisations"] == 2


def test_workers_endpoint_and_openapi(env):
    client, *_ = env
    assert client.get(f"{API}/workers").json() == {"workers": []}
    spec = client.get(f"{API}/openapi.json").json()
    paths = set(spec["paths"])
    assert {
        f"{API}/sweeps",
        f"{API}/sweeps/{{sweep_id}}",
        f"{API}/sweeps/{{sweep_id}}/cancel",
        f"{API}/sweeps/{{sweep_id}}/results.h5",
        f"{API}/sweeps/{{sweep_id}}/summary",
        f"{API}/health",
    } <= paths
    assert spec["paths"][f"{API}/sweeps"]["post"]["operationId"] == "sweeps-submit_sweep"


def test_reads_open_on_loopback_token_elsewhere(tmp_path):
    def client(read_auth, addr):
        return TestClient(create_app(Settings(data_dir=tmp_path, read_auth=read_auth)), client=addr)

    token = {"Authorization": f"Bearer {read_token(tmp_path) if (tmp_path / 'token').exists() else ''}"}
    assert client("loopback", LOCAL).get(f"{API}/sweeps").status_code == 200
    token = {"Authorization": f"Bearer {read_token(tmp_path)}"}
    remote = client("loopback", REMOTE)
    r = remote.get(f"{API}/sweeps")
    assert r.status_code == 401 and "loopback" in r.json()["message"]
    assert remote.get(f"{API}/sweeps/x").status_code == 401  # 401 before 404
    assert remote.get(f"{API}/workers").status_code == 401
    assert remote.get(f"{API}/sweeps", headers=token).status_code == 200
    assert client("all", REMOTE).get(f"{API}/sweeps").status_code == 200
    assert client("none", LOCAL).get(f"{API}/sweeps").status_code == 401
    assert client("none", LOCAL).get(f"{API}/sweeps", headers=token).status_code == 200


@pytest.mark.parametrize(
    "params,field,text",
    [
        ({"offset": "9223372036854775808"}, "offset", "less than or equal to 1000000000"),  # was a 500
        ({"offset": str(2**63 - 1)}, "offset", "less than or equal to 1000000000"),
        ({"offset": "-1"}, "offset", "greater than or equal to 0"),
        ({"offset": "1e3"}, "offset", "integer"),
        ({"limit": "1001"}, "limit", "less than or equal to 1000"),
        ({"limit": "99999999999999999999999"}, "limit", "less than or equal to 1000"),
        ({"limit": "0"}, "limit", "greater than or equal to 1"),
    ],
)
def test_list_limit_and_offset_are_bounded(env, params, field, text):
    """Issue 9 item 3: a huge offset raised OverflowError in sqlite3 (a 500, without a token)."""
    client, *_ = env
    r = client.get(f"{API}/sweeps", params=params)
    assert r.status_code == 422, r.text
    assert r.json()["message"].startswith(f"query.{field}: ") and text in r.json()["message"], r.json()


def test_list_offset_at_the_bound_is_empty(env):
    client, auth, *_ = env
    client.post(f"{API}/sweeps", json=BODY, headers=auth)
    assert client.get(f"{API}/sweeps", params={"offset": 10**9, "limit": 1000}).json() == {"sweeps": []}
    assert len(client.get(f"{API}/sweeps", params={"offset": 0, "limit": 1}).json()["sweeps"]) == 1


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-16-be", "utf-32", "latin-1"])
def test_non_utf8_body_is_a_clear_422(env, encoding):
    """Issue 9 item 10: json.loads(bytes) guesses UTF-16/32, so such bodies were accepted.
    A JSON body must be UTF-8 (RFC 8259); anything else is a 422 naming the body."""
    client, auth, *_ = env
    raw = json.dumps({**BODY, "name": "caf\u00e9"}, ensure_ascii=False).encode(encoding)
    r = client.post(f"{API}/sweeps", content=raw, headers={**auth, "content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert r.json()["message"].startswith("body: ") and "UTF-8" in r.json()["message"], r.json()
    assert n_sweeps(client) == 0


def test_declared_non_utf8_charset_is_refused_and_utf8_accepted(env):
    client, auth, *_ = env
    raw = json.dumps(BODY).encode()
    r = client.post(f"{API}/sweeps", content=raw, headers={**auth, "content-type": "application/json; charset=latin-1"})
    assert r.status_code == 415 and "UTF-8" in r.json()["message"]
    assert n_sweeps(client) == 0
    raw = json.dumps({**BODY, "name": "caf\u00e9 \u2603"}, ensure_ascii=False).encode("utf-8")
    r = client.post(f"{API}/sweeps", content=raw, headers={**auth, "content-type": "application/json; charset=UTF-8"})
    assert r.status_code == 201, r.text
    assert client.get(f"{API}/sweeps/{r.json()['id']}").json()["name"] == "caf\u00e9 \u2603"


# ---- issue 9 item 1: bounded, asynchronous HDF5 export ------------------------------------
def test_queue_quota_gives_429_and_writes_nothing(tmp_path):
    client = TestClient(create_app(Settings(data_dir=tmp_path, max_queued_tasks=6, max_tasks=5)), client=LOCAL)
    auth = {"Authorization": f"Bearer {read_token(tmp_path)}"}
    first = client.post(f"{API}/sweeps", json=BODY, headers=auth)  # 4 tasks
    assert first.status_code == 201
    r = client.post(f"{API}/sweeps", json={**BODY, "seed": 2}, headers=auth)  # 4 more: 8 > 6
    assert r.status_code == 429 and r.headers["retry-after"] == "60"
    assert "4 tasks are queued or running and this sweep would add 4, above the quota of 6" in r.json()["message"]
    assert n_sweeps(client) == 1
    # per submission: max_tasks is a 422 naming the field
    r = client.post(f"{API}/sweeps", json={**BODY, "velocities": [0.1, 0.2, 0.3], "seed": 3}, headers=auth)
    assert r.status_code == 422 and "<= 5" in r.json()["message"]
    # an identical resubmission adds nothing: still fine
    assert client.post(f"{API}/sweeps", json=BODY, headers=auth).status_code == 200
    complete_some(tmp_path, 2)  # 2 open now: 2 + 4 <= 6
    assert client.post(f"{API}/sweeps", json={**BODY, "seed": 2}, headers=auth).status_code == 201
    # resuming a cancelled sweep counts its requeued tasks
    sid = first.json()["id"]
    client.post(f"{API}/sweeps/{sid}/cancel", headers=auth)  # 2 cancelled, 4 + 0 open
    client.post(f"{API}/sweeps", json={**BODY, "seed": 4, "realisations": 1}, headers=auth)  # 2 more: 6 open
    r = client.post(f"{API}/sweeps", json=BODY, headers=auth)
    assert r.status_code == 429 and "would add 2" in r.json()["message"]


# ---- issue 9 item 7: storage faults are in tests/test_storage.py ----------------------------
def test_any_unexpected_error_is_json(tmp_path, monkeypatch):
    app = create_app(Settings(data_dir=tmp_path))
    client = TestClient(app, client=LOCAL, raise_server_exceptions=False)
    monkeypatch.setattr(app.state.queue, "list_workers", lambda **k: 1 / 0)
    r = client.get(f"{API}/workers")
    assert r.status_code == 500 and r.json()["message"] == "internal error: ZeroDivisionError: division by zero"


def test_docs_ui_is_off_and_says_where_the_schema_is(env):
    """Issue 9 item 13: Swagger UI came from a CDN (no use offline); the schema stays served."""
    client, *_ = env
    r = client.get(f"{API}/docs")
    assert r.status_code == 404 and f"{API}/openapi.json" in r.json()["message"] and "CDN" in r.json()["message"]
    assert client.get(f"{API}/openapi.json").json()["info"]["title"] == "fraglab sweep service"
    assert f"{API}/docs" not in client.get(f"{API}/openapi.json").json()["paths"]
    for page in ("/", "/workers"):
        html = client.get(page).text
        assert "cdn" not in html.lower() and f'href="{API}/openapi.json"' in html


def test_workers_endpoint_shows_a_claimed_task_at_once(env, tmp_path):
    client, auth, *_ = env
    client.post(f"{API}/sweeps", json=BODY, headers=auth)
    q = Queue(tmp_path)
    q.register_worker("w1")
    task = q.claim("w1", 30)
    (w,) = client.get(f"{API}/workers").json()["workers"]
    assert w["state"] == "running" and w["task_id"] == task.id
    q.close()


#: the keys of the API's sweep JSON, in the order it has always sent them (docs/service.md)
SWEEP_KEYS = [
    "id",
    "name",
    "owner",
    "state",
    "priority",
    "model_version",
    "n_tasks",
    "counts",
    "from_store",
    "done",
    "progress",
    "cancel_requested",
    "created_at",
    "started_at",
    "finished_at",
    "spec",
]
DETAIL_KEYS = SWEEP_KEYS + ["rate_per_s", "eta_s", "running", "errors"]


def test_the_json_of_the_typed_views_keeps_its_shape(env, tmp_path):
    """Issue 21: the data layer returns dataclasses; the JSON the API makes of them has the
    keys (and their order) that clients read (service/client.py, the CLI)."""
    client, auth, *_ = env
    sid = client.post(f"{API}/sweeps", json=BODY, headers=auth).json()["id"]
    q = Queue(tmp_path)
    q.register_worker("w1")
    failed = q.claim("w1", 30)
    q.fail(failed, "boom", permanent=True)
    running = q.claim("w1", 30)
    q.heartbeat(running, 30, {"step": 3})
    v = client.get(f"{API}/sweeps/{sid}").json()
    assert list(v) == DETAIL_KEYS
    assert list(v["counts"]) == ["queued", "running", "succeeded", "failed", "cancelled"]
    assert v["running"] == [
        {
            "task": running.id,
            "H": 3.0,
            "v0": running.v0,
            "realisation": running.realisation,
            "worker": "w1",
            "attempts": 1,
            "progress": {"step": 3},
        }
    ]
    assert v["errors"] == [
        {
            "task": failed.id,
            "H": 3.0,
            "v0": failed.v0,
            "realisation": failed.realisation,
            "attempts": 1,
            "error": "attempt 1/3: boom",
        }
    ]
    assert [list(s) for s in client.get(f"{API}/sweeps").json()["sweeps"]] == [SWEEP_KEYS]
    (w,) = client.get(f"{API}/workers").json()["workers"]
    assert list(w) == ["id", "pid", "host", "state", "task_id", "started_at", "last_seen", "n_done"]
    assert (w["state"], w["task_id"]) == ("running", running.id)
    assert list(client.post(f"{API}/sweeps/{sid}/cancel", headers=auth).json()) == DETAIL_KEYS
    q.close()
