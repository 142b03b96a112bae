"""Versions recorded in every result's provenance.

MODEL_VERSION changes whenever a change to the engine can change a result for the
same spec; it is part of every spec hash, so the shared store never mixes models.  It reads
``fraglab-model-M`` or ``fraglab-model-M.R``: M numbers the model's physics (docs/model.md),
R a revision of its arithmetic that keeps the equations and changes bits (6.1: the same bits
on every CPU, engine/model/cpu_target.py; 6.2: one integrator for the deposition and the dynamics,
engine/model/integrator.py).
"""

import ast
import functools
import hashlib
import os
from importlib import metadata

MODEL_VERSION = "fraglab-model-6.2"


_HERE = os.path.dirname(os.path.abspath(__file__))
#: the folders whose code cannot change a result: the analysis, the report and the figures
_NOT_ENGINE = ("analysis", "report", "figures")


@functools.lru_cache(maxsize=1)
def engine_source_digest() -> str:
    """SHA-256 (16 hex digits) of the sources of the code that computes a realisation: every
    ``.py`` file of the engine outside analysis/, report/ and figures/ (model/, run/, io/ and
    the shared modules), by relative path.

    Keys what depends on the whole engine (the folder of Numba's compiled kernels, the golden
    self-check of a worker), so that a cache made by other code is never reused: it is rebuilt
    instead of trusted (mechanical versioning).  Packings and measured sound speeds are keyed
    by the narrower :func:`source_digest` of the code that computes them.
    """
    h = hashlib.sha256()
    for path in _files(_HERE):
        rel = os.path.relpath(path, _HERE)
        if rel.split(os.sep)[0] not in _NOT_ENGINE:
            with open(path, "rb") as f:
                h.update(rel.encode() + f.read())
    return h.hexdigest()[:16]


def _files(top: str) -> list[str]:
    return sorted(os.path.join(d, f) for d, _, fs in os.walk(top) for f in fs if f.endswith(".py"))


def _path_of(name: str, root: str) -> str:
    return os.path.join(root, *name.split("."))


def _sources(name: str, root: str) -> list[str]:
    """The files of engine module or package ``name`` (dotted, relative to ``root``); a package
    counts whole."""
    path = _path_of(name, root)
    if os.path.isdir(path):
        return _files(path)
    return [path + ".py"] if os.path.exists(path + ".py") else []


def _engine_imports(path: str, root: str) -> set[str]:
    """The engine modules or packages (dotted, relative to ``root``) that the file at ``path``
    imports by relative import, at module level or inside a function."""
    package = os.path.relpath(os.path.dirname(path), root).split(os.sep)
    package = [] if package == ["."] else package
    out = set()
    for node in ast.walk(ast.parse(open(path, encoding="utf-8").read())):
        if not (isinstance(node, ast.ImportFrom) and node.level) or node.level - 1 > len(package):
            continue
        target = package[: len(package) - node.level + 1] + (node.module.split(".") if node.module else [])
        for alias in node.names:
            name = ".".join([*target, alias.name])
            if _sources(name, root):
                out.add(name)  # a module or package imported by name
            elif target:
                out.add(".".join(target))
    return out


def module_closure(module: str, root: str = _HERE) -> list[str]:
    """``module`` (dotted, relative to the engine: ``"run.packing"``) and every engine module or
    package it imports by relative import, transitively, sorted; a package counts whole."""
    seen, todo = set(), [module]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        for path in _sources(name, root):
            todo.extend(_engine_imports(path, root) - seen)
    return sorted(seen)


@functools.lru_cache(maxsize=None)
def source_digest(module: str, root: str = _HERE) -> str:
    """SHA-256 (16 hex digits) of the sources of :func:`module_closure`: keys a cache whose
    content only that code computes (packings: ``source_digest("run.packing")``), so that an edit
    elsewhere in the engine keeps it while any edit of the code that made it rebuilds it."""
    h = hashlib.sha256()
    paths = sorted({p for name in module_closure(module, root) for p in _sources(name, root)})
    for path in paths:
        with open(path, "rb") as f:
            h.update(os.path.relpath(path, root).encode() + f.read())
    return h.hexdigest()[:16]


try:
    FRAGLAB_VERSION = metadata.version("fraglab")
except metadata.PackageNotFoundError:  # running from a source tree without install
    FRAGLAB_VERSION = "0+unknown"
