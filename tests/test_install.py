"""The install a user makes: the sdist and the wheel built from this checkout's sources (``python
-m build``: the wheel is built from the sdist; the sources are those the Dockerfile's first stage
copies, so the image and this test install one wheel), the wheel installed into a fresh virtual
environment outside the checkout, and from a directory outside it ``fraglab --help``,
``--version``, a tiny ``fraglab run``, ``fraglab serve`` running one submitted task to the end,
and ``fraglab picture`` of its result.  Fails when a package, a module or a data file is missing
from the wheel, when the product ships test code, or when anything comes from the checkout.

How the fresh venv gets fraglab's dependencies (the choice): ``python -m venv`` with this
interpreter (no ``--system-site-packages``), the wheel installed with ``pip install --no-deps
--no-index``, then a ``.pth`` file that appends this test venv's site-packages (the dependencies
``make test`` installed) to its path.  Downloading the dependencies (numpy, scipy, numba,
matplotlib, h5py, ...) would take minutes of a 2-core CI machine's time and the network; the
``.pth`` file takes nothing and works offline.  It cannot let the checkout in: a directory named
in a ``.pth`` adds only its modules, so the editable install's own ``.pth`` there (its import
hook into the checkout) never runs, and the tests assert that every fraglab module and the
metadata come from the new venv.  That the wheel's declared requirements, the Dask extra's
included, resolve is pip's own check (``pip install --dry-run --no-index 'fraglab[dask] @
WHEEL'``).  The build runs without isolation (the setuptools of the [test] extra) for the same
reason: an isolated build downloads setuptools.
"""

from __future__ import annotations

import ast
import email.parser
import json
import logging
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from importlib import metadata
from pathlib import Path

import h5py
import httpx
import pytest

from tests.service_helpers import LiveServer

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
VERSION = PROJECT["project"]["version"]
PACKAGE_DIRS = PROJECT["tool"]["setuptools"]["package-dir"]  # import name -> folder

#: every fraglab module, imported in the fresh venv: {name: __file__}, the metadata's location
IMPORT_ALL = """
import importlib, json, pkgutil
from importlib import metadata
names = {PACKAGES!r}
files = {{}}
for name in names:
    pkg = importlib.import_module(name)
    files[name] = pkg.__file__
    for m in pkgutil.walk_packages(pkg.__path__, name + "."):
        files[m.name] = importlib.import_module(m.name).__file__
dist = metadata.distribution("fraglab")
print(json.dumps({{"files": files, "dist": str(dist.locate_file("")), "version": dist.version}}))
"""


def run(argv, cwd=None, timeout: float = 600, log_path: Path | None = None) -> subprocess.CompletedProcess:
    """Run ``argv``; fail the test with its output (and the tail of ``log_path``) unless it succeeds."""
    argv = [str(a) for a in argv]
    p = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    if p.returncode != 0:
        extra = f"\n--- {log_path}:\n{log_path.read_text()[-4000:]}" if log_path and log_path.exists() else ""
        pytest.fail(f"{' '.join(argv)} -> {p.returncode}\n{p.stdout[-4000:]}\n{p.stderr[-4000:]}{extra}")
    return p


def source_files() -> set[str]:
    """Every file of the package folders by its path in the wheel: what the wheel must hold."""
    out = set()
    for name, folder in PACKAGE_DIRS.items():
        base = ROOT / folder
        for path in base.rglob("*"):
            rel = path.relative_to(base).parts
            if path.is_file() and "__pycache__" not in rel and not any(p.startswith(".") for p in rel):
                out.add("/".join([*name.split("."), *rel]))
    return out


def module_names() -> set[str]:
    """The import names of the modules in the package folders."""
    out = set()
    for path in source_files():
        if path.endswith(".py"):
            parts = path[: -len(".py")].split("/")
            out.add(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return out


def requirement_name(req: str) -> str:
    return re.sub(r"[-_.]+", "-", re.match(r"[A-Za-z0-9._-]+", req).group()).lower()


def tool_modules() -> set[str]:
    """The top-level modules that the distributions of the [test] extra provide."""
    tools = {requirement_name(r) for r in PROJECT["project"]["optional-dependencies"]["test"]}
    return {m for m, dists in metadata.packages_distributions().items() if tools & {requirement_name(d) for d in dists}}


def absolute_imports(src: str) -> set[str]:
    """The top-level modules that Python source ``src`` imports (relative imports left out)."""
    out = set()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def build_inputs() -> list[str]:
    """The files and folders that docker/Dockerfile's first stage copies to build the wheel."""
    first_stage = (ROOT / "docker" / "Dockerfile").read_text().split("\nFROM ")[1]
    return [src for line in re.findall(r"(?m)^COPY (?!--)(.+)$", first_stage) for src in line.split()[:-1]]


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> Path:
    """The sdist and the wheel, built from a copy of what the Dockerfile builds them from: as from a
    fresh clone, with no fraglab.egg-info of an earlier build whose file list would fill in a
    file that the rules miss."""
    src, out = tmp_path_factory.mktemp("src"), tmp_path_factory.mktemp("dist")
    for name in build_inputs():
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(ROOT / name, src / name)
    run([sys.executable, "-m", "build", "--no-isolation", "--outdir", out, src])
    return out


@pytest.fixture(scope="module")
def wheel(dist) -> Path:
    (whl,) = dist.glob("fraglab-*.whl")
    assert len(list(dist.glob("fraglab-*.tar.gz"))) == 1, "no sdist"
    return whl


@pytest.fixture(scope="module")
def outside(tmp_path_factory):
    """A user's working directory outside the checkout, with an environment that names nothing
    of the checkout or of this session's caches (a fresh FRAGLAB_CACHE: the kernels compile)."""
    work = tmp_path_factory.mktemp("user")
    assert not work.resolve().is_relative_to(ROOT), f"{work} is inside the checkout"
    with pytest.MonkeyPatch.context() as mp:
        for k in [k for k in os.environ if k.startswith("FRAGLAB_")]:
            mp.delenv(k)
        for k in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "VIRTUAL_ENV", "NUMBA_CACHE_DIR"):
            mp.delenv(k, raising=False)
        mp.setenv("FRAGLAB_CACHE", str(work / "cache"))
        yield work


@pytest.fixture(scope="module")
def venv(tmp_path_factory, wheel, outside) -> Path:
    root = tmp_path_factory.mktemp("fresh") / "venv"
    run([sys.executable, "-m", "venv", root])
    py = root / "bin" / "python"
    run([py, "-m", "pip", "install", "--no-deps", "--no-index", "--disable-pip-version-check", "-q", wheel])
    site = Path(run([py, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"]).stdout.strip())
    deps = sorted({sysconfig.get_path("purelib"), sysconfig.get_path("platlib")})
    (site / "fraglab-test-dependencies.pth").write_text("\n".join(deps) + "\n")
    log.info("installed %s into %s; dependencies from %s", wheel.name, root, deps)
    return root


def test_the_wheel_holds_every_package_and_data_file_and_no_test_code(wheel):
    with zipfile.ZipFile(wheel) as z:
        held = {n for n in z.namelist() if not n.startswith(f"fraglab-{VERSION}.dist-info/")}
        meta = email.parser.Parser().parsestr(z.read(f"fraglab-{VERSION}.dist-info/METADATA").decode())
        sources = {n: z.read(n).decode() for n in held if n.endswith(".py")}
    want = source_files()
    assert not want - held, f"missing from the wheel: {sorted(want - held)}"
    assert not held - want, f"in the wheel but not in the package folders: {sorted(held - want)}"
    assert meta["Version"] == VERSION
    assert set(meta.get_all("Provides-Extra")) == set(PROJECT["project"]["optional-dependencies"])
    tools = set().union(*map(absolute_imports, sources.values())) & tool_modules()
    assert not tools, f"the product imports test tools: {sorted(tools)}"


def test_every_module_comes_from_the_installed_wheel(venv, outside):
    script = IMPORT_ALL.format(PACKAGES=sorted(PACKAGE_DIRS))
    got = json.loads(run([venv / "bin" / "python", "-c", script], cwd=outside).stdout)
    assert set(got["files"]) == module_names()
    elsewhere = {m: f for m, f in got["files"].items() if not Path(f).is_relative_to(venv)}
    assert not elsewhere, f"imported from outside the fresh venv: {elsewhere}"
    assert Path(got["dist"]).is_relative_to(venv) and got["version"] == VERSION


def test_the_dask_extra_resolves_from_the_wheel(venv, wheel):
    p = run(
        [venv / "bin" / "python", "-m", "pip", "install", "--dry-run", "--no-index", "--disable-pip-version-check"]
        + [f"fraglab[dask] @ {wheel.as_uri()}"]
    )
    resolved = {
        requirement_name(r) for r in re.findall(r"(?im)^Requirement already satisfied: ([A-Za-z0-9._-]+)", p.stdout)
    }
    for req in PROJECT["project"]["optional-dependencies"]["dask"]:
        assert requirement_name(req) in resolved, f"{req} not resolved:\n{p.stdout}"


def test_the_cli_runs_a_realisation_outside_the_checkout(venv, outside):
    fraglab = venv / "bin" / "fraglab"
    assert "picture" in run([fraglab, "--help"], cwd=outside).stdout
    assert run([fraglab, "--version"], cwd=outside).stdout.split()[:2] == ["fraglab", VERSION]
    argv = [
        fraglab,
        "run",
        "--L",
        "6",
        "--H",
        "3",
        "--sound-speed",
        "1.5",
        "--no-progress",
        "--json",
        "--out",
        "run.h5",
    ]
    summary = json.loads(run(argv, cwd=outside, timeout=900).stdout)
    assert summary["relaxed"] and summary["fragments"] >= 1 and summary["sound_speed"] == 1.5
    with h5py.File(outside / "run.h5") as f:
        assert f.attrs["fraglab_version"] == VERSION and f.attrs["n_realisations"] == 1


@pytest.mark.timeout(1800)
def test_the_service_runs_a_task_and_the_cli_draws_its_result(venv, outside):
    fraglab = venv / "bin" / "fraglab"
    data, serve_log = outside / "data", outside / "serve.log"
    with LiveServer(data, workers=1, entry=[str(fraglab)], cwd=outside, log_path=serve_log) as srv:
        assert httpx.get(srv.url + "/api/v1/health", timeout=10).json()["version"] == VERSION
        submit = [fraglab, "submit", "--H", "3", "--v0", "0.2", "-r", "1", "--L", "6", "--seed", "3"]
        submit += ["--set", "impact.sound_speed=1.5", "--json", "--data", data]
        sweep = json.loads(run(submit, cwd=outside).stdout)["id"]
        run([fraglab, "watch", sweep, "--data", data], cwd=outside, timeout=900, log_path=serve_log)  # 0: succeeded
        run([fraglab, "fetch", sweep, "-o", "sweep.h5", "--data", data], cwd=outside)
    with h5py.File(outside / "sweep.h5") as f:
        assert f.attrs["fraglab_version"] == VERSION and f.attrs["n_realisations"] == 1
    run([fraglab, "picture", "sweep.h5", "--point", "3,0.2", "-o", "plate.png"], cwd=outside, timeout=900)
    assert (outside / "plate.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
