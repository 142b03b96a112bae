"""Per-user tokens (issue 9): `fraglab token create/list/revoke`, tokens stored hashed,
sweep owners, cancel by the owner or an admin only, the per-user quota, and the
migration of a database made before owners existed."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from fastapi.testclient import TestClient
from fraglab.service import auth, db
from fraglab.service.app import create_app
from fraglab.service.auth import create_token, read_token
from fraglab.service.config import Settings
from fraglab.service.queue import Queue

from tests.service_helpers import synthetic_result

API = "/api/v1"
LOCAL = ("127.0.0.1", 40000)
BODY = {
    "thicknesses": [3],
    "velocities": [0.2, 0.3],
    "realisations": 2,
    "seed": 1,
    "sample": {"L": 6},
    "impact": {"sound_speed": 1.5},
    "name": "tiny",
}


def bearer(token: str) -> dict:
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture
def env(tmp_path):
    settings = Settings(data_dir=tmp_path, max_realisations=50, max_tasks=200, max_queued_per_user=6)
    app = create_app(settings)
    client = TestClient(app, client=LOCAL)
    q = app.state.queue
    tokens = {
        "admin": read_token(tmp_path),
        "alice": create_token(q.tokens, "alice"),
        "bob": create_token(q.tokens, "bob"),
        "carol": create_token(q.tokens, "carol", admin=True),
    }
    return client, tokens, q


def submit(client, token, **over):
    return client.post(f"{API}/sweeps", json={**BODY, **over}, headers=bearer(token))


def test_sweeps_record_their_owner(env):
    client, tok, _ = env
    r = submit(client, tok["alice"])
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert client.get(f"{API}/sweeps/{sid}").json()["owner"] == "alice"
    assert client.get(f"{API}/sweeps").json()["sweeps"][0]["owner"] == "alice"
    sid2 = submit(client, tok["admin"], seed=2).json()["id"]
    assert client.get(f"{API}/sweeps/{sid2}").json()["owner"] == "admin"
    # the web sweeps table shows it
    html = client.get("/").text
    assert "Owner" in html and "alice" in html


def test_owner_may_cancel(env):
    client, tok, _ = env
    sid = submit(client, tok["alice"]).json()["id"]
    r = client.post(f"{API}/sweeps/{sid}/cancel", headers=bearer(tok["alice"]))
    assert r.status_code == 200 and r.json()["state"] == "cancelled"


def test_other_user_gets_403(env):
    client, tok, q = env
    sid = submit(client, tok["alice"]).json()["id"]
    r = client.post(f"{API}/sweeps/{sid}/cancel", headers=bearer(tok["bob"]))
    assert r.status_code == 403
    msg = r.json()["message"]
    assert "alice" in msg and "owner" in msg and "admin" in msg and "bob" in msg
    assert q.get_sweep(sid).state == "queued" and not q.get_sweep(sid).cancel_requested


@pytest.mark.parametrize("who", ["carol", "admin"])
def test_admin_tokens_may_cancel_any_sweep(env, who):
    client, tok, _ = env
    sid = submit(client, tok["alice"]).json()["id"]
    r = client.post(f"{API}/sweeps/{sid}/cancel", headers=bearer(tok[who]))
    assert r.status_code == 200 and r.json()["state"] == "cancelled"


def test_revoked_token_gets_401_at_once(env):
    client, tok, q = env
    assert submit(client, tok["bob"]).status_code == 201
    assert q.tokens.revoke("bob")
    r = submit(client, tok["bob"], seed=5)
    assert r.status_code == 401 and "revoked" in r.json()["message"]
    assert r.headers["www-authenticate"] == "Bearer"
    assert submit(client, "not-a-token", seed=5).status_code == 401
    # a revoked name may get a new token; the old one stays dead
    new = create_token(q.tokens, "bob")
    assert submit(client, new, seed=6, realisations=1).status_code == 201  # 4 + 2 tasks: the quota of 6
    assert submit(client, tok["bob"], seed=7).status_code == 401


def test_tokens_are_never_stored_in_plain_text(env, tmp_path):
    client, tok, q = env
    q.conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    raw = b"".join(p.read_bytes() for p in tmp_path.iterdir() if p.name.startswith(db.DB_NAME))
    for name in ("alice", "bob", "carol"):
        assert tok[name].encode() not in raw
        assert auth.hash_token(tok[name]).encode() in raw
    assert tok["admin"].encode() not in raw
    listed = q.tokens.listing()
    assert {r.name for r in listed} == {"alice", "bob", "carol"}
    assert all(set(r.to_json()) == {"name", "admin", "created_at", "revoked_at"} for r in listed)  # no hash


def test_per_user_quota_429_names_the_quota(env):
    client, tok, _ = env
    assert submit(client, tok["alice"]).status_code == 201  # 4 tasks of 6
    r = submit(client, tok["alice"], seed=2)  # 4 more: 8 > 6
    assert r.status_code == 429
    msg = r.json()["message"]
    assert "per-user" in msg and "max_queued_per_user" in msg and "alice" in msg and "6" in msg
    assert r.headers["retry-after"]
    # the quota is per user: bob still has room
    assert submit(client, tok["bob"], seed=2).status_code == 201


def test_quota_setting_has_flag_and_env(monkeypatch):
    monkeypatch.setenv("FRAGLAB_MAX_QUEUED_PER_USER", "17")
    assert Settings.from_env().max_queued_per_user == 17
    import argparse

    from fraglab.service.config import SERVE_SETTINGS

    p = argparse.ArgumentParser()
    Settings.add_arguments(p, SERVE_SETTINGS)
    args = p.parse_args(["--max-queued-per-user", "3"])
    assert Settings.from_args(args, SERVE_SETTINGS).max_queued_per_user == 3


def test_web_cancel_checks_the_owner(env):
    client, tok, _ = env
    sid = submit(client, tok["alice"]).json()["id"]
    client.cookies.set("fraglab_token", tok["bob"])
    page = client.get(f"/sweeps/{sid}").text
    assert "owner alice" in page
    import re

    csrf = re.search(r'name="csrf" value="([^"]+)"', page).group(1)
    r = client.post(f"/sweeps/{sid}/cancel", data={"csrf": csrf}, follow_redirects=False)
    assert r.status_code == 403 and "alice" in r.text


def test_old_database_migrates(tmp_path):
    """A version-1 database (no owners, no tokens table) opens; its sweeps belong to admin."""
    conn = db.connect(db.db_path(tmp_path))
    for stmt in db._split_sql(db.MIGRATIONS[0]):
        conn.execute(stmt)
    conn.execute("PRAGMA user_version = 1")
    spec = {
        "thicknesses": [3.0],
        "velocities": [0.2],
        "realisations": 1,
        "seed": 1,
        "sample": {"L": 6.0},
        "impact": {"sound_speed": 1.5},
    }
    conn.execute(
        "INSERT INTO sweeps (id, sweep_key, name, spec_json, model_version, n_tasks, created_at)"
        " VALUES ('abc', 'abckey', 'old', ?, 'm', 1, 0)",
        (json.dumps(spec),),
    )
    conn.execute(
        "INSERT INTO tasks (sweep_id, h, v0, realisation, seed, spec_hash, created_at)"
        " VALUES ('abc', 3.0, 0.2, 0, 7, 'h', 0)"
    )
    conn.close()
    q = Queue(tmp_path)
    assert q.conn.execute("PRAGMA user_version").fetchone()[0] == db.SCHEMA_VERSION
    v = q.get_sweep("abc")
    assert v.owner == "admin" and v.counts.queued == 1 and v.name == "old"
    alice = create_token(q.tokens, "alice")
    client = TestClient(create_app(Settings(data_dir=tmp_path), q), client=LOCAL)
    assert client.post(f"{API}/sweeps/abc/cancel", headers=bearer(alice)).status_code == 403
    r = client.post(f"{API}/sweeps/abc/cancel", headers=bearer(read_token(tmp_path)))
    assert r.status_code == 200 and r.json()["counts"]["cancelled"] == 1


def cli(*args):
    e = {k: v for k, v in os.environ.items() if not k.startswith("FRAGLAB_")}
    return subprocess.run(
        [sys.executable, "-m", "fraglab.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=120,
        stdin=subprocess.DEVNULL,
        env=e,
    )


def test_cli_create_list_revoke(tmp_path):
    data = str(tmp_path / "data")
    p = cli("token", "create", "alice", "--data", data)
    assert p.returncode == 0, p.stderr
    token = p.stdout.strip()
    assert len(token) >= 40 and "only" in p.stderr
    assert cli("token", "create", "root", "--admin", "--data", data).returncode == 0
    p = cli("token", "list", "--json", "--data", data)
    rows = json.loads(p.stdout)
    assert [(r["name"], r["admin"]) for r in rows] == [("alice", False), ("root", True)]
    assert token not in p.stdout and token not in cli("token", "list", "--data", data).stdout
    dup = cli("token", "create", "alice", "--data", data)
    assert dup.returncode != 0 and "revoke it first" in dup.stderr and "Traceback" not in dup.stderr
    # the created token works against the API of that data directory, and not once revoked
    client = TestClient(create_app(Settings(data_dir=tmp_path / "data")), client=LOCAL)
    assert submit(client, token).status_code == 201
    assert cli("token", "revoke", "alice", "--data", data).returncode == 0
    assert submit(client, token, seed=3).status_code == 401
    again = cli("token", "revoke", "alice", "--data", data)
    assert again.returncode != 0 and "no valid token" in again.stderr
    # `fraglab token` (no subcommand) still shows the data dir's admin token
    assert cli("token", "--data", data).stdout.strip() == read_token(tmp_path / "data")


def test_another_user_cannot_resume_a_cancelled_sweep_under_its_owner(env):
    """Issue 24 item 5: ann (alice here) submits 4 tasks of her quota of 6 and cancels; bob POSTs the
    identical body: a 403 naming the owner, alice's sweep stays cancelled, her quota free."""
    client, tok, q = env
    sid = submit(client, tok["alice"]).json()["id"]
    assert client.post(f"{API}/sweeps/{sid}/cancel", headers=bearer(tok["alice"])).status_code == 200
    r = submit(client, tok["bob"], name="mine now")
    assert r.status_code == 403, r.text
    msg = r.json()["message"]
    assert sid in msg and "'alice'" in msg and "'bob'" in msg and "only its owner or an admin" in msg, msg
    v = client.get(f"{API}/sweeps/{sid}").json()
    assert v["state"] == "cancelled" and v["owner"] == "alice" and v["counts"]["queued"] == 0
    assert q.open_tasks_of("alice") == 0
    assert submit(client, tok["alice"], seed=2).status_code == 201  # her next sweep fits her quota
    # the owner (and an admin) may resume it; the resumed tasks count against the owner's quota
    r = submit(client, tok["alice"])
    assert r.status_code == 429 and "'alice'" in r.json()["message"]  # 4 queued + 4 resumed > 6
    client.post(f"{API}/sweeps/{q.list_sweeps()[0].id}/cancel", headers=bearer(tok["alice"]))
    r = submit(client, tok["carol"])
    assert r.status_code == 200 and r.json()["counts"]["queued"] == 4, r.text
    assert client.get(f"{API}/sweeps/{sid}").json()["owner"] == "alice"
    # an identical sweep with nothing to resume is simply shared: 200, nothing changes
    assert submit(client, tok["bob"]).status_code == 200


def test_another_user_cannot_withdraw_a_cancel_whose_tasks_still_run(env):
    """Issue 37 item 6: alice cancels while all her tasks run (none is cancelled yet, they stop at
    their next heartbeat); bob's identical POST used to answer 200 and clear the cancel flags, and
    the sweep ended succeeded.  Now a 403, and the workers stop at their heartbeats."""
    client, tok, q = env
    sid = submit(client, tok["alice"]).json()["id"]
    runs = [q.claim("w1", 30) for _ in range(4)]
    assert all(runs) and q.claim("w1", 30) is None
    assert client.post(f"{API}/sweeps/{sid}/cancel", headers=bearer(tok["alice"])).json()["state"] == "cancelling"
    r = submit(client, tok["bob"])
    assert r.status_code == 403, r.text
    assert "'alice'" in r.json()["message"] and "only its owner or an admin" in r.json()["message"]
    for t in runs:  # each worker's next heartbeat: stop if cancelled, else finish
        if q.heartbeat(t, 30).cancel_requested:
            q.mark_cancelled(t)
        else:
            q.complete(t, synthetic_result(t.spec_hash, seed=t.id))
    v = client.get(f"{API}/sweeps/{sid}").json()
    assert v["state"] == "cancelled" and v["counts"]["cancelled"] == 4 and v["owner"] == "alice"
    # the owner may still resume her sweep
    r = submit(client, tok["alice"])
    assert r.status_code == 200 and r.json()["counts"]["queued"] == 4, r.text
