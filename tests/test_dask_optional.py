"""The plain install works without Dask: nothing imports ``distributed`` until the Dask
executor (or a sweep on a scheduler) is asked for, and then a missing Dask is one line."""

import subprocess
import sys

import pytest

NO_DASK = "import sys; sys.modules['distributed'] = None; "  # as if it were not installed


def python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL
    )


def test_the_service_and_the_sweep_runner_do_not_import_dask():
    p = python(
        "import sys; import fraglab.service.worker, fraglab.service.server, fraglab.service.app, "
        "fraglab.engine.run.sweep, fraglab.cli.main; print('distributed' in sys.modules)"
    )
    assert p.returncode == 0 and p.stdout.strip() == "False", p.stderr


@pytest.mark.parametrize(
    "argv",
    [
        ["serve", "--executor", "dask", "--dask-local", "1"],
        ["worker", "--executor", "dask", "--scheduler", "tcp://127.0.0.1:1"],
        [
            "sweep",
            "--H",
            "3",
            "--v0",
            "0.2",
            "--realisations",
            "1",
            "--L",
            "6",
            "--sound-speed",
            "1.5",
            "--no-progress",
            "--scheduler",
            "tcp://127.0.0.1:1",
        ],
    ],
)
def test_dask_asked_for_without_dask_is_one_line(argv, tmp_path):
    argv = [*argv, "--data" if argv[0] != "sweep" else "--out", str(tmp_path / ("d" if argv[0] != "sweep" else "s.h5"))]
    p = python(NO_DASK + f"from fraglab.cli.main import main; sys.exit(main({argv!r}))")
    assert p.returncode == 1, p.stderr
    assert "pip install 'fraglab[dask]'" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


@pytest.mark.parametrize(
    "flags,message",
    [
        (["--executor", "dask"], "needs either a scheduler address"),
        (["--dask-local", "2"], "need --executor dask"),
        (["--executor", "dask", "--dask-local", "2", "--scheduler", "tcp://127.0.0.1:1"], "not both"),
    ],
)
def test_executor_flags_are_checked(flags, message, tmp_path):
    p = python(
        f"import sys; from fraglab.cli.main import main; sys.exit(main({['serve', *flags, '--data', str(tmp_path)]!r}))"
    )
    assert p.returncode == 1 and message in p.stderr, p.stderr
