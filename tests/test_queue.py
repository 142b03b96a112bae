"""Queue semantics on a real SQLite file: claims, leases, retries, cancel, priorities, store.

Pure queue tests: results are synthetic (tests.service_helpers), the engine is not run.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import sqlite3
import threading
import time

import pytest
from fraglab.engine.version import engine_source_digest
from fraglab.service import db
from fraglab.service.config import Settings
from fraglab.service.data.views import TaskCounts
from fraglab.service.executor import ThreadExecutor
from fraglab.service.queue import Queue, encode_result
from fraglab.service.worker import Worker

from tests.service_helpers import FakeClock, _wait, claim_loop, synthetic_result, tiny_sweep


@pytest.fixture
def clock():
    return FakeClock()


@pytest.fixture
def q(tmp_path, clock):
    """A queue on the fake ``clock``: leases and back-offs pass when the test advances it."""
    queue = Queue(tmp_path, clock=clock)
    yield queue
    queue.close()


def assert_counters_consistent(q: Queue) -> None:
    """The trigger-maintained counters of every sweep equal a fresh count of its tasks."""
    for s in q.conn.execute("SELECT * FROM sweeps"):
        actual = {st: 0 for st in db.TASK_STATES}
        for r in q.conn.execute("SELECT status, count(*) FROM tasks WHERE sweep_id = ? GROUP BY status", (s["id"],)):
            actual[r[0]] = r[1]
        assert {st: s[f"n_{st}"] for st in db.TASK_STATES} == actual
        assert sum(actual.values()) == s["n_tasks"]
        assert (
            s["n_from_store"]
            == q.conn.execute(
                "SELECT count(*) FROM tasks WHERE sweep_id = ? AND status = 'succeeded' AND from_store = 1", (s["id"],)
            ).fetchone()[0]
        )


def test_schema_version_and_wal(tmp_path):
    q = Queue(tmp_path)
    assert q.conn.execute("PRAGMA user_version").fetchone()[0] == db.SCHEMA_VERSION
    assert q.conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert q.conn.execute("PRAGMA busy_timeout").fetchone()[0] > 0
    Queue(tmp_path).close()  # re-opening an up-to-date database is a no-op
    q.conn.execute(f"PRAGMA user_version = {db.SCHEMA_VERSION + 1}")
    with pytest.raises(db.DatabaseError, match="newer"):
        Queue(tmp_path)


def test_concurrent_claimers_in_processes_never_share_a_task(tmp_path):
    q = Queue(tmp_path)
    sweep = tiny_sweep(n_v0=10, realisations=24)
    view, created = q.submit_sweep(sweep)
    assert created and view.n_tasks == 240
    start = time.time() + 1.5
    with cf.ProcessPoolExecutor(6, mp_context=mp.get_context("spawn")) as pool:
        futs = [pool.submit(claim_loop, str(tmp_path), f"w{i}", start) for i in range(6)]
        claimed = [f.result(timeout=120) for f in futs]
    flat = [t for c in claimed for t in c]
    assert len(flat) == len(set(flat)) == 240  # every task once, none twice
    assert sum(1 for c in claimed if c) >= 2  # really concurrent
    rows = q.task_rows(view.id)
    assert all(r["status"] == "succeeded" and r["attempts"] == 1 for r in rows)
    assert q.conn.execute("SELECT count(*) FROM results").fetchone()[0] == 240
    assert q.get_sweep(view.id).state == "succeeded"
    assert_counters_consistent(q)


def test_lease_expiry_requeues_and_fences_the_old_owner(q, clock):
    view, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=1))
    t1 = q.claim("w1", lease_s=0.2)
    assert t1 is not None and t1.attempts == 1
    assert q.claim("w2", lease_s=0.2) is None  # nothing else to claim
    clock.advance(0.2)
    assert q.reap(backoff_s=0.0) == {}  # expires after the lease, not at it
    clock.advance(0.01)
    assert q.reap(backoff_s=0.0) == {"queued": 1}
    row = q.task_rows(view.id)[0]
    assert row["status"] == "queued" and "lease expired" in row["error"]
    t2 = q.claim("w2", lease_s=30)
    assert t2.id == t1.id and t2.attempts == 2
    # The presumed-dead first owner wakes up: its heartbeat and completion are refused.
    assert not q.heartbeat(t1, 30).ok
    assert q.complete(t1, synthetic_result(t1.spec_hash)) is False
    row = q.task_rows(view.id)[0]
    assert row["status"] == "running" and row["lease_owner"] == "w2"
    assert q.complete(t2, synthetic_result(t2.spec_hash)) is True
    assert q.conn.execute("SELECT count(*) FROM results").fetchone()[0] == 1  # stored once
    assert_counters_consistent(q)


def test_retries_then_failed_with_error_text(q):
    view, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=1), max_attempts=3)
    states = []
    for _ in range(3):
        t = q.claim("w", 30)
        assert t is not None
        states.append(q.fail(t, "RuntimeError: energy blew up", backoff_s=0.0))
    assert states == ["queued", "queued", "failed"]
    assert q.claim("w", 30) is None
    v = q.get_sweep(view.id)
    assert v.state == "failed" and v.counts.failed == 1 and v.finished_at is not None
    assert "attempt 3/3" in v.errors[0].error and "energy blew up" in v.errors[0].error
    # Resubmitting the identical sweep resumes it: the failed task is queued again.
    v2, created = q.submit_sweep(tiny_sweep(n_v0=1, realisations=1))
    assert not created and v2.id == view.id and v2.counts.queued == 1
    assert q.claim("w", 30).attempts == 1
    assert_counters_consistent(q)


def test_backoff_delays_the_retry(q, clock):
    """A failed attempt waits base * 2**(attempts - 1) before its retry (db.retry_delay)."""
    q.submit_sweep(tiny_sweep(n_v0=1, realisations=1))
    t = q.claim("w", 30)
    assert q.fail(t, "boom", backoff_s=0.5) == "queued"
    clock.advance(0.49)
    assert q.claim("w", 30) is None  # still backing off
    clock.advance(0.01)
    t = q.claim("w", 30)
    assert t is not None and t.attempts == 2
    assert q.fail(t, "boom", backoff_s=0.5) == "queued"
    clock.advance(0.99)  # the second back-off is twice the first
    assert q.claim("w", 30) is None
    clock.advance(0.01)
    assert q.claim("w", 30) is not None


def test_lease_expiry_counts_attempts_then_fails(q, clock):
    view, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=1), max_attempts=2)
    for expected in ({"queued": 1}, {"failed": 1}):
        assert q.claim("w", lease_s=0.05) is not None
        clock.advance(0.1)
        assert q.reap(backoff_s=0.0) == expected
    row = q.task_rows(view.id)[0]
    assert row["status"] == "failed" and "attempt 2/2: lease expired" in row["error"]


def test_cancel_queued_at_once_and_running_at_heartbeat(q):
    view, _ = q.submit_sweep(tiny_sweep(n_v0=2, realisations=2))
    t = q.claim("w", 30)
    assert q.heartbeat(t, 30).cancel_requested is False
    v = q.cancel_sweep(view.id)
    assert v.counts == TaskCounts(queued=0, running=1, succeeded=0, failed=0, cancelled=3)
    assert v.state == "cancelling"
    assert q.claim("w2", 30) is None
    hb = q.heartbeat(t, 30)
    assert hb.ok and hb.cancel_requested
    assert q.mark_cancelled(t)
    v = q.get_sweep(view.id)
    assert v.state == "cancelled" and v.finished_at is not None
    assert q.cancel_sweep("nope") is None
    assert_counters_consistent(q)


def test_cancelled_tasks_are_not_progress(q):
    """A cancel leaves the bar where the work stopped (issue 23, item 9): 1 of 4 tasks done is
    25 % while cancelling and once cancelled, with no rate or ETA while the running task
    stops (the cancelled tasks used to count as done: a full bar with an ETA)."""
    view, _ = q.submit_sweep(tiny_sweep(n_v0=2, realisations=2))
    t1 = q.claim("w", 30)
    assert q.complete(t1, synthetic_result(t1.spec_hash))
    t2 = q.claim("w", 30)
    v = q.cancel_sweep(view.id)
    v = q.get_sweep(view.id)
    assert v.state == "cancelling" and v.done == 1 and v.progress == 0.25
    assert v.eta_s is None and v.rate_per_s is None
    assert q.mark_cancelled(t2)
    v = q.get_sweep(view.id)
    assert v.state == "cancelled" and v.done == 1 and v.progress == 0.25
    assert v.counts.cancelled == 3


def test_reaper_cancels_an_expired_task_of_a_cancelled_sweep(q, clock):
    view, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=1))
    q.claim("w", lease_s=0.05)
    q.cancel_sweep(view.id)
    clock.advance(0.1)
    assert q.reap(0.0) == {"cancelled": 1}
    assert q.get_sweep(view.id).state == "cancelled"


def test_priorities_order_the_queue(q):
    low, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=3, seed=1), priority=-5)
    high, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=3, seed=2), priority=10)
    mid, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=3, seed=3), priority=0)
    order = [q.claim("w", 30).sweep_id for _ in range(9)]
    assert order == [high.id] * 3 + [mid.id] * 3 + [low.id] * 3


def test_identical_resubmission_returns_the_existing_sweep(q):
    a, created_a = q.submit_sweep(tiny_sweep(), name="first", priority=1)
    b, created_b = q.submit_sweep(tiny_sweep(), name="second", priority=9)
    assert created_a and not created_b and a.id == b.id
    assert q.conn.execute("SELECT count(*) FROM tasks").fetchone()[0] == a.n_tasks
    c, created_c = q.submit_sweep(tiny_sweep(seed=2))
    assert created_c and c.id != a.id


def test_result_write_is_idempotent_and_shared_between_sweeps(q):
    big, _ = q.submit_sweep(tiny_sweep(n_v0=2, realisations=2))
    # A second sweep asks for a subset of the same realisations while the first runs.
    sub_spec = tiny_sweep(n_v0=1, realisations=2)
    sub, created = q.submit_sweep(sub_spec)
    assert created and sub.counts.queued == 2
    t = q.claim("w1", 30)
    assert t.sweep_id == big.id
    # The other sweep's copy of the running realisation is not handed out meanwhile.
    claimed = [q.claim("w2", 30) for _ in range(3)]
    hashes = {c.spec_hash for c in claimed if c}
    assert t.spec_hash not in hashes
    assert q.complete(t, synthetic_result(t.spec_hash)) is True
    assert q.complete(t, synthetic_result(t.spec_hash)) is False  # a repeat changes nothing
    for c in claimed:
        if c:
            q.complete(c, synthetic_result(c.spec_hash))
    while (c := q.claim("w3", 30)) is not None:
        q.complete(c, synthetic_result(c.spec_hash))
    n_results = q.conn.execute("SELECT count(*) FROM results").fetchone()[0]
    assert n_results == 4  # one per distinct realisation
    vb, vs = q.get_sweep(big.id), q.get_sweep(sub.id)
    assert vb.state == vs.state == "succeeded"
    assert vs.from_store >= 1
    # A sweep whose realisations are all stored completes at submission.
    again, created = q.submit_sweep(tiny_sweep(n_v0=2, realisations=1))
    assert created and again.state == "succeeded" and again.from_store == again.n_tasks == 2
    pts = q.sweep_points(big.id)
    assert [(H, v, len(r)) for H, v, r in pts] == [(3.0, 0.1, 2), (3.0, 0.15, 2)]
    assert_counters_consistent(q)


def test_release_on_drain_does_not_count_an_attempt(q):
    view, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=1))
    t = q.claim("w", 30)
    assert q.release(t)
    row = q.task_rows(view.id)[0]
    assert row["status"] == "queued" and row["attempts"] == 0 and row["lease_owner"] is None


def test_claim_of_a_stored_realisation_completes_without_running(tmp_path):
    q = Queue(tmp_path)
    view, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=1))
    spec_hash = q.task_rows(view.id)[0]["spec_hash"]
    # The result appears in the store after submission (another sweep of this engine computed it).
    blob = encode_result(synthetic_result(spec_hash))
    q.conn.execute(
        "INSERT INTO results (spec_hash, model_version, data, sha256, created_at, engine_digest) VALUES (?, ?, ?, ?, ?, ?)",
        (spec_hash, view.model_version, blob, db.sha256_hex(blob), time.time(), engine_source_digest()),
    )

    def never(spec, progress=None):
        raise AssertionError("the engine must not run for a stored realisation")

    w = Worker(Settings(data_dir=tmp_path, lease_s=2, poll_s=0.05), executor=ThreadExecutor(never), queue=q)
    w.run(max_tasks=1, idle_exit_s=2)
    assert w.n_run == 0 and w.n_done == 1
    v = q.get_sweep(view.id)
    assert v.state == "succeeded" and v.from_store == 1


def _cooperative_fn(started: threading.Event):
    """A stand-in for the engine that reports progress until it is cancelled."""

    def fn(spec, progress=None):
        started.set()
        for step in range(100000):
            progress({"step": step, "t": step * 0.02, "n_broken": 0, "e_kin": 1.0, "e_el": 0.0, "phase": 0})
            time.sleep(0.01)
        raise AssertionError("was never cancelled")

    return fn


def test_cancel_stops_a_running_task_at_the_next_heartbeat(tmp_path):
    q = Queue(tmp_path)
    view, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=1))
    started = threading.Event()
    settings = Settings(data_dir=tmp_path, lease_s=1.5, heartbeat_s=0.2, poll_s=0.05)
    w = Worker(settings, executor=ThreadExecutor(_cooperative_fn(started)), queue=Queue(tmp_path))
    th = threading.Thread(target=w.run, kwargs={"max_tasks": 1, "idle_exit_s": 3}, daemon=True)
    th.start()
    assert started.wait(10)

    def progress_step():
        running = q.get_sweep(view.id).running
        return running and (running[0].progress or {}).get("step")

    assert _wait(progress_step, 10, "the first progress on a heartbeat") > 0  # progress rides on heartbeats
    t0 = time.monotonic()
    q.cancel_sweep(view.id)
    _wait(lambda: q.get_sweep(view.id).state == "cancelled", 5, "the cancel to stop the run")
    assert time.monotonic() - t0 < 2.0
    w.stop()
    th.join(5)


def test_draining_worker_gives_an_unfinished_task_back(tmp_path):
    q = Queue(tmp_path)
    view, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=1))
    started = threading.Event()
    settings = Settings(data_dir=tmp_path, lease_s=3, heartbeat_s=0.2, poll_s=0.05, grace_s=0.3)
    w = Worker(settings, executor=ThreadExecutor(_cooperative_fn(started)), queue=Queue(tmp_path))
    th = threading.Thread(target=w.run, daemon=True)
    th.start()
    assert started.wait(10)
    w.stop()  # as SIGTERM does
    th.join(10)
    assert not th.is_alive()
    row = q.task_rows(view.id)[0]
    assert row["status"] == "queued" and row["attempts"] == 0
    assert [x.state for x in q.list_workers()] == ["stopped"]


def test_busy_database_is_waited_for_not_failed(tmp_path):
    q = Queue(tmp_path, busy_timeout=5)
    q.submit_sweep(tiny_sweep(n_v0=1, realisations=2))
    blocker = sqlite3.connect(str(db.db_path(tmp_path)), isolation_level=None, check_same_thread=False)
    blocker.execute("BEGIN IMMEDIATE")
    threading.Timer(0.5, lambda: blocker.execute("COMMIT")).start()
    t0 = time.monotonic()
    assert q.claim("w", 30) is not None
    assert time.monotonic() - t0 >= 0.4


def test_a_run_that_ignores_cancellation_is_abandoned(tmp_path, monkeypatch):
    import fraglab.service.worker as worker_mod

    monkeypatch.setattr(worker_mod, "STOP_WAIT_S", 0.3)
    q = Queue(tmp_path)
    view, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=1))
    started = threading.Event()

    def deaf(spec, progress=None):  # never calls progress, so never sees the cancel
        started.set()
        time.sleep(5)
        raise AssertionError("should have been abandoned")

    w = Worker(
        Settings(data_dir=tmp_path, lease_s=2, heartbeat_s=0.1, poll_s=0.05),
        executor=ThreadExecutor(deaf),
        queue=Queue(tmp_path),
    )
    th = threading.Thread(target=w.run, daemon=True)
    th.start()
    assert started.wait(10)
    q.cancel_sweep(view.id)
    th.join(4)
    assert not th.is_alive()  # the worker ended itself (to be restarted fresh)
    assert q.get_sweep(view.id).state == "cancelled"


def test_repeated_grid_value_is_refused_before_any_write(q):
    """Issue 9 item 2: a repeated H or v0 raised sqlite3.IntegrityError (a 500 in the API);
    the queue now refuses it with a ValueError naming the field, and writes nothing."""
    from dataclasses import replace

    base = tiny_sweep(n_v0=2, thicknesses=(3.0, 4.0))
    for field, sweep in (
        ("thicknesses", replace(base, thicknesses=(3.0, 4.0, 3.0))),
        ("velocities", replace(base, velocities=(0.2, 0.2))),
    ):
        with pytest.raises(ValueError, match=f"is repeated in {field}"):
            q.submit_sweep(sweep)
    assert q.conn.execute("SELECT count(*) FROM sweeps").fetchone()[0] == 0
    assert q.conn.execute("SELECT count(*) FROM tasks").fetchone()[0] == 0


def test_queue_quota_counts_only_tasks_that_would_queue(q):
    """Issue 9 item 9: the quota is checked in the write transaction; stored results
    (from_store tasks) do not count, and a refused submission writes nothing."""
    from fraglab.service.queue import QuotaExceeded

    view, _ = q.submit_sweep(tiny_sweep(n_v0=2, realisations=2, seed=1), max_open_tasks=4)
    assert view.counts.queued == 4
    with pytest.raises(QuotaExceeded, match="above the quota of 4"):
        q.submit_sweep(tiny_sweep(n_v0=1, realisations=1, seed=2), max_open_tasks=4)
    assert q.conn.execute("SELECT count(*) FROM sweeps").fetchone()[0] == 1
    while (t := q.claim("w", 30)) is not None:
        q.complete(t, synthetic_result(t.spec_hash, seed=t.id))
    # the same realisations under another sweep come from the store: nothing queued, no quota used
    view, created = q.submit_sweep(tiny_sweep(n_v0=1, realisations=2, seed=1), name="subset", max_open_tasks=0)
    assert created and view.state == "succeeded" and view.from_store == 2
    assert q.open_tasks() == 0
    assert_counters_consistent(q)


# ---- issue 9 item 13: the worker registry tells the truth -------------------------------------
def test_a_worker_is_busy_from_its_claim_not_its_first_heartbeat(q):
    q.submit_sweep(tiny_sweep(n_v0=1, realisations=1))
    q.register_worker("w1")
    assert [w.state for w in q.list_workers()] == ["idle"]
    task = q.claim("w1", 30)
    (w,) = q.list_workers()
    assert w.state == "running" and w.task_id == task.id  # no heartbeat yet
    q.complete(task, synthetic_result(task.spec_hash))
    assert [(w.state, w.task_id, w.n_done) for w in q.list_workers()] == [("idle", None, 1)]


def test_a_dead_worker_shows_lost_at_once(q, clock):
    import subprocess
    import sys

    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()  # a pid that no longer exists
    q.register_worker("dead", pid=gone.pid)
    q.register_worker("alive")  # this process
    q.register_worker("stopped")
    q.worker_seen("stopped", "stopped")
    states = {w.id: w.state for w in q.list_workers()}
    assert states == {"dead": "lost", "alive": "idle", "stopped": "stopped"}
    # the supervisor saw it exit: stored as lost (whatever host the registry is read from)
    assert q.worker_exited(gone.pid) == 1
    assert q.conn.execute("SELECT state FROM workers WHERE id = 'dead'").fetchone()[0] == "lost"
    assert q.worker_exited(gone.pid) == 0  # once
    # a worker not heard from for longer than stale_s is lost too (another host, or a hung one)
    clock.advance(100)
    assert {w.id: w.state for w in q.list_workers(stale_s=60)}["alive"] == "lost"
    assert Settings(lease_s=30).worker_stale_s == 30 and Settings(lease_s=1).worker_stale_s == 4.5


def test_worker_states_are_checked_by_the_schema(q):
    """workers.state holds a WorkerState (schema version 5): another value is refused."""
    q.register_worker("w")
    with pytest.raises(sqlite3.IntegrityError, match="CHECK"):
        q.conn.execute("UPDATE workers SET state = 'napping' WHERE id = 'w'")
    with pytest.raises(ValueError):
        q.worker_seen("w", "napping")
    assert [w.state for w in q.list_workers()] == ["idle"]


def test_a_version_4_registry_migrates_to_checked_states(tmp_path):
    """An existing database's workers keep their rows; a state this version does not know
    (none was ever written) becomes lost."""
    conn = db.connect(db.db_path(tmp_path))
    for version in range(4):
        for stmt in db._split_sql(db.MIGRATIONS[version]):
            conn.execute(stmt)
    conn.execute("PRAGMA user_version = 4")
    conn.executemany(
        "INSERT INTO workers (id, pid, host, state, task_id, started_at, last_seen, n_done)"
        " VALUES (?, 1, 'elsewhere', ?, NULL, 1.0, 2.0, 3)",
        [("a", "stopped"), ("b", "confused")],
    )
    conn.close()
    q = Queue(tmp_path)
    assert q.conn.execute("PRAGMA user_version").fetchone()[0] == db.SCHEMA_VERSION >= 5
    rows = [
        tuple(r)
        for r in q.conn.execute("SELECT id, pid, host, state, started_at, last_seen, n_done FROM workers ORDER BY id")
    ]
    assert rows == [("a", 1, "elsewhere", "stopped", 1.0, 2.0, 3), ("b", 1, "elsewhere", "lost", 1.0, 2.0, 3)]
    sql = q.conn.execute("SELECT sql FROM sqlite_master WHERE name = 'workers'").fetchone()[0]
    assert all(f"'{s}'" in sql for s in db.WorkerState)
    q.close()
