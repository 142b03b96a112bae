"""Shared test set-up: a per-session cache directory for packings and sound speeds,
so tests never read or write the user's ~/.cache/fraglab."""
import os

import pytest


def pytest_configure(config):
    if "FRAGLAB_CACHE" not in os.environ:
        import tempfile
        os.environ["FRAGLAB_CACHE"] = tempfile.mkdtemp(prefix="fraglab-test-cache-")
    os.environ.setdefault("NUMBA_NUM_THREADS", "2")


@pytest.fixture(scope="session")
def cache_dir():
    return os.environ["FRAGLAB_CACHE"]
