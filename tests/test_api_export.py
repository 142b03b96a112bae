"""The REST API's results export (`GET /sweeps/{id}/results.h5`): only points with results,
a damaged cached export written again, the size limit, a long export that blocks nothing, and
the client waiting through 202 (FastAPI TestClient on a real SQLite data directory)."""

from __future__ import annotations

import h5py
import pytest
from fastapi.testclient import TestClient
from fraglab.engine.io.results_io import read_sweep_h5
from fraglab.service.app import create_app
from fraglab.service.auth import read_token
from fraglab.service.config import Settings

from .service_helpers import JOB_WAIT_S, job_worker, run_jobs
from .test_api import API, BODY, LOCAL, complete_some, make_env


@pytest.fixture
def env(tmp_path):
    with job_worker(tmp_path):
        yield make_env(tmp_path)


GRID = {**BODY, "thicknesses": [3, 4], "velocities": [0.2, 0.3, 0.4], "realisations": 1}


def test_export_writes_only_points_with_results(env, tmp_path):
    client, auth, *_ = env
    sid = client.post(f"{API}/sweeps", json=GRID, headers=auth).json()["id"]
    r = client.get(f"{API}/sweeps/{sid}/results.h5")  # no result yet: an empty file, not 6 groups
    assert r.status_code == 200
    (tmp_path / "empty.h5").write_bytes(r.content)
    with h5py.File(tmp_path / "empty.h5", "r") as f:
        assert len(f["points"]) == 0
    complete_some(tmp_path, 1)
    r = client.get(f"{API}/sweeps/{sid}/results.h5")
    (tmp_path / "one.h5").write_bytes(r.content)
    points, attrs = read_sweep_h5(tmp_path / "one.h5")
    assert [(p.H, p.v0, p.n_realisations) for p in points] == [(3.0, 0.2, 1)] and attrs["n_tasks"] == 6


def test_damaged_cached_export_is_written_again(env, tmp_path):
    """Issue 9, item 5: a cached export that was truncated after it was written no longer
    matches the SHA-256 recorded beside it, so it is written again instead of served."""
    client, auth, *_ = env
    sid = client.post(f"{API}/sweeps", json=GRID, headers=auth).json()["id"]
    complete_some(tmp_path, 1)
    good = client.get(f"{API}/sweeps/{sid}/results.h5").content
    (cached,) = [p for p in (tmp_path / "exports").glob(f"{sid}-*.h5")]
    assert (tmp_path / "exports" / (cached.name + ".sha256")).exists()
    with open(cached, "r+b") as f:
        f.truncate(len(good) // 2)
    r = client.get(f"{API}/sweeps/{sid}/results.h5")
    assert r.status_code == 200 and len(r.content) == len(good)
    (tmp_path / "again.h5").write_bytes(r.content)
    points, _ = read_sweep_h5(tmp_path / "again.h5")
    assert [(p.H, p.v0, p.n_realisations) for p in points] == [(3.0, 0.2, 1)]


def test_export_above_the_limit_is_a_clear_413(tmp_path):
    settings = Settings(data_dir=tmp_path, max_export_results=2, export_wait_s=JOB_WAIT_S)
    client = TestClient(create_app(settings), client=LOCAL)
    auth = {"Authorization": f"Bearer {read_token(tmp_path)}"}
    sid = client.post(f"{API}/sweeps", json=GRID, headers=auth).json()["id"]
    complete_some(tmp_path, 2)
    with job_worker(tmp_path):
        assert client.get(f"{API}/sweeps/{sid}/results.h5").status_code == 200
    complete_some(tmp_path, 1)
    for path in ("results.h5", "summary"):
        r = client.get(f"{API}/sweeps/{sid}/{path}")
        assert r.status_code == 413, r.text
        assert "3 results, above the export limit of 2" in r.json()["message"]


def test_a_long_export_is_a_state_and_blocks_nothing(tmp_path):
    """No worker runs the export yet: 45 concurrent GETs of results.h5 all get 202 "exporting"
    and share one export task, and the other endpoints answer meanwhile; once a worker has run
    it, the file is served.  No timing: the test decides when the worker runs."""
    import concurrent.futures as cf

    settings = Settings(data_dir=tmp_path, export_wait_s=0.02)
    app = create_app(settings)
    client = TestClient(app, client=LOCAL)
    auth = {"Authorization": f"Bearer {read_token(tmp_path)}"}
    sid = client.post(f"{API}/sweeps", json=GRID, headers=auth).json()["id"]
    complete_some(tmp_path, 2)
    with cf.ThreadPoolExecutor(16) as pool:
        answers = list(
            pool.map(lambda _: TestClient(app, client=LOCAL).get(f"{API}/sweeps/{sid}/results.h5"), range(45))
        )
    assert {r.status_code for r in answers} == {202}
    body = answers[0].json()
    assert body["state"] == "exporting" and body["n_results"] == 2 and "retry" in body["message"]
    assert answers[0].headers["retry-after"] == "2"
    conn = app.state.queue.conn
    assert conn.execute("SELECT count(*) FROM tasks WHERE kind = 'export'").fetchone()[0] == 1  # one for all 45
    # the rest of the API is not held up by the export
    assert client.get(f"{API}/sweeps").status_code == 200
    assert client.get(f"{API}/workers").status_code == 200
    assert client.get(f"{API}/sweeps/{sid}").status_code == 200
    assert client.post(f"{API}/sweeps", json={**GRID, "seed": 9}, headers=auth).status_code == 201
    assert run_jobs(tmp_path) == 1
    r = client.get(f"{API}/sweeps/{sid}/results.h5")
    assert r.status_code == 200  # served from the file the task wrote
    (tmp_path / "got.h5").write_bytes(r.content)
    assert sum(p.n_realisations for p in read_sweep_h5(tmp_path / "got.h5")[0]) == 2


def test_export_requests_beyond_the_bound_are_refused(tmp_path, monkeypatch):
    """At most MAX_PENDING exports wait: one more distinct export is a 503 with Retry-After."""
    from fraglab.service import jobs

    monkeypatch.setitem(jobs.MAX_PENDING, jobs.TaskKind.EXPORT, 1)
    settings = Settings(data_dir=tmp_path, export_wait_s=0.0)
    client = TestClient(create_app(settings), client=LOCAL)
    auth = {"Authorization": f"Bearer {read_token(tmp_path)}"}
    a = client.post(f"{API}/sweeps", json=GRID, headers=auth).json()["id"]
    b = client.post(f"{API}/sweeps", json={**GRID, "seed": 5}, headers=auth).json()["id"]
    assert client.get(f"{API}/sweeps/{a}/results.h5").status_code == 202
    r = client.get(f"{API}/sweeps/{b}/results.h5")
    assert r.status_code == 503 and r.headers["retry-after"] == "5" and "retry later" in r.json()["message"]


def test_client_fetch_waits_through_202(tmp_path):
    import httpx
    from fraglab.service.client import HDF5_SIGNATURE, ServiceClient

    answers = [
        httpx.Response(202, headers={"Retry-After": "1"}, json={"state": "exporting"}),
        httpx.Response(202, headers={"Retry-After": "1"}, json={"state": "exporting"}),
        httpx.Response(200, content=HDF5_SIGNATURE + b"-bytes"),
    ]
    slept = []
    transport = httpx.MockTransport(lambda request: answers.pop(0))
    with ServiceClient(url="http://127.0.0.1:9", token="t", transport=transport) as c:
        assert c.fetch("abc", tmp_path / "x.h5", sleep=slept.append) == 14
    assert (tmp_path / "x.h5").read_bytes() == HDF5_SIGNATURE + b"-bytes" and slept == [1.0, 1.0]
    answers[:] = [httpx.Response(202, headers={"Retry-After": "1"}, json={"state": "exporting"})] * 3
    from fraglab.service.client import ClientError

    with ServiceClient(url="http://127.0.0.1:9", token="t", transport=transport) as c:
        with pytest.raises(ClientError, match="still being written"):
            c.fetch("abc", tmp_path / "y.h5", wait_s=0, sleep=slept.append)
    assert not (tmp_path / "y.h5").exists()


# ---- issue 9 item 8: Host header check (DNS rebinding) -------------------------------------
