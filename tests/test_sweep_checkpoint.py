"""When a running sweep rewrites its file (fraglab.engine.run.sweep._Progress): after
``checkpoint_every`` realisations or ``checkpoint_seconds``, and never sooner than
CHECKPOINT_COST_FACTOR times the last checkpoint's own duration. The clock is a stub."""

import types

import pytest
from fraglab.engine.run import sweep
from fraglab.engine.run.sweepgrid import SweepSpec


@pytest.fixture
def clock(monkeypatch):
    now = types.SimpleNamespace(t=1000.0)
    monkeypatch.setattr(sweep, "time", types.SimpleNamespace(time=lambda: now.t))
    return now


def _progress(tmp_path, every=20, seconds=30.0):
    spec = SweepSpec.from_dict({"thicknesses": [3.0], "velocities": [0.2], "realisations": 1, "sample": {"L": 8}})
    return sweep._Progress(spec, str(tmp_path / "s.h5"), [], {}, False, None, every, seconds)


def test_due_after_the_count_or_the_interval(tmp_path, clock):
    prog = _progress(tmp_path, every=3, seconds=30.0)
    assert not prog.checkpoint_due()
    prog.since_ckpt = 3
    assert prog.checkpoint_due()
    prog.since_ckpt = 1
    clock.t += 29.0
    assert not prog.checkpoint_due()
    clock.t += 1.0
    assert prog.checkpoint_due()


def test_a_slow_checkpoint_defers_the_next(tmp_path, clock, monkeypatch):
    """The last checkpoint took 12 s: the next waits 10 x 12 = 120 s, whatever the count or
    the 30 s interval say, so writing the file stays under a tenth of the parent's time."""
    prog = _progress(tmp_path, every=1, seconds=30.0)
    real_write = sweep.write_results

    def slow_write(*a, **kw):
        clock.t += 12.0
        return real_write(*a, **kw)

    monkeypatch.setattr(sweep, "write_results", slow_write)
    prog.checkpoint()
    assert prog.last_cost == pytest.approx(12.0)
    prog.since_ckpt = 5
    clock.t += 119.0
    assert not prog.checkpoint_due()
    clock.t += 1.0
    assert prog.checkpoint_due()
    assert sweep.CHECKPOINT_COST_FACTOR == 10.0
