"""Each concept is defined once (issue 10 section 1): the API and the CLI read the engine's
spec bounds, parsers and sanitisers instead of writing their own copies."""

import pytest
from fraglab.engine.spec import H_BOUND, L_BOUND, SEED_LIMIT, V0_BOUND, RealisationSpec, SpecError


def test_api_request_model_uses_the_spec_bounds():
    from fraglab.service.schemas import SweepIn

    props = SweepIn.model_json_schema()["properties"]
    v, h = props["velocities"]["items"], props["thicknesses"]["items"]
    assert v["exclusiveMinimum"] == V0_BOUND.lo and v["maximum"] == V0_BOUND.hi
    assert h["minimum"] == H_BOUND.lo and h["maximum"] == H_BOUND.hi
    assert props["seed"]["exclusiveMaximum"] == SEED_LIMIT


@pytest.mark.parametrize(
    "field,value,ok",
    [
        ("impact.v0", V0_BOUND.hi, True),
        ("impact.v0", V0_BOUND.lo, False),
        ("impact.v0", V0_BOUND.hi * 1.001, False),
        ("sample.L", L_BOUND.hi, True),
        ("sample.L", L_BOUND.hi + 1, False),
        ("sample.L", L_BOUND.lo - 0.5, False),
    ],
)
def test_spec_validation_follows_the_bounds(field, value, ok):
    part, name = field.split(".")
    d = {part: {name: value}}
    if part == "sample":
        d["sample"]["H"] = 2.0
    if ok:
        RealisationSpec.from_dict(d)
    else:
        with pytest.raises(SpecError, match=field.replace(".", r"\.")):
            RealisationSpec.from_dict(d)


def test_bound_text_is_the_message_range():
    assert V0_BOUND.text() == "in (0, 5] c" and L_BOUND.text() == "in [2, 200] <d>"
    assert V0_BOUND.text(unit=False) == "in (0, 5]"


# ---- one TOML / --set parser (engine.sweepgrid) for sweep, submit and soundspeed ------------------
def _sweep_args(argv):
    from fraglab.cli.main import build_parser

    return build_parser().parse_args(argv)


def test_submit_and_sweep_read_a_spec_file_alike(tmp_path):
    """The H / v0 aliases and ranges, the [sweep] table and TOML-typed --set values give
    one sweep whichever command reads the file."""
    from fraglab.cli.client_cmd import build_body
    from fraglab.cli.sweep_cmd import build_sweep_spec
    from fraglab.engine.run.sweepgrid import SweepSpec

    f = tmp_path / "s.toml"
    f.write_text(
        '[sweep]\nH = [3]\nv0 = "0.2:0.4:3"\nrealisations = 2\nout = "x.h5"\njobs = 1\n'
        "[sweep.impact]\nsound_speed = 1.5\n"
    )
    sets = ["--set", "control.n_quiet=500", "--set", "impact.face=x1", "--set", "material.tension_only=false"]
    local, out, jobs = build_sweep_spec(_sweep_args(["sweep", "--spec", str(f), *sets]))
    body = build_body(_sweep_args(["submit", str(f), *sets]))
    assert out == "x.h5" and jobs == 1 and "out" not in body and "jobs" not in body
    remote = SweepSpec.from_dict(body).validate()
    assert remote == local
    assert local.control["n_quiet"] == 500 and isinstance(body["control"]["n_quiet"], int)
    assert local.material["tension_only"] is False and local.impact["face"] == "x1"


@pytest.mark.parametrize(
    "text,value",
    [
        ("1.5", 1.5),
        ("500", 500),
        ("true", True),
        ("False", False),
        ('"x1"', "x1"),
        ("x1", "x1"),
        ("null", None),
        ("1e-3", 1e-3),
    ],
)
def test_override_values_are_toml(text, value):
    from fraglab.engine.run.sweepgrid import parse_override

    assert parse_override(f"impact.field={text}") == ("impact", "field", value)


def test_engine_parser_errors_name_no_flag(tmp_path):
    from fraglab.engine.run.sweepgrid import SweepFileError, load_sweep_toml, parse_override

    for bad in ("L=6", "x.y=1", "impact.v0"):
        with pytest.raises(SpecError) as e:
            parse_override(bad)
        assert "--" not in str(e.value)
    with pytest.raises(SweepFileError) as e:
        load_sweep_toml(tmp_path / "missing.toml")
    assert "cannot be read" in str(e.value) and "--" not in str(e.value)


def test_soundspeed_takes_set_overrides(monkeypatch, capsys):
    """`fraglab soundspeed --set` reaches the measurement (material and sample fields)."""
    import fraglab.engine.run.soundspeed as ss

    seen = {}

    def fake(material, **kw):
        seen.update(material=material, **kw)
        return {"c": 1.0, "c_std": 0.0, "c_analytical": 1.0, "samples": kw["samples"], "L": kw["L"], "H": kw["H"]}

    monkeypatch.setattr(ss, "measure_sound_speed", fake)
    from fraglab.cli.main import main

    assert (
        main(["soundspeed", "--L", "20", "--H", "10", "--set", "material.mu=0.5", "--set", "sample.dd=0.1", "--json"])
        == 0
    )
    assert seen["material"].mu == 0.5 and seen["dd"] == 0.1 and seen["L"] == 20
    assert main(["soundspeed", "--set", "impact.v0=1"]) == 2
    assert "--set" in capsys.readouterr().err
    assert main(["soundspeed", "--set", "material.bogus=1"]) == 2
    assert "material.bogus" in capsys.readouterr().err


def test_engine_sweep_errors_name_no_cli_flag(tmp_path):
    """run_local_sweep refuses a foreign output file without naming --out / --overwrite
    (the engine has no flags); `fraglab sweep` adds them (tests/test_sweep.py)."""
    from fraglab.engine.analysis.synthetic import synthetic_point
    from fraglab.engine.run.results_file import write_results
    from fraglab.engine.run.sweep import OutputFileError, run_local_sweep
    from fraglab.engine.run.sweepgrid import SweepSpec

    out = tmp_path / "other.h5"
    write_results(out, [synthetic_point(3, 0.2, 2, L=8)])
    sweep = SweepSpec((3.0,), (0.2,), 1, sample={"L": 6}, impact={"sound_speed": 1.5})
    with pytest.raises(OutputFileError) as e:
        run_local_sweep(sweep, out, jobs=1, progress=False)
    assert "not part of this sweep" in str(e.value) and "--" not in str(e.value)
    assert e.value.path == str(out)


# ---- one JSON sanitiser ------------------------------------------------------------------------
def test_one_json_sanitiser_everywhere():
    """The analysis summary, the service's summary and the progress reports share
    engine.jsonutil.jsonable: numpy to Python, NaN/inf to null."""
    import json

    import fraglab.engine.analysis as analysis
    import numpy as np
    from fraglab.engine.jsonutil import jsonable
    from fraglab.service import executor, export

    assert analysis.jsonable is jsonable and export.jsonable is jsonable
    obj = {
        "a": np.float64("nan"),
        1: (np.int64(3), np.bool_(True)),
        "arr": np.array([1.0, np.inf]),
        "s": np.str_("x"),
        "n": None,
    }
    out = jsonable(obj)
    assert out == {"a": None, "1": [3, True], "arr": [1.0, None], "s": "x", "n": None}
    json.dumps(out, allow_nan=False)
    progress = executor._jsonable({"step": np.int64(5), "e_el": float("nan"), "phase": object.__new__(object)})
    assert progress["step"] == 5 and progress["e_el"] is None and isinstance(progress["phase"], str)
    json.dumps(progress, allow_nan=False)
    assert executor._jsonable([1, 2]) is None


# ---- settings: one table for environment, flags and the worker's argv ------------------------
def test_settings_flags_environment_and_worker_argv_agree(monkeypatch):
    import argparse

    from fraglab.service.config import SERVE_SETTINGS, SERVICE_SETTINGS, WORKER_SETTINGS, Settings
    from fraglab.service.worker import build_parser

    monkeypatch.setenv("FRAGLAB_LEASE_S", "12.5")
    monkeypatch.setenv("FRAGLAB_DATA", "/tmp/fraglab-x")
    s = Settings.from_env(max_attempts=5)
    assert s.lease_s == 12.5 and str(s.data_dir) == "/tmp/fraglab-x" and s.max_attempts == 5
    # what a supervisor hands its worker child is read back as the same settings
    child = Settings.from_args(build_parser().parse_args(s.worker_args()), WORKER_SETTINGS)
    for name in WORKER_SETTINGS:
        assert getattr(child, name) == getattr(s, name), name
    p = argparse.ArgumentParser()
    Settings.add_arguments(p, SERVICE_SETTINGS + SERVE_SETTINGS)
    a = p.parse_args(["--lease", "9", "--read-auth", "all", "--max-queued-tasks", "7"])
    t = Settings.from_args(a, SERVICE_SETTINGS + SERVE_SETTINGS)
    assert (t.lease_s, t.read_auth, t.max_queued_tasks, t.grace_s) == (9.0, "all", 7, 30.0)
    assert "$FRAGLAB_LEASE_S" in p.format_help()


# ---- task states: one enum, one fenced transition, one back-off, SQL-side state filter ------
def test_task_state_enum_is_the_check_constraint(tmp_path):
    import sqlite3

    from fraglab.service import db
    from fraglab.service.queue import Queue

    q = Queue(tmp_path)
    sql = q.conn.execute("SELECT sql FROM sqlite_master WHERE name = 'tasks'").fetchone()[0]
    assert f"CHECK (status IN {db.sql_list(db.TASK_STATES)})" in sql
    assert [s.value for s in db.TaskState] == ["queued", "running", "succeeded", "failed", "cancelled"]
    with pytest.raises(sqlite3.IntegrityError):
        q.conn.execute(
            "INSERT INTO sweeps (id, sweep_key, spec_json, model_version, n_tasks, created_at)"
            " VALUES ('s', 'k', '{}', 'm', 1, 0)"
        )
        q.conn.execute(
            "INSERT INTO tasks (sweep_id, h, v0, realisation, seed, spec_hash, status, created_at)"
            " VALUES ('s', 3, 0.2, 0, 0, 'x', 'lost', 0)"
        )
    q.close()


def test_one_backoff_formula_in_python_and_sql(tmp_path):
    from fraglab.service import db
    from fraglab.service.queue import Queue

    q = Queue(tmp_path)
    for attempts in range(0, 9):
        for base in (0.0, 0.5, 2.0, 30.0):
            sql = q.conn.execute("SELECT retry_delay(?, ?)", (attempts, base)).fetchone()[0]
            assert sql == db.retry_delay(attempts, base) == q.backoff(attempts, base)
    assert db.retry_delay(3, 2.0) == 8.0 and db.retry_delay(20, 2.0) == db.RETRY_CAP_S
    q.close()


def test_every_end_of_a_run_is_fenced(tmp_path):
    """complete, fail, mark_cancelled and release leave a task alone once its lease has
    passed to another worker (they all go through TaskQueue._end_run)."""
    from fraglab.service.queue import Queue

    from tests.service_helpers import FakeClock, synthetic_result, tiny_sweep

    clock = FakeClock()
    q = Queue(tmp_path, clock=clock)
    sweep = tiny_sweep()
    q.submit_sweep(sweep)
    calls = {
        "complete": lambda t: q.complete(t, synthetic_result(t.spec_hash, t.seed)),
        "fail": lambda t: q.fail(t, "boom", backoff_s=0.0) is not None,
        "mark_cancelled": q.mark_cancelled,
        "release": q.release,
    }
    for name, call in calls.items():
        stale = q.claim("w-old", lease_s=0.0)
        assert stale is not None
        clock.advance(0.01)
        q.reap(backoff_s=0.0)  # the lease expired: queued again
        fresh = q.claim("w-new", lease_s=60.0)
        assert fresh is not None and fresh.id == stale.id
        assert call(stale) is False, name  # the old owner changes nothing
        row = q.conn.execute("SELECT status, lease_owner FROM tasks WHERE id = ?", (fresh.id,)).fetchone()
        assert (row["status"], row["lease_owner"]) == ("running", "w-new"), name
        assert q.complete(fresh, synthetic_result(fresh.spec_hash, fresh.seed)) is True
    q.close()


def test_list_sweeps_filters_by_state_before_paging(tmp_path):
    """GET /sweeps?state=... pages over the sweeps in that state (it used to filter one page
    after LIMIT and return short pages)."""
    from fraglab.service.queue import SWEEP_STATE_SQL, Queue, SweepState

    from tests.service_helpers import tiny_sweep

    q = Queue(tmp_path)
    ids = []
    for seed in range(6):
        view, _ = q.submit_sweep(tiny_sweep(seed=seed))
        ids.append(view.id)
    for sid in ids[::2]:
        q.cancel_sweep(sid)
    page = q.list_sweeps(limit=2, state="cancelled")
    assert len(page) == 2 and all(v.state == "cancelled" for v in page)
    assert len(q.list_sweeps(limit=2, offset=2, state="cancelled")) == 1
    assert len(q.list_sweeps(limit=10, state="queued")) == 3
    assert set(SWEEP_STATE_SQL) == set(SweepState)
    with pytest.raises(ValueError):
        q.list_sweeps(state="lost")
    q.close()


def test_the_service_sql_lives_in_its_data_layer():
    """Issue 21: every query of the service's tables is in service/data/ (and the schema in
    service/db.py); the API, the web pages, auth and the rest ask the data layer.  The
    health and backup modules run SQLite's own checks (PRAGMA, a rolled-back write probe,
    the online backup) on their own connections, on no table of the service."""
    import re
    from pathlib import Path

    service = Path(__file__).resolve().parents[1] / "service"
    allowed = {service / "db.py", service / "health.py", service / "backup.py"}
    offenders = [
        str(p.relative_to(service))
        for p in sorted(service.rglob("*.py"))
        if p not in allowed
        and service / "data" not in p.parents
        and re.search(r"\.execute(many)?\(|\bqueue\.conn\b|\.conn\.", p.read_text())
    ]
    assert offenders == []


def test_a_listing_gives_each_sweep_the_pace_of_its_detail(tmp_path):
    """The sweeps page lists one page in two queries (with each sweep's rate and ETA), where
    it used to read one sweep detail per row: both give the same pace.  Planted: one task of
    four completed 10 s after the sweep started, read 20 s after the start: rate 1/20 per s
    (the window is the 20 s since the start), ETA 3 / (1/20) = 60 s."""
    from fraglab.service.queue import Queue

    from tests.service_helpers import FakeClock, synthetic_result, tiny_sweep

    clock = FakeClock()
    q = Queue(tmp_path, clock=clock)
    busy, _ = q.submit_sweep(tiny_sweep(n_v0=2, realisations=2, seed=1))
    idle, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=1, seed=2))
    t = q.claim("w", 300)
    assert t.sweep_id == busy.id
    clock.advance(10)
    assert q.complete(t, synthetic_result(t.spec_hash))
    clock.advance(10)
    listed = {v.id: v for v in q.list_sweeps(pace=True)}
    for sid in (busy.id, idle.id):
        detail = q.get_sweep(sid)
        assert (listed[sid].rate_per_s, listed[sid].eta_s) == (detail.rate_per_s, detail.eta_s)
    assert listed[busy.id].rate_per_s == pytest.approx(1 / 20) and listed[busy.id].eta_s == pytest.approx(60)
    assert listed[idle.id].rate_per_s is None and listed[idle.id].eta_s is None  # not started
    assert "rate_per_s" not in q.list_sweeps()[0].to_json()  # the API's listing: no pace
    assert q.count_sweeps(search="zzz") == 0 and q.count_sweeps() == 2
    q.close()


def test_task_counts_have_one_field_per_task_state():
    """The typed counts of a sweep (service/data/views.py) follow the TaskState enum, in its order
    (the order of the API's ``counts``)."""
    import dataclasses

    from fraglab.service.data.views import TaskCounts
    from fraglab.service.db import TaskState

    assert tuple(f.name for f in dataclasses.fields(TaskCounts)) == tuple(TaskState)


@pytest.mark.parametrize(
    "counts, state",
    [
        ({}, "queued"),
        ({"queued": 2}, "queued"),
        ({"queued": 1, "succeeded": 1}, "running"),
        ({"running": 1, "queued": 1}, "running"),
        ({"succeeded": 2}, "done"),
        ({"succeeded": 1, "failed": 1}, "failed"),
        ({"failed": 1, "running": 1}, "failed"),
        ({"cancelled": 1, "succeeded": 1}, "cancelled"),
        ({"cancelled": 1, "queued": 1}, "queued"),
    ],
)
def test_a_grid_cells_state_from_its_task_counts(counts, state):
    """The grid's rule (service/data/states.py): failed first, then running (or partly done with
    more to come), done when all succeeded, cancelled when nothing is left queued."""
    from fraglab.service.data.states import cell_state

    assert cell_state(counts) == state
