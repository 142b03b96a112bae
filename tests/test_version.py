"""The package version moves with the model (CHANGELOG.md): 0.M.P for fraglab-model-M and for
its arithmetic revisions fraglab-model-M.R, and the changelog has a section for the version
being built."""

import re
import tomllib
from pathlib import Path

from fraglab.engine.version import MODEL_VERSION

ROOT = Path(__file__).resolve().parents[1]


def test_package_version_carries_the_model_number():
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    model = int(re.fullmatch(r"fraglab-model-(\d+)(?:\.\d+)?", MODEL_VERSION).group(1))
    major, minor, _patch = (int(x) for x in version.split("."))
    assert (major, minor) == (0, model), f"pyproject version {version} for {MODEL_VERSION}: expected 0.{model}.P"
    assert re.search(rf"^## {re.escape(version)} ", (ROOT / "CHANGELOG.md").read_text(), re.M), (
        f"CHANGELOG.md has no section for {version}"
    )
