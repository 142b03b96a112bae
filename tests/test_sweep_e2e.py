"""End to end with the real engine: a tiny local sweep on two processes, interrupted and
resumed, whose file `analyze` and `plot` accept.  Tiny plates (L = 6, H = 3) and a fixed
sound speed keep it to a few realisations of seconds each."""

import json

import numpy as np
import pytest

pytest.importorskip("fraglab.engine.run.realisation")

from fraglab.cli import analysis_cmd, sweep_cmd  # noqa: E402
from fraglab.cli.main import OneLineErrorParser  # noqa: E402
from fraglab.engine.analysis.massdist import reclassify  # noqa: E402
from fraglab.engine.io.results_io import read_sweep_h5  # noqa: E402
from fraglab.engine.run.sweep import run_local_sweep  # noqa: E402
from fraglab.engine.run.sweepgrid import SweepSpec  # noqa: E402

SPEC = SweepSpec(
    thicknesses=(3.0,), velocities=(0.2, 0.5), realisations=2, seed=7, sample={"L": 6.0}, impact={"sound_speed": 1.5}
)
ARGV = [
    "--H",
    "3",
    "--v0",
    "0.2,0.5",
    "--realisations",
    "2",
    "--seed",
    "7",
    "--L",
    "6",
    "--sound-speed",
    "1.5",
    "--jobs",
    "2",
    "--no-progress",
]


def cli(argv):
    parser = OneLineErrorParser(prog="fraglab")
    sub = parser.add_subparsers(dest="command", parser_class=OneLineErrorParser)
    sweep_cmd.register(sub)
    analysis_cmd.register(sub)
    args = parser.parse_args(argv)
    return args.func(args)


def _by_hash(points):
    return {str(p.realisations["spec_hash"][r]): p.realisation(r) for p in points for r in range(p.n_realisations)}


@pytest.fixture(scope="module")
def resumed(tmp_path_factory):
    """Interrupt the sweep (KeyboardInterrupt from the progress callback) after the first
    finished realisation, then resume it with `fraglab sweep` on the same --out."""
    out = tmp_path_factory.mktemp("e2e") / "tiny.h5"

    def stop(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_local_sweep(SPEC, out, jobs=2, progress=stop)
    first, attrs = read_sweep_h5(out)
    rc = cli(["sweep"] + ARGV + ["--out", str(out)])
    final, final_attrs = read_sweep_h5(out)
    return out, first, attrs, rc, final, final_attrs


def test_interrupted_sweep_keeps_finished_realisations(resumed):
    out, first, attrs, *_ = resumed
    n = sum(p.n_realisations for p in first)
    assert 1 <= n < SPEC.n_tasks
    assert attrs["complete"] is False or attrs["complete"] == 0
    assert attrs["n_done"] == n and attrs["n_tasks"] == 4
    assert json.loads(attrs["sweep_spec"])["seed"] == 7


def test_resume_does_not_recompute(resumed, capsys):
    """After the resume the file holds all 4 realisations; those stored before the
    interruption are byte-for-byte the same records (same wall time, same fragments),
    so they were not recomputed."""
    out, first, attrs, rc, final, final_attrs = resumed
    assert rc == 0
    before, after = _by_hash(first), _by_hash(final)
    assert len(after) == 4 and set(before) <= set(after)
    for h, res in before.items():
        assert after[h].wall_time == res.wall_time
        np.testing.assert_array_equal(after[h].fragment_mass, res.fragment_mass)
    assert final_attrs["complete"] in (True, 1) and final_attrs["n_done"] == 4
    # the seeds are the sweep's documented ones, one per (H, v0, r)
    expected = {t[3].spec_hash(): t[3].seed for t in SPEC.tasks()}
    assert {h: r.seed for h, r in after.items()} == expected
    for p in final:
        assert p.n_realisations == 2
        assert np.all(p.realisations["n_particles"] > 20)
        assert np.all(np.diff(p.realisation_offsets) >= 1)
        # the stored boxes and sample boxes reproduce the engine's classes (delta = 0.2)
        np.testing.assert_array_equal(reclassify(p, 0.2), p.fragment_class)
        # fragment sizes add up to the particle count of every realisation
        sizes = np.add.reduceat(p.fragment_size, p.realisation_offsets[:-1])
        np.testing.assert_array_equal(sizes, p.realisations["n_particles"])
    # a third run has nothing to do
    report = run_local_sweep(SPEC, out, jobs=2, progress=False)
    assert report.done == 0 and report.skipped == 4


def test_analyze_and_plot_accept_the_file(resumed, tmp_path, capsys):
    out = resumed[0]
    assert cli(["analyze", str(out)]) == 0
    table = capsys.readouterr().out
    assert "0.2" in table and "0.5" in table and "v_c" in table
    assert cli(["analyze", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [p["realisations"] for p in data["points"]] == [2, 2]
    for kind in ("massdist", "moments", "subsets", "collapse"):
        png = tmp_path / f"{kind}.png"
        assert cli(["plot", str(out), "--kind", kind, "-o", str(png)]) == 0
        assert png.stat().st_size > 5000


def _start_gated_sweep(tmp_path, out, seed):
    """Start `fraglab sweep` through tests/sweep_gate.py (only the first task runs the engine,
    the 5 others wait on a gate that stays shut) and return (process, gate dir, stderr so far)
    once the first realisation is done (bounded: the gated tasks fail after 300 s, then EOF)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    gate = tmp_path / "gate"
    gate.mkdir()
    root = str(Path(__file__).resolve().parents[1])
    env = {
        **os.environ,
        "FRAGLAB_GATE_DIR": str(gate),
        "FRAGLAB_GATE_TIMEOUT_S": "300",
        "PYTHONFAULTHANDLER": "1",
        "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep),
    }
    argv = [
        sys.executable,
        "-c",
        "from tests.sweep_gate import main; main()",
        "sweep",
        "--H",
        "3",
        "--v0",
        "0.2,0.5",
        "--realisations",
        "3",
        "--seed",
        str(seed),
        "--L",
        "6",
        "--sound-speed",
        "1.5",
        "--jobs",
        "2",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, cwd=tmp_path, env=env)
    seen = b""
    try:
        while b"1/6" not in seen:
            chunk = os.read(proc.stderr.fileno(), 4096)
            if not chunk:
                break
            seen += chunk
    except BaseException:
        proc.kill()
        raise
    return proc, gate, seen


def _wait_gone(pids, timeout=60.0):
    """The pids still running (not zombies) after waiting up to ``timeout`` s for them to end."""
    import time

    deadline = time.monotonic() + timeout
    left = list(pids)
    while left and time.monotonic() < deadline:
        left = [pid for pid in pids if _alive(pid)]
        if left:
            time.sleep(0.1)
    return left


def test_ctrl_c_checkpoints_and_exits(tmp_path):
    """`fraglab sweep` interrupted by SIGINT (Ctrl-C) after its first finished realisation
    writes what it has, exits 130 and leaves no worker processes behind.

    Deterministic (issue 9, item 12): the CLI runs through tests/sweep_gate.py, where only
    the first task runs the engine and the 5 others wait on a gate this test never opens,
    so the sweep cannot finish before the SIGINT however fast the machine is."""
    import signal
    import subprocess

    out = tmp_path / "ctrlc.h5"
    proc, gate, seen = _start_gated_sweep(tmp_path, out, seed=11)
    try:
        assert b"1/6" in seen, seen[-2000:]
        assert proc.poll() is None, "the gated sweep cannot have finished"
        proc.send_signal(signal.SIGINT)
        try:
            rest = proc.communicate(timeout=120)[1]
        except subprocess.TimeoutExpired:  # show where it hangs (faulthandler dumps every thread)
            proc.send_signal(signal.SIGABRT)
            rest = proc.communicate(timeout=30)[1]
            pytest.fail("the interrupted sweep did not exit within 120 s:\n" + rest.decode(errors="replace")[-6000:])
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
    assert proc.returncode == 130, (seen + rest)[-2000:]
    # SIGINT to the parent alone: one line, no traceback of the executor's threads
    # (InvalidStateError), no leaked semaphores
    for needle in (b"Traceback", b"InvalidStateError", b"leaked semaphore"):
        assert needle not in rest, rest.decode(errors="replace")[-3000:]
    points, attrs = read_sweep_h5(out)
    n = sum(p.n_realisations for p in points)
    assert n == 1 and attrs["n_done"] == 1 and attrs["n_tasks"] == 6
    assert attrs["complete"] is False or attrs["complete"] == 0
    # every worker that ran a task is gone (bounded wait: the parent terminated them)
    pids = [int(p.name.split("-", 1)[1]) for p in gate.glob("pid-*")]
    assert pids
    left = _wait_gone(pids, 30.0)
    assert not left, f"worker processes {left} outlived the interrupted sweep"


def test_killed_sweep_leaves_no_workers(tmp_path):
    """A local sweep whose parent is SIGKILLed (no chance to clean up) leaves no orphan: each
    worker watches its parent and ends itself once it is gone (engine.sweep._exit_with_parent).
    Deterministic: the gated tasks would otherwise wait 300 s for a gate that never opens."""
    import signal
    import time

    proc, gate, seen = _start_gated_sweep(tmp_path, tmp_path / "k.h5", seed=12)
    try:
        assert b"1/6" in seen, seen[-2000:]
        deadline = time.monotonic() + 60  # both workers have started a task (pid files)
        while len(list(gate.glob("pid-*"))) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        pids = [int(p.name.split("-", 1)[1]) for p in gate.glob("pid-*")]
        assert len(pids) >= 2
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
    left = _wait_gone(pids, 60.0)
    assert not left, f"worker processes {left} outlived their killed parent"


def _alive(pid: int) -> bool:
    """True for a running (not zombie) process."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.parametrize("moment", ["last result", "final write"])
def test_ctrl_c_at_the_end_keeps_every_result(tmp_path, monkeypatch, moment):
    """A Ctrl-C when the sweep reaches 100 % loses nothing (issue 23, item 1): SIGINT is
    sent to this process exactly when the last realisation has come back ("last result",
    from the progress callback) or while the final checkpoint writes the file ("final
    write", from the writer's hook after its first point).  Checkpoints are held off until
    the end, so only that last write can save the results: the file must hold all 4
    realisations, and the interrupt still ends the sweep (KeyboardInterrupt)."""
    import os
    import signal

    from fraglab.engine.io import results_io

    out = tmp_path / "end.h5"
    sent = []
    # Python's own Ctrl-C: other modules of the suite install handlers of their own at import
    # (dask_jobqueue's runner turns SIGINT into SystemExit)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    request_restore = lambda: signal.signal(signal.SIGINT, previous)

    def sigint():
        if not sent:
            sent.append(True)
            os.kill(os.getpid(), signal.SIGINT)

    def at_last(done, total):
        if done == total:
            sigint()

    if moment == "final write":
        monkeypatch.setattr(results_io, "_after_point_hook", lambda i: sigint())
    try:
        with pytest.raises(KeyboardInterrupt):
            run_local_sweep(
                SPEC,
                out,
                jobs=2,
                progress=at_last if moment == "last result" else False,
                checkpoint_every=10**6,
                checkpoint_seconds=1e9,
            )
    finally:
        request_restore()
    assert sent
    points, attrs = read_sweep_h5(out)
    assert sum(p.n_realisations for p in points) == 4 and attrs["n_done"] == 4
