"""CLI conventions (issue 10 section 2): --version, exit codes in --help, --log-level,
quiet end when the output pipe closes, JSON logs of the service."""

import json
import logging
import os
import subprocess
import sys

import pytest
from fraglab.cli.main import EXIT_CODES, main


def test_version_names_the_model(capsys):
    from fraglab.engine.version import FRAGLAB_VERSION, MODEL_VERSION

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert FRAGLAB_VERSION in out and MODEL_VERSION in out


@pytest.mark.parametrize("argv", [[], ["run"], ["status"], ["sweep"]])
def test_help_lists_the_exit_codes(argv, capsys):
    with pytest.raises(SystemExit):
        main([*argv, "--help"])
    out = capsys.readouterr().out
    for code in ("0 ", "1 ", "2 ", "130", "141"):
        assert f"\n  {code}" in out
    assert EXIT_CODES.splitlines()[1] in out  # kept verbatim, not re-wrapped


def test_log_level_is_taken_by_every_command(capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        main(["--log-level", "loud", "status"])
    assert e.value.code == 2
    assert main(["analyze", str(tmp_path / "none.h5"), "--log-level", "debug"]) == 2
    assert logging.getLogger("fraglab").level == logging.DEBUG
    assert main(["--log-level", "WARNING", "analyze", str(tmp_path / "none.h5")]) == 2
    assert logging.getLogger("fraglab").level == logging.WARNING


def test_output_into_a_closed_pipe_ends_quietly(tmp_path):
    """`fraglab ... | head -2` ends without a BrokenPipeError traceback (exit 141)."""
    from fraglab.engine.analysis.synthetic import synthetic_point
    from fraglab.engine.run.results_file import write_results

    f = tmp_path / "s.h5"
    write_results(f, [synthetic_point(3, v, 3, L=8) for v in (0.1, 0.2, 0.3)])
    r, w = os.pipe()
    os.close(r)  # the reader is gone before we write
    try:
        p = subprocess.run(
            [sys.executable, "-m", "fraglab.cli.main", "analyze", str(f), "--boot", "0"],
            stdout=w,
            stderr=subprocess.PIPE,
            text=True,
            timeout=300,
        )
    finally:
        os.close(w)
    assert "Traceback" not in p.stderr and "BrokenPipeError" not in p.stderr, p.stderr
    assert p.returncode == 141


def test_json_log_lines_and_child_environment(tmp_path):
    from fraglab.service import logs

    stream = open(tmp_path / "stderr.txt", "w")
    logs.setup_logging("info", stream=stream)
    path = logs.json_log_path(tmp_path)
    h = logs.add_json_log(path)
    try:
        assert logs.add_json_log(path) is h  # once per file
        log = logging.getLogger("fraglab.service.worker")
        log.info("worker %s: started", "w1")
        try:
            raise RuntimeError("boom")
        except RuntimeError:
            log.exception("task failed")
        log.debug("not shown at info")
        env = logs.child_env()
        assert env == {logs.ENV_LEVEL: "info", logs.ENV_JSON: str(path)}
    finally:
        for name in ("fraglab", *logs.EXTRA_LOGGERS):
            logging.getLogger(name).removeHandler(h)
        h.close()
        logs.setup_logging("info")
        stream.close()
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    assert [x["message"] for x in lines] == ["worker w1: started", "task failed"]
    assert lines[0]["pid"] == os.getpid() and lines[0]["logger"] == "fraglab.service.worker"
    assert lines[1]["level"] == "error" and "RuntimeError: boom" in lines[1]["exc"]
    text = (tmp_path / "stderr.txt").read_text()
    assert f"fraglab[{os.getpid()}] INFO fraglab.service.worker: worker w1: started" in text


@pytest.mark.parametrize("command", ["sweep", "submit"])
def test_unreadable_spec_file_is_a_usage_error(command, tmp_path, capsys):
    """A missing TOML spec is bad usage (exit 2) for `sweep` and `submit` alike, and `submit`
    says so before it looks for a server (none runs on this empty data dir)."""
    missing = tmp_path / "nope.toml"
    argv = [command, "--spec", str(missing)] + (["--data", str(tmp_path)] if command == "submit" else [])
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--spec" in err[0] and "nope.toml" in err[0]
