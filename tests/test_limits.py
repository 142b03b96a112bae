"""Service-side limits per task (issue 9 item 6): particles, worst-case steps and n_quiet
on submission (422 naming the field and the range), and the worker's wall-clock limit
(the task fails, naming the limit, and is not retried).  All configurable."""

from __future__ import annotations

import argparse
import threading
import time

import pytest
from fastapi.testclient import TestClient
from fraglab.engine.spec import ControlSpec
from fraglab.service.app import create_app
from fraglab.service.auth import read_token
from fraglab.service.config import SERVE_SETTINGS, SERVICE_SETTINGS, WORKER_SETTINGS, Settings
from fraglab.service.executor import ThreadExecutor
from fraglab.service.limits import particles, worst_case_steps
from fraglab.service.queue import Queue
from fraglab.service.worker import Worker

from tests.service_helpers import tiny_sweep

API = "/api/v1"
LOCAL = ("127.0.0.1", 40000)
BODY = {"thicknesses": [3], "velocities": [0.2], "realisations": 1, "seed": 1, "sample": {"L": 6}}


def client_for(tmp_path, **kw):
    c = TestClient(create_app(Settings(data_dir=tmp_path, **kw)), client=LOCAL)
    return c, {"Authorization": f"Bearer {read_token(tmp_path)}"}


def n_sweeps(c) -> int:
    return len(c.get(f"{API}/sweeps").json()["sweeps"])


# (body changes, field in the 422, text of the allowed range)
REFUSED = [
    # the issue's plate of some 10^7 spheres, L = H = 200
    ({"sample": {"L": 200}, "thicknesses": [200]}, "thicknesses", "each H must be <= 4.223 for this L"),
    ({"sample": {"L": 100}, "thicknesses": [3, 20]}, "thicknesses", "H = 20 with sample.L = 100 gives about 236823"),
    ({"sample": {"L": 200}, "thicknesses": [2]}, None, None),  # 94 729 particles: fine
    ({"control": {"n_quiet": 200_000}}, "control.n_quiet", "an integer in [1, 100000]"),
    ({"control": {"n_quiet": 100_000}}, None, None),
    (
        {"control": {"dt": 1e-4, "t_max_crossings": 1000}, "sample": {"L": 200}, "thicknesses": [2]},
        "control.t_max_crossings",
        "must be <= 6.65 for control.dt = 0.0001 and sample.L = 200",
    ),
    ({"control": {"dt": 1e-3, "t_relax_max": 1e4}}, "control.t_relax_max", "must be <= 9937 t0 for control.dt = 0.001"),
    (
        {"control": {"dt": 1e-4, "t_max_crossings": 1000, "max_steps": 20_000_000}},
        "control.max_steps",
        "an integer in [1, 10000000]",
    ),
    ({"control": {"dt": 1e-4, "t_max_crossings": 1000, "max_steps": 10_000_000}}, None, None),  # capped
    ({"control": {"dt": 1e-4, "t_max_crossings": 1000}, "impact": {"sound_speed": 200.0}}, None, None),  # c given
]


@pytest.mark.parametrize("change,field,text", REFUSED, ids=[f"{i}-{r[1]}" for i, r in enumerate(REFUSED)])
def test_size_limits_are_422_naming_the_field_and_range(tmp_path, change, field, text):
    c, auth = client_for(tmp_path)
    r = c.post(f"{API}/sweeps", json={**BODY, **change}, headers=auth)
    if field is None:
        assert r.status_code == 201, r.text
        return
    assert r.status_code == 422, r.text
    out = r.json()
    assert out["detail"][0]["loc"] == ["body", *field.split(".")] and out["message"].startswith(field), out
    assert text in out["message"], out["message"]
    assert "FRAGLAB_MAX_" in out["message"]  # names the setting that sets the range
    assert n_sweeps(c) == 0


def test_the_issue_examples_are_refused(tmp_path):
    """Issue 9 item 6: each was accepted and ran (or would have run) unbounded."""
    c, auth = client_for(tmp_path)
    for control, field in (
        ({"n_quiet": 10**9, "t_max_crossings": 10**9}, "control.n_quiet"),
        ({"dt": 1e-300}, "control.dt"),
        ({"max_steps": 10**30}, "control.max_steps"),
        ({"n_quiet": 2**70}, "control.n_quiet"),
    ):
        r = c.post(f"{API}/sweeps", json={**BODY, "control": control}, headers=auth)
        assert r.status_code == 422 and r.json()["message"].startswith(field), r.text
    assert n_sweeps(c) == 0


def test_limits_are_configurable(tmp_path):
    c, auth = client_for(tmp_path / "p", max_particles=500)
    assert c.post(f"{API}/sweeps", json=BODY, headers=auth).status_code == 201  # L = 6, H = 3: 128 particles
    r = c.post(f"{API}/sweeps", json={**BODY, "thicknesses": [12], "sample": {"L": 12}}, headers=auth)
    assert r.status_code == 422 and "max_particles = 500" in r.json()["message"]
    r = c.post(f"{API}/sweeps", json={**BODY, "sample": {"L": 40}, "thicknesses": [2]}, headers=auth)
    assert r.status_code == 422 and r.json()["message"].startswith(
        "sample.L = 40 is out of range: must be <= 14.53 for H = 2"
    )

    c, auth = client_for(tmp_path / "q", max_n_quiet=50)
    r = c.post(f"{API}/sweeps", json=BODY, headers=auth)  # the default n_quiet, 1000
    assert r.status_code == 422 and "[1, 50]" in r.json()["message"]
    assert c.post(f"{API}/sweeps", json={**BODY, "control": {"n_quiet": 50}}, headers=auth).status_code == 201

    c, auth = client_for(tmp_path / "s", max_task_steps=1000)
    r = c.post(f"{API}/sweeps", json=BODY, headers=auth)  # L = 6, c = 1.9: 63 + 15 000 steps
    assert r.status_code == 422 and "max_task_steps = 1000" in r.json()["message"], r.text
    r = c.post(f"{API}/sweeps", json={**BODY, "control": {"max_steps": 1000}}, headers=auth)
    assert r.status_code == 201, r.text


def test_limit_settings_have_flags_and_env(monkeypatch):
    monkeypatch.setenv("FRAGLAB_MAX_PARTICLES", "1234")
    monkeypatch.setenv("FRAGLAB_MAX_TASK_WALL_S", "5.5")
    s = Settings.from_env()
    assert s.max_particles == 1234 and s.max_task_wall_s == 5.5
    p = argparse.ArgumentParser()
    Settings.add_arguments(p, SERVICE_SETTINGS + SERVE_SETTINGS)
    args = p.parse_args(
        ["--max-particles", "7", "--max-task-steps", "8", "--max-n-quiet", "9", "--max-task-wall", "10"]
    )
    s = Settings.from_args(args, SERVICE_SETTINGS + SERVE_SETTINGS)
    assert (s.max_particles, s.max_task_steps, s.max_n_quiet, s.max_task_wall_s) == (7, 8, 9, 10.0)
    # the wall-clock limit reaches the worker processes of serve and worker
    assert "max_task_wall_s" in WORKER_SETTINGS
    argv = Settings(max_task_wall_s=10.0).worker_args()
    assert argv[argv.index("--max-task-wall") + 1] == "10.0"
    for bad in ({"max_task_wall_s": -1}, {"max_particles": 0}):
        with pytest.raises(ValueError):
            Settings(**bad)


def test_estimates():
    assert round(particles(30, 3)) == 3197
    total, dyn, rel = worst_case_steps(ControlSpec(), 30, 1.9)  # ceil(20 * 30 / 1.9 / 0.02) = 15790
    assert dyn == 15790 and rel == 15000 and total == dyn + rel
    assert worst_case_steps(ControlSpec(max_steps=100), 30, 1.9)[0] == 100


def _endless(started: threading.Event, cooperative: bool):
    """A stand-in for the engine that never ends on its own: only the limit stops it."""

    def fn(spec, progress=None):
        started.set()
        for step in range(30_000):  # bounded: 300 s at most
            if cooperative:
                progress({"step": step})
            time.sleep(0.01)
        raise AssertionError("the wall-clock limit never stopped the run")

    return fn


@pytest.mark.parametrize("cooperative", [True, False], ids=["stops-when-asked", "ignores-the-cancel"])
def test_a_task_past_the_wall_clock_limit_fails_and_is_not_retried(tmp_path, monkeypatch, cooperative):
    import fraglab.service.worker as worker_mod

    monkeypatch.setattr(worker_mod, "STOP_WAIT_S", 0.3)
    q = Queue(tmp_path)
    view, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=1), max_attempts=3)
    started = threading.Event()
    settings = Settings(data_dir=tmp_path, lease_s=5, heartbeat_s=0.2, poll_s=0.05, max_task_wall_s=0.5)
    w = Worker(settings, executor=ThreadExecutor(_endless(started, cooperative)), queue=Queue(tmp_path))
    th = threading.Thread(target=w.run, kwargs={"idle_exit_s": 0.5}, daemon=True)
    th.start()
    assert started.wait(30)
    th.join(60)  # the worker ends the task, then idles out (or exits)
    assert not th.is_alive()
    row = q.task_rows(view.id)[0]
    assert row["status"] == "failed" and row["attempts"] == 1, row  # one attempt of 3: not retried
    assert "max_task_wall_s = 0.5 s" in row["error"] and "not retried" in row["error"], row["error"]
    assert q.get_sweep(view.id).state == "failed"
    assert w.n_run == 1
