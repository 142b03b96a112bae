"""Shared test set-up: a per-session cache directory for packings and sound speeds,
so tests never read or write the user's ~/.cache/fraglab; and the ``slow`` marker on the
suites that start servers, browsers, clusters or kill processes, so that
``pytest -m "not slow"`` gives a quick loop (CI runs everything)."""

import os

import pytest

#: the fault, fuzz, Dask, OpenAPI, browser, end-to-end and install suites
SLOW_MODULES = frozenset(
    {
        "test_install",
        "test_faults",
        "test_fuzz",
        "test_dask_executor",
        "test_service_e2e",
        "test_sweep_e2e",
        "test_web_browser",
        "test_openapi",
        "test_golden",
    }
)


def pytest_configure(config):
    if "FRAGLAB_CACHE" not in os.environ:
        import tempfile

        os.environ["FRAGLAB_CACHE"] = tempfile.mkdtemp(prefix="fraglab-test-cache-")
    os.environ.setdefault("NUMBA_NUM_THREADS", "2")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.module.__name__.rsplit(".", 1)[-1] in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def cache_dir():
    return os.environ["FRAGLAB_CACHE"]
