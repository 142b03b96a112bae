"""Issue 38 item 1: the shared store can be cleaned: delete and archive a sweep (its owner or an
admin), collect the results no sweep refers to, see what each user holds; nothing removes a
result another sweep still uses."""

from __future__ import annotations

import subprocess
import sys

import h5py
from fastapi.testclient import TestClient
from fraglab.engine.run.sweepgrid import SweepSpec
from fraglab.service.app import create_app
from fraglab.service.auth import create_token, read_token
from fraglab.service.config import Settings
from fraglab.service.data import results as store
from fraglab.service.queue import Queue, SweepBusy

from tests.service_helpers import LiveServer, claim_loop, job_worker, synthetic_result

from .test_web import csrf_of, login, make

API = "/api/v1"
LOCAL = ("127.0.0.1", 40000)
CLI = [sys.executable, "-m", "fraglab.cli.main"]


def _sweep(velocities, seed=1) -> SweepSpec:
    return SweepSpec(
        thicknesses=[3.0], velocities=list(velocities), realisations=2, seed=seed, sample={"L": 6.0}
    ).validate()


def _hashes(sweep: SweepSpec) -> set[str]:
    return {spec.spec_hash() for *_, spec in sweep.tasks()}


def _finish(q: Queue) -> None:
    while (t := q.claim("w", 30)) is not None:
        assert q.complete(t, synthetic_result(t.spec_hash, seed=t.id))


def _stored(q: Queue) -> set[str]:
    return {r[0] for r in q.conn.execute("SELECT spec_hash FROM results")}


def test_deleting_a_sweep_keeps_every_result_another_sweep_uses(tmp_path):
    q = Queue(tmp_path)
    a, b = _sweep([0.1, 0.15]), _sweep([0.15, 0.2])
    shared = _hashes(a) & _hashes(b)
    assert shared and _hashes(a) - shared  # the two sweeps share the realisations at v0 = 0.15
    va, _ = q.submit_sweep(a, owner="alice")
    try:
        q.delete_sweep(va.id)
        raise AssertionError("a sweep with queued tasks was deleted")
    except SweepBusy as e:
        assert "cancel it first" in str(e)
    _finish(q)
    vb, _ = q.submit_sweep(b, owner="bob")  # the shared ones come from the store
    _finish(q)
    assert _stored(q) == _hashes(a) | _hashes(b)
    size = sum(r[0] for r in q.conn.execute("SELECT length(data) FROM results"))
    usage = {u["owner"]: u for u in q.usage()}
    assert usage["alice"]["results"] == 4 and usage["bob"]["results"] == 4 and usage["bob"]["open_tasks"] == 0
    assert usage["alice"]["bytes"] + usage["bob"]["bytes"] > size  # the shared results count for both

    removed = q.delete_sweep(va.id)
    assert removed.to_json()["tasks"] == 4 and removed.results == 2 and removed.bytes > 0
    assert _stored(q) == _hashes(b)  # only what alice's sweep alone used went
    assert q.get_sweep(va.id) is None and q.delete_sweep(va.id) is None
    assert len([r for p in q.sweep_points(vb.id) for r in p[2]]) == 4  # bob's sweep reads whole
    assert [u["owner"] for u in q.usage()] == ["bob"]

    # an orphan (a sweep deleted by older code) is collected; bob's results stay
    orphan = synthetic_result("f" * 64)
    with q.conn:
        store.insert_result(q.conn, "f" * 64, orphan, store.encode_result(orphan), task_id=0, now=0.0, engine_digest="")
    got = q.collect_garbage()
    assert got.results == 1 and _stored(q) == _hashes(b)
    q.close()


def test_the_api_deletes_for_the_owner_or_an_admin_and_shows_usage(tmp_path):
    client = TestClient(create_app(Settings(data_dir=tmp_path)), client=LOCAL)
    admin = {"Authorization": f"Bearer {read_token(tmp_path)}"}
    q = client.app.state.queue
    bob = {"Authorization": f"Bearer {create_token(q.tokens, 'bob')}"}
    body = {"thicknesses": [3], "velocities": [0.2], "realisations": 2, "sample": {"L": 6.0}}
    sid = client.post(f"{API}/sweeps", json=body, headers=admin).json()["id"]
    r = client.delete(f"{API}/sweeps/{sid}", headers=admin)
    assert r.status_code == 409 and "cancel it first" in r.json()["message"], r.text
    _finish(q)
    assert client.delete(f"{API}/sweeps/{sid}").status_code == 401
    r = client.delete(f"{API}/sweeps/{sid}", headers=bob)
    assert r.status_code == 403 and "may delete it" in r.json()["message"], r.text
    u = client.get(f"{API}/usage").json()
    assert u["users"][0]["owner"] == "admin" and u["users"][0]["results"] == 2 and u["max_queued_per_user"] > 0
    r = client.delete(f"{API}/sweeps/{sid}", headers=admin)
    assert r.status_code == 200 and r.json() == {"sweeps": 1, "tasks": 2, "results": 2, "bytes": r.json()["bytes"]}
    assert client.get(f"{API}/sweeps/{sid}").status_code == 404
    assert client.delete(f"{API}/sweeps/{sid}", headers=admin).status_code == 404
    assert client.get(f"{API}/usage").json()["users"] == []


def test_the_web_page_deletes_a_finished_sweep_with_login_and_csrf(tmp_path):
    c, q, settings = make(tmp_path)
    view, _ = q.submit_sweep(_sweep([0.1]))
    page = c.get(f"/sweeps/{view.id}").text
    assert "delete-button" not in page  # queued: not yet
    _finish(q)
    page = c.get(f"/sweeps/{view.id}").text
    assert "delete-button" in page
    token = csrf_of(page)
    assert c.post(f"/sweeps/{view.id}/delete", data={"csrf": token}).status_code == 401
    login(c, settings)
    assert c.post(f"/sweeps/{view.id}/delete", data={"csrf": "0" * 64}).status_code == 403
    assert q.get_sweep(view.id) is not None
    r = c.post(f"/sweeps/{view.id}/delete", data={"csrf": token}, headers={"Origin": "http://127.0.0.1"})
    assert r.status_code == 303 and q.get_sweep(view.id) is None and not _stored(q)
    assert "The store by user" in c.get("/workers").text


def test_fraglab_archive_saves_the_sweep_then_deletes_it(tmp_path):
    data = tmp_path / "data"
    with LiveServer(data, log_path=tmp_path / "serve.log") as svc:
        body = {"thicknesses": [3.0], "velocities": [0.2, 0.3], "realisations": 2, "sample": {"L": 6.0}}
        import httpx

        sid = httpx.post(svc.url + API + "/sweeps", json=body, headers=svc.auth, timeout=30).json()["id"]
        conn = ["--url", svc.url, "--token", svc.token]
        out = tmp_path / "kept.h5"
        r = subprocess.run([*CLI, "archive", sid, "-o", str(out), *conn], capture_output=True, text=True)
        assert r.returncode == 1 and "is queued" in r.stderr and not out.exists(), r.stderr
        assert len(claim_loop(str(data), "w", 0.0)) == 4
        r = subprocess.run([*CLI, "usage", *conn], capture_output=True, text=True)
        assert r.returncode == 0 and "admin" in r.stdout and "quotas:" in r.stdout, r.stderr
        with job_worker(data):  # the server has no worker: this one writes the export
            r = subprocess.run([*CLI, "archive", sid, "-o", str(out), *conn], capture_output=True, text=True)
        assert r.returncode == 0 and "archived 4 realisation(s)" in r.stdout, r.stderr
        with h5py.File(out) as f:
            assert f.attrs["sweep_id"] == sid and f.attrs["complete"]
            digests = {v for p in f["points"].values() for v in p["realisations/engine_digest"][()]}
            assert len(digests) == 1  # the provenance of every realisation
        assert httpx.get(f"{svc.url}{API}/sweeps/{sid}", headers=svc.auth).status_code == 404
        r = subprocess.run([*CLI, "archive", sid, "-o", str(out), *conn], capture_output=True, text=True)
        assert r.returncode == 1 and "exists" in r.stderr  # never replaced silently
    r = subprocess.run([*CLI, "gc", "--data", str(data)], capture_output=True, text=True)
    assert r.returncode == 0 and "removed 0 stored result(s)" in r.stdout, r.stderr
