"""Helpers for the service's tests and benchmarks: synthetic results, a fake clock, claim loops,
tiny sweeps, a live ``fraglab serve`` and the API fuzzer (test code, not shipped in the wheel)."""

from __future__ import annotations

import contextlib
import os
import subprocess
import threading

import numpy as np
from fraglab.engine.result import HISTORY_COLUMNS, RealisationResult
from fraglab.engine.version import MODEL_VERSION


def synthetic_result(spec_hash: str, seed: int = 0, n_fragments: int = 3) -> RealisationResult:
    """A small, valid RealisationResult with deterministic contents (for queue/store tests)."""
    rng = np.random.default_rng(seed)
    masses = np.sort(rng.uniform(0.5, 10.0, n_fragments))[::-1].copy()
    return RealisationResult(
        spec_hash=spec_hash,
        model_version=MODEL_VERSION,
        seed=seed,
        n_particles=10 * n_fragments,
        n_beams=40 * n_fragments,
        n_broken=5,
        n_impacted=2,
        total_mass=float(masses.sum()),
        mean_particle_mass=0.5,
        packing_fraction=0.6,
        sound_speed=1.5,
        steps=100,
        relaxed=True,
        stop_reason="relaxed",
        wall_time=0.01,
        fragment_mass=masses,
        fragment_size=np.arange(n_fragments, 0, -1, dtype=np.int64),
        fragment_class=np.zeros(n_fragments, dtype=np.int8),
        fragment_bbox=np.zeros((n_fragments, 6)),
        energy_history=np.zeros((2, len(HISTORY_COLUMNS))),
        break_step=np.arange(5, dtype=np.int64),
        break_beam=np.arange(5, dtype=np.int64),
        break_mode=np.zeros(5, dtype=np.int8),
    )


#: the kinds of task a job worker runs: the API's files, no realisation
JOBS = "export,summary,picture,figure"
#: export_wait_s of the apps whose requests wait for a job worker: the wait ends when the job
#: does (this bound only keeps a broken test from hanging)
JOB_WAIT_S = 300.0


def run_jobs(data_dir, kinds: str = JOBS) -> int:
    """Run the queued tasks of ``kinds`` (default the jobs: exports, summaries, pictures, figures) of
    ``data_dir`` in this thread, as a worker does, until none is left; returns how many were done."""
    from fraglab.service.config import Settings
    from fraglab.service.worker import Worker

    w = Worker(Settings(data_dir=data_dir, task_kinds=kinds, poll_s=0.01), worker_id="test-jobs")
    w.run(idle_exit_s=0)
    return w.n_done


def drawn(c, url: str, data_dir):
    """GET the figure at ``url``: a 503 with Retry-After while no worker drew it, then (once a
    worker ran the figure job) the PNG."""
    r = c.get(url)
    if r.status_code == 503:
        assert "being drawn" in r.json()["message"] and r.headers["retry-after"] == "2", r.text
        assert run_jobs(data_dir) == 1
        r = c.get(url)
    assert r.status_code == 200 and r.content[:8] == b"\x89PNG\r\n\x1a\n", r.text
    return r


@contextlib.contextmanager
def job_worker(data_dir):
    """A worker thread of this process that runs the jobs of ``data_dir`` while the block
    runs (a request that waits for its job then gets its file)."""
    from fraglab.service.config import Settings
    from fraglab.service.worker import Worker

    w = Worker(Settings(data_dir=data_dir, task_kinds=JOBS, poll_s=0.01), worker_id="test-job-worker")
    t = threading.Thread(target=w.run, name="test-job-worker", daemon=True)
    t.start()
    try:
        yield w
    finally:
        w.stop()
        t.join(120)


class FakeClock:
    """A clock for the data layer (``Queue(data_dir, clock=FakeClock())``) that moves only
    when the test says so: leases expire and back-offs pass without sleeping."""

    def __init__(self, start: float = 1_700_000_000.0):
        self.t = float(start)

    def __call__(self) -> float:
        return self.t

    def advance(self, seconds: float) -> None:
        if seconds < 0:
            raise ValueError(f"seconds = {seconds}: a clock only moves forward")
        self.t += seconds


def claim_loop(
    data_dir: str,
    worker_id: str,
    start_at: float,
    lease_s: float = 30.0,
    complete: bool = True,
    max_claims: int | None = None,
) -> list[int]:
    """Claim (and complete with a synthetic result) until the queue is empty; returns the
    claimed task ids.  Runs in a separate process in the concurrency test and the benchmark;
    ``start_at`` (a time.time() value) lines the processes up."""
    import time

    from fraglab.service.queue import Queue

    q = Queue(data_dir)
    q.register_worker(worker_id)
    while time.time() < start_at:
        time.sleep(0.001)
    got: list[int] = []
    while max_claims is None or len(got) < max_claims:
        t = q.claim(worker_id, lease_s)
        if t is None:
            break
        got.append(t.id)
        if complete:
            q.complete(t, synthetic_result(t.spec_hash, seed=t.id % 1000, n_fragments=2))
    q.close()
    return got


def tiny_sweep(n_v0: int = 2, realisations: int = 2, seed: int = 1, thicknesses=(3.0,), **kw):
    """A SweepSpec of tiny plates with a fixed sound speed (no sound-speed measurement)."""
    from fraglab.engine.run.sweepgrid import SweepSpec

    velocities = [round(0.1 + 0.05 * i, 6) for i in range(n_v0)]
    return SweepSpec(
        thicknesses=list(thicknesses),
        velocities=velocities,
        realisations=realisations,
        seed=seed,
        sample={"L": 6.0},
        impact={"sound_speed": 1.5},
        **kw,
    ).validate()


def _wait(cond, timeout_s: float, what: str, interval_s: float = 0.05):
    """Poll ``cond`` until it returns a true value (returned), at most ``timeout_s``."""
    import time

    deadline = time.monotonic() + timeout_s
    while True:
        v = cond()
        if v:
            return v
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        time.sleep(interval_s)


class LiveServer:
    """A real ``fraglab serve`` on loopback (port chosen by the OS), in its own process group.

    ``entry``: the argv prefix that runs the CLI (default ``python -m fraglab.cli.main``;
    the fault suite passes a wrapper, the install test an installed ``fraglab``); ``cwd``: the
    server's working directory.  The URL comes from the ``server.json`` the server writes once
    it is bound; :meth:`start` returns when ``/health`` answers."""

    def __init__(
        self,
        data_dir,
        *,
        workers: int = 0,
        args=(),
        env: dict | None = None,
        entry=None,
        cwd=None,
        log_path=None,
        start_timeout_s: float = 120.0,
    ):
        import sys
        from pathlib import Path

        self.data_dir = Path(data_dir)
        self.entry = list(entry or [sys.executable, "-m", "fraglab.cli.main"])
        self.argv = [
            "serve",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--workers",
            str(workers),
            "--data",
            str(self.data_dir),
            *map(str, args),
        ]
        self.env, self.cwd, self.log_path, self.start_timeout_s = env, cwd, log_path, start_timeout_s
        self._proc: subprocess.Popen | None = None
        self.url = ""

    @property
    def proc(self) -> subprocess.Popen:
        if self._proc is None:
            raise RuntimeError("the server was not started")
        return self._proc

    def start(self) -> "LiveServer":
        import json

        import httpx
        from fraglab.service.instance import server_file

        env = {k: v for k, v in os.environ.items() if not k.startswith("FRAGLAB_") or k == "FRAGLAB_CACHE"}
        env.update(self.env or {})
        if self.log_path:
            with open(self.log_path, "ab") as log:
                self._proc = subprocess.Popen(
                    self.entry + self.argv,
                    env=env,
                    cwd=self.cwd,
                    stdin=subprocess.DEVNULL,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    start_new_session=True,
                )
        else:
            self._proc = subprocess.Popen(
                self.entry + self.argv,
                env=env,
                cwd=self.cwd,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )

        def bound():
            if self.proc.poll() is not None:
                raise RuntimeError(f"fraglab serve exited with status {self.proc.returncode} (log: {self.log_path})")
            try:
                info = json.loads(server_file(self.data_dir).read_text())
            except (OSError, ValueError):
                return None
            return info["url"] if info.get("pid") == self.proc.pid else None

        self.url = _wait(bound, self.start_timeout_s, "fraglab serve to bind")

        def healthy():  # answering: ok (200), or degraded (503: e.g. workers still starting)
            bound()
            try:
                return httpx.get(self.url + "/api/v1/health", timeout=5).status_code in (200, 503)
            except httpx.HTTPError:
                return False

        _wait(healthy, self.start_timeout_s, "/api/v1/health")
        return self

    @property
    def token(self) -> str:
        from fraglab.service.auth import read_token

        return read_token(self.data_dir)

    @property
    def auth(self) -> dict:
        return {"Authorization": f"Bearer {self.token}"}

    def children(self) -> list[int]:
        """Live child processes of the server (its workers)."""
        from fraglab.service.data.workers import pid_alive

        out = []
        for d in os.listdir("/proc"):
            if d.isdigit():
                try:
                    with open(f"/proc/{d}/stat") as f:
                        ppid = int(f.read().rsplit(")", 1)[1].split()[1])
                except (OSError, IndexError, ValueError):
                    continue
                if ppid == self.proc.pid and pid_alive(int(d)):
                    out.append(int(d))
        return out

    def kill(self, group: bool = True) -> None:
        """SIGKILL the server (``group``: and its workers at once) and reap it."""
        import signal

        try:
            if group:
                os.killpg(self.proc.pid, signal.SIGKILL)
            else:
                self.proc.kill()
        except ProcessLookupError:
            pass
        self.proc.wait(30)

    def stop(self, timeout_s: float = 60.0) -> None:
        """SIGTERM (drain), then SIGKILL the group if it is not gone in ``timeout_s``."""
        import signal

        if self._proc is None:
            return
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                pass
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)  # whatever is left of the group
        except (ProcessLookupError, PermissionError):
            pass
        self.proc.wait(30)

    def __enter__(self) -> "LiveServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def _send(case, url: str, session, auth: dict, out: dict) -> None:
    """Send one generated case and count its answer in ``out`` (:func:`fuzz_api`)."""
    import requests

    try:
        resp = case.call(base_url=url, session=session, headers=auth, timeout=30)
    except (requests.exceptions.InvalidHeader, requests.exceptions.InvalidURL, ValueError, UnicodeError):
        out["unsendable"] += 1
        return
    except requests.exceptions.RequestException as e:
        out["transport_errors"].append((case.method, case.formatted_path, repr(e)[:300]))
        return
    out["requests"] += 1
    out["by_status"][resp.status_code] += 1
    if resp.status_code >= 500:
        out["server_errors"].append((case.method, case.formatted_path, resp.status_code, resp.text[:500]))


def _fuzz_runs(op, sweep_ids) -> list:
    """``(generation mode, fixed path parameters)`` of each run over ``op``: positive cases, and on
    ``{sweep_id}`` paths positive cases with each of ``sweep_ids`` (not for DELETE, which would
    take away the sweeps the other operations are fuzzed on; tests/test_removal.py has it);
    negative cases once, where a query or a body can break (a string path parameter cannot)."""
    import schemathesis

    positive, negative = schemathesis.GenerationMode.POSITIVE, schemathesis.GenerationMode.NEGATIVE
    fixed_ids = "{sweep_id}" in op.path and op.method.upper() != "DELETE"
    variants = [None] + ([{"sweep_id": i} for i in sweep_ids] if fixed_ids else [])
    runs = [(positive, fixed) for fixed in variants]
    if list(op.query) or list(op.body):
        runs.append((negative, None))
    return runs


def fuzz_api(
    url: str,
    token: str,
    *,
    examples: int = 60,
    time_budget_s: float = 120.0,
    seed: int = 0,
    sweep_ids=(),
    max_requests: int | None = None,
) -> dict:
    """Fuzz a live server from its own OpenAPI schema with schemathesis (positive and negative
    cases of every operation, with the write token; operations on ``{sweep_id}`` also with
    each of ``sweep_ids``).  Bounded: ``examples`` cases per operation, mode and id, and no
    request after ``time_budget_s`` or ``max_requests``.  Returns the counts:
    ``requests``, ``by_status``, ``server_errors`` (5xx: method, path, status, body) and
    ``transport_errors`` (no answer at all), ``unsendable`` (cases the client refused)."""
    import collections
    import time

    import requests
    import schemathesis
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hypothesis_seed
    from hypothesis.errors import HypothesisException

    auth = {"Authorization": f"Bearer {token}"}
    schema = schemathesis.openapi.from_url(f"{url}/api/v1/openapi.json", headers=auth, timeout=30)
    out: dict = {
        "requests": 0,
        "by_status": collections.Counter(),
        "server_errors": [],
        "transport_errors": [],
        "unsendable": 0,
        "operations": 0,
        "runs": 0,
        "stopped_early": False,
    }
    deadline = time.monotonic() + time_budget_s
    session = requests.Session()

    def over() -> bool:
        return time.monotonic() > deadline or (max_requests is not None and out["requests"] >= max_requests)

    for result in schema.get_all_operations():
        op = result.ok()  # type: ignore[union-attr]  # an invalid schema raises here
        out["operations"] += 1
        started = time.monotonic()
        for mode, fixed in _fuzz_runs(op, sweep_ids):
            if over():
                out["stopped_early"] = True
                return out

            @hypothesis_seed(seed)
            @settings(
                max_examples=examples,
                deadline=None,
                database=None,
                phases=[Phase.generate],
                suppress_health_check=list(HealthCheck),
            )
            @given(op.as_strategy(generation_mode=mode, path_parameters=fixed))
            def one(case) -> None:
                if not over():
                    _send(case, url, session, auth, out)

            try:
                one()
                out["runs"] += 1
            except HypothesisException as e:  # e.g. no case can be generated
                out.setdefault("not_generated", []).append((op.method.upper(), op.path, mode.value, type(e).__name__))
        out.setdefault("seconds", {})[f"{op.method.upper()} {op.path}"] = round(time.monotonic() - started, 1)
    return out
