"""One task table for every kind of work (issue 36 step 1): the version 6 migration keeps an
existing store whole, the jobs (export, summary, picture) are deduplicated and bounded, leased
and retried like realisations, and never count in a sweep."""

from __future__ import annotations

import json
import threading

import pytest
from fraglab.service import db
from fraglab.service.config import Settings
from fraglab.service.data.jobs import KEEP_FINISHED, RETRY_FAILED_S
from fraglab.service.db import TaskKind, TaskState
from fraglab.service.executor import ThreadExecutor
from fraglab.service.queue import JobRefused, Queue
from fraglab.service.worker import Worker

from tests.service_helpers import FakeClock, _wait, run_jobs, synthetic_result, tiny_sweep

TASK_COLUMNS = (
    "id, sweep_id, h, v0, realisation, seed, spec_hash, status, priority, attempts, max_attempts, run_after,"
    " lease_owner, lease_expires_at, heartbeat_at, cancel_requested, from_store, progress_json, error,"
    " created_at, started_at, finished_at"
)


def version_5_store(data_dir):
    """A store made by the schema of version 5, with a sweep of 3 tasks (succeeded, running, queued)."""
    conn = db.connect(db.db_path(data_dir))
    for version in range(5):
        for stmt in db._split_sql(db.MIGRATIONS[version]):
            conn.execute(stmt)
    conn.execute("PRAGMA user_version = 5")
    conn.execute(
        "INSERT INTO sweeps (id, sweep_key, spec_json, model_version, n_tasks, created_at, owner)"
        " VALUES ('s1', 'k1', '{}', 'm', 3, 1.0, 'ann')"
    )
    conn.executemany(
        f"INSERT INTO tasks ({TASK_COLUMNS}) VALUES ({', '.join('?' * 22)})",
        [
            (7, "s1", 3.0, 0.2, 0, 11, "ha", "succeeded", 0, 1, 3, 0, None, None, 2.0, 0, 0, None, None, 1.0, 2.0, 3.0),
            (
                8,
                "s1",
                3.0,
                0.2,
                1,
                12,
                "hb",
                "running",
                0,
                1,
                3,
                0,
                "w",
                99.0,
                2.0,
                0,
                0,
                '{"step": 5}',
                None,
                1.0,
                2.0,
                None,
            ),
            (9, "s1", 3.0, 0.3, 0, 13, "hc", "queued", 0, 0, 3, 0, None, None, None, 0, 0, None, "x", 1.0, None, None),
        ],
    )
    before = [tuple(r) for r in conn.execute(f"SELECT {TASK_COLUMNS} FROM tasks ORDER BY id")]
    counters = tuple(conn.execute("SELECT n_queued, n_running, n_succeeded FROM sweeps").fetchone())
    conn.close()
    return before, counters


def test_a_version_5_store_migrates_with_nothing_lost(tmp_path):
    before, counters = version_5_store(tmp_path)
    assert counters == (1, 1, 1)
    q = Queue(tmp_path, clock=FakeClock())
    conn = q.conn
    assert conn.execute("PRAGMA user_version").fetchone()[0] == db.SCHEMA_VERSION >= 6
    assert [tuple(r) for r in conn.execute(f"SELECT {TASK_COLUMNS} FROM tasks ORDER BY id")] == before
    assert {r[0] for r in conn.execute("SELECT kind FROM tasks")} == {"realisation"}
    assert tuple(conn.execute("SELECT n_queued, n_running, n_succeeded FROM sweeps").fetchone()) == counters
    names = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE tbl_name = 'tasks'")}
    assert {"tasks_claim", "tasks_sweep", "tasks_hash", "tasks_lease", "tasks_insert_count"} <= names
    assert "tasks_status_count" in names
    # the counters' triggers work on the new table, and new ids follow the old ones
    t = q.claim("w2", 30)
    assert t is not None and t.id == 9 and t.kind == TaskKind.REALISATION
    assert tuple(conn.execute("SELECT n_queued, n_running FROM sweeps").fetchone()) == (0, 2)
    job = q.jobs.request(TaskKind.EXPORT, "export/a", {}, max_pending=4)
    assert job.id > 9
    assert tuple(conn.execute("SELECT n_queued, n_running FROM sweeps").fetchone()) == (0, 2)  # a job counts nowhere
    with pytest.raises(db.sqlite3.IntegrityError):  # a job has no sweep point, a realisation has one
        conn.execute(
            "INSERT INTO tasks (kind, sweep_id, h, v0, realisation, seed, job_key, created_at)"
            " VALUES ('export', 's1', 1, 1, 5, 1, 'k', 1)"
        )
    q.close()


def test_a_version_6_store_migrates_to_figure_jobs(tmp_path):
    """Version 7 rebuilds the tasks table for its kind CHECK ('figure'): every row of every kind,
    the ids' sequence and the counters' triggers are kept; a version-6 table refuses a figure."""
    version_5_store(tmp_path)
    conn = db.connect(db.db_path(tmp_path))
    for stmt in db._split_sql(db.MIGRATIONS[5]):
        conn.execute(stmt)
    conn.execute("PRAGMA user_version = 6")
    conn.execute(
        "INSERT INTO tasks (id, kind, spec_hash, job_key, args_json, status, created_at)"
        " VALUES (20, 'picture', 'hp', 'picture/p', '{\"a\": 1}', 'succeeded', 4.0)"
    )
    conn.execute("INSERT INTO tasks (kind, job_key, args_json, created_at) VALUES ('export', 'export/e', '{}', 5.0)")
    conn.execute("DELETE FROM tasks WHERE id = 21")  # the highest id is gone; its number is spent
    with pytest.raises(db.sqlite3.IntegrityError):  # version 6 knows no figure
        conn.execute("INSERT INTO tasks (kind, job_key, created_at) VALUES ('figure', 'figure/f', 1)")
    columns = "kind, job_key, args_json, " + TASK_COLUMNS
    before = [tuple(r) for r in conn.execute(f"SELECT {columns} FROM tasks ORDER BY id")]
    assert [r[0] for r in before] == ["realisation"] * 3 + ["picture"] and before[-1][3] == 20
    conn.close()
    q = Queue(tmp_path, clock=FakeClock())
    assert q.conn.execute("PRAGMA user_version").fetchone()[0] == db.SCHEMA_VERSION >= 7
    assert [tuple(r) for r in q.conn.execute(f"SELECT {columns} FROM tasks ORDER BY id")] == before
    assert set(db._V7_KINDS) == set(TaskKind)  # a kind added later needs a migration of its own
    figure = q.jobs.request(TaskKind.FIGURE, "figure/f", {"kind": "moments"}, max_pending=2)
    assert figure.id == 22  # after the spent 21, never a deleted job's number
    t = q.claim("w2", 30, (TaskKind.REALISATION,))
    assert t is not None and t.id == 9
    assert tuple(q.conn.execute("SELECT n_queued, n_running, n_succeeded FROM sweeps").fetchone()) == (0, 2, 1)
    q.close()


def test_a_job_is_one_task_per_file_and_bounded(tmp_path):
    clock = FakeClock()
    q = Queue(tmp_path, clock=clock)
    a = q.jobs.request(TaskKind.SUMMARY, "summary/a", {"x": 1}, max_pending=2)
    assert q.jobs.request(TaskKind.SUMMARY, "summary/a", {"x": 1}, max_pending=2) == a  # the same task
    q.jobs.request(TaskKind.SUMMARY, "summary/b", {}, max_pending=2)
    with pytest.raises(JobRefused):
        q.jobs.request(TaskKind.SUMMARY, "summary/c", {}, max_pending=2)
    q.jobs.request(TaskKind.EXPORT, "export/c", {}, max_pending=2)  # the bound is per kind
    assert q.open_tasks() == 0  # no sweep counts them
    # failed: stays failed for RETRY_FAILED_S, then is asked for again; a picture's stays failed
    t = q.claim("w", 30, (TaskKind.SUMMARY,))
    assert t is not None and t.kind == TaskKind.SUMMARY and t.args == {"x": 1} and t.sweep_id is None
    q.fail(t, "boom", permanent=True)
    assert q.jobs.request(TaskKind.SUMMARY, "summary/a", {}, max_pending=9).state == TaskState.FAILED
    clock.advance(RETRY_FAILED_S + 1)
    assert q.jobs.request(TaskKind.SUMMARY, "summary/a", {}, max_pending=9).state == TaskState.QUEUED
    p = q.jobs.request(TaskKind.PICTURE, "picture/p", {}, max_pending=9, retry_failed=False, spec_hash="h")
    q.fail(q.claim("w", 30, (TaskKind.PICTURE,)), "differs", permanent=True)
    clock.advance(RETRY_FAILED_S + 1)
    assert q.jobs.request(TaskKind.PICTURE, "picture/p", {}, max_pending=9, retry_failed=False).id == p.id


def test_finished_jobs_are_kept_bounded(tmp_path):
    q = Queue(tmp_path, clock=FakeClock())
    for i in range(KEEP_FINISHED + 5):
        q.jobs.request(TaskKind.EXPORT, f"export/{i}", {}, max_pending=1)
        q.complete_job(q.claim("w", 30))
    n = q.conn.execute("SELECT count(*) FROM tasks WHERE kind = 'export'").fetchone()[0]
    assert n == KEEP_FINISHED + 1  # the kept finished ones and the one just done


def test_a_job_survives_a_lost_worker_and_a_realisation_completion_leaves_it_alone(tmp_path):
    clock = FakeClock()
    q = Queue(tmp_path, clock=clock)
    sweep = tiny_sweep(n_v0=1, realisations=1)
    q.submit_sweep(sweep)
    spec_hash = sweep.point_spec(3.0, sweep.velocities[0], 0).spec_hash()
    pic = q.jobs.request(TaskKind.PICTURE, "picture/x", {}, max_pending=9, spec_hash=spec_hash)
    t = q.claim("w1", 30)
    assert t is not None and t.kind == TaskKind.PICTURE  # jobs go first
    clock.advance(31)  # w1 died holding it
    assert q.reap() == {"queued": 1}
    real = q.claim("w2", 30, (TaskKind.REALISATION,))
    assert real is not None and q.complete(real, synthetic_result(real.spec_hash))
    assert q.jobs.get(pic.key).state == TaskState.QUEUED  # not "completed from the store"
    clock.advance(3)  # its retry back-off
    again = q.claim("w2", 30)
    assert again is not None and again.id == pic.id and again.attempts == 2
    assert q.complete_job(again) and q.jobs.get(pic.key).state == TaskState.SUCCEEDED


def test_the_worker_runs_a_job_through_its_executor(tmp_path):
    """A summary task: the worker's ThreadExecutor runs its work, which writes the file atomically."""
    q = Queue(tmp_path)
    sweep = tiny_sweep(n_v0=1, realisations=2)
    view, _ = q.submit_sweep(sweep)
    while (t := q.claim("w", 30, (TaskKind.REALISATION,))) is not None:
        q.complete(t, synthetic_result(t.spec_hash, seed=t.id))
    from fraglab.service.jobs import ask_summary

    target, job = ask_summary(q, tmp_path, q.get_sweep(view.id, detail=False))
    submitted = []

    class Recording(ThreadExecutor):
        def submit(self, key, work):
            submitted.append(key)
            return super().submit(key, work)

    w = Worker(Settings(data_dir=tmp_path, poll_s=0.01), executor=Recording(), worker_id="w", queue=q)
    w.run(idle_exit_s=0)
    assert submitted == [str(job.id)] and q.jobs.get(job.key).state == TaskState.SUCCEEDED
    summary = json.loads(target.read_text())
    assert [p["realisations"] for p in summary["points"]] == [2]
    assert not list(target.parent.glob(".*.tmp"))
    assert run_jobs(tmp_path) == 0  # nothing left


def test_a_job_does_not_wait_for_a_running_realisation(tmp_path):
    """The worker's executor is full (one realisation, held here): a summary asked for meanwhile
    is claimed and done beside it."""
    q = Queue(tmp_path)
    view, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=1))
    started, gate = threading.Event(), threading.Event()

    def held(spec, progress=None):
        started.set()
        assert gate.wait(300), "the test never opened the gate"
        return synthetic_result(spec.spec_hash())

    w = Worker(Settings(data_dir=tmp_path, poll_s=0.01), executor=ThreadExecutor(fn=held), worker_id="w")
    t = threading.Thread(target=w.run, kwargs={"max_tasks": 2}, daemon=True)
    t.start()
    try:
        assert started.wait(300)
        from fraglab.service.jobs import ask_summary

        _, job = ask_summary(q, tmp_path, q.get_sweep(view.id, detail=False))
        _wait(lambda: q.jobs.get(job.key).state == TaskState.SUCCEEDED, 300, "the summary beside the realisation")
        assert not gate.is_set() and q.get_sweep(view.id).counts.running == 1
    finally:
        gate.set()
        t.join(300)
    assert q.get_sweep(view.id).state == "succeeded"


def test_a_worker_claims_only_its_kinds(tmp_path):
    with pytest.raises(ValueError, match="task_kinds"):
        Settings(data_dir=tmp_path, task_kinds="export,nonsense")
    s = Settings(data_dir=tmp_path, task_kinds="export, picture")
    assert s.claim_kinds == (TaskKind.EXPORT, TaskKind.PICTURE)
    q = Queue(tmp_path)
    q.submit_sweep(tiny_sweep(n_v0=1, realisations=1))
    assert q.claim("w", 30, s.claim_kinds) is None
