"""One version from one place: ``[project] version`` in pyproject.toml (outside engine/, so a
release bump leaves the engine's source digest alone).  The wheel's metadata is built from it,
``FRAGLAB_VERSION`` reads the installed metadata, and ``fraglab --version``, the service's
/health and every file fraglab writes report ``FRAGLAB_VERSION``; the newest section of
CHANGELOG.md is written by hand and checked here.  tests/test_install.py checks the same
from the installed wheel."""

import re
import tomllib
from importlib import metadata
from pathlib import Path

import h5py
import pytest
from fraglab.cli.main import main
from fraglab.engine.run.results_file import write_results
from fraglab.engine.version import FRAGLAB_VERSION

ROOT = Path(__file__).resolve().parents[1]
VERSION = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]


def test_the_installed_metadata_and_fraglab_version_are_pyprojects():
    installed = metadata.version("fraglab")
    assert installed == VERSION, (
        f"the installed fraglab is {installed}, pyproject.toml says {VERSION}: reinstall after a bump (make venv)"
    )
    assert FRAGLAB_VERSION == VERSION


def test_cli_and_written_files_report_it(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.split()[:2] == ["fraglab", VERSION]
    with h5py.File(write_results(tmp_path / "empty.h5", [])) as f:
        assert f.attrs["fraglab_version"] == VERSION


def test_the_newest_changelog_section_is_this_version():
    newest = re.search(r"^## (\S+)", (ROOT / "CHANGELOG.md").read_text(), re.M)
    assert newest and newest.group(1) == VERSION, f"CHANGELOG.md's newest section is {newest and newest.group(1)}"


def test_the_version_lives_outside_the_engine_digest():
    """engine_source_digest covers engine/*.py: no version string there, so a bump keeps the kernels' cache."""
    hits = [
        p.name for p in (ROOT / "engine").glob("*.py") if re.search(rf"['\"]{re.escape(VERSION)}['\"]", p.read_text())
    ]
    assert not hits, f"the release version is written in engine/{hits}, which the engine's source digest covers"
