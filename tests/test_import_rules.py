"""The layers of docs/architecture.md hold: no engine module imports the service or the CLI, and
no service module imports the CLI (the engine is the model, the service serves it, the CLI
drives both).  Inside the service, the HTTP app is assembled in one place: the REST routers
(service/routes) and the web pages (service/web) do not import each other, and only the
assembly (service/app.py) and its dependencies (service/deps.py) touch the app's state."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {"engine": ("fraglab.service", "fraglab.cli"), "service": ("fraglab.cli",)}


def imported_modules(path: Path, package: str) -> set[str]:
    """Every module ``path`` imports, relative imports resolved against ``package``."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return out


def package_of(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = ["fraglab", *rel.parts]
    return ".".join(parts if rel.name == "__init__" else parts[:-1]).removesuffix(".__init__")


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_no_layer_imports_the_layers_above_it(layer):
    bad = []
    for path in sorted((ROOT / layer).rglob("*.py")):
        for mod in imported_modules(path, package_of(path)):
            if mod.startswith(FORBIDDEN[layer]):
                bad.append(f"{path.relative_to(ROOT)} imports {mod}")
    assert not bad, "\n".join(bad)


def test_the_rule_sees_relative_and_absolute_imports(tmp_path):
    """A reach out of the layer is seen however it is written (the check cannot pass vacuously)."""
    probe = tmp_path / "probe.py"
    probe.write_text("from ...cli.main import main\nimport fraglab.cli.text\nfrom . import helpers\n")
    mods = imported_modules(probe, "fraglab.service.web")
    assert {"fraglab.cli.main", "fraglab.cli.text", "fraglab.service.web.helpers"} <= mods
    assert package_of(ROOT / "service" / "__init__.py") == "fraglab.service"
    assert package_of(ROOT / "service" / "web" / "figures.py") == "fraglab.service.web"


#: the two halves of the HTTP app, and what neither may import: the other half, or the assembly
APP_HALVES = {
    "routes": ("fraglab.service.web", "fraglab.service.app"),
    "web": ("fraglab.service.routes", "fraglab.service.app"),
}


@pytest.mark.parametrize("half", sorted(APP_HALVES))
def test_the_api_and_the_web_pages_do_not_import_each_other(half):
    bad = []
    for path in sorted((ROOT / "service" / half).rglob("*.py")):
        for mod in imported_modules(path, package_of(path)):
            if mod.startswith(APP_HALVES[half]):
                bad.append(f"{path.relative_to(ROOT)} imports {mod}")
    assert not bad, "\n".join(bad)


def test_only_the_assembly_imports_the_app():
    """``fraglab.service.app`` is imported by the server that runs it, never by a part of it."""
    users = {
        str(path.relative_to(ROOT))
        for path in sorted((ROOT / "service").rglob("*.py"))
        if any(m.startswith("fraglab.service.app") for m in imported_modules(path, package_of(path)))
    }
    assert users == {"service/server.py"}


APP_STATE = re.compile(r"\bapp\.state\b")


def test_only_the_assembly_and_its_dependencies_touch_the_app_state():
    """The routes receive the app's objects through ``Depends`` (service/deps.py); service/app.py
    builds them once; no other module of the service reaches into ``app.state``."""
    service = ROOT / "service"
    touching = {str(p.relative_to(service)) for p in sorted(service.rglob("*.py")) if APP_STATE.search(p.read_text())}
    assert touching == {"app.py", "deps.py"}


def test_the_app_state_rule_sees_what_it_looks_for():
    assert APP_STATE.search("queue = request.app.state.queue") and APP_STATE.search("app.state = svc")
    assert not APP_STATE.search("view.state, job.state, webapp.state_of(x)")


#: the engine's folders (docs/architecture.md) and the folders each may not import: the laws
#: know nothing of runs, files, analyses or figures; the analysis reads results and never runs
#: the model (it may use model.fragments' classes); files do not run anything
ENGINE_FOLDERS = {
    "model": ("run", "io", "analysis", "figures", "report"),
    "analysis": ("run", "io", "figures", "report"),
    "io": ("run", "figures", "report"),
    "run": ("figures", "report"),
}


@pytest.mark.parametrize("folder", sorted(ENGINE_FOLDERS))
def test_the_engines_folders_import_in_order(folder):
    forbidden = tuple(f"fraglab.engine.{f}" for f in ENGINE_FOLDERS[folder])
    bad = []
    for path in sorted((ROOT / "engine" / folder).rglob("*.py")):
        for mod in imported_modules(path, package_of(path)):
            if mod.startswith(forbidden):
                bad.append(f"{path.relative_to(ROOT)} imports {mod}")
    assert not bad, "\n".join(bad)
