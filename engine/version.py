"""Versions recorded in every result's provenance.

MODEL_VERSION changes whenever a change to the engine can change a result for the
same spec; it is part of every spec hash, so the shared store never mixes models.  It reads
``fraglab-model-M`` or ``fraglab-model-M.R``: M numbers the model's physics (docs/model.md),
R a revision of its arithmetic that keeps the equations and changes bits (6.1: the same bits
on every CPU, engine/cpu_target.py; 6.2: one integrator for the deposition and the dynamics,
engine/integrator.py).
"""

import ast
import functools
import hashlib
import os
from importlib import metadata

MODEL_VERSION = "fraglab-model-6.2"


@functools.lru_cache(maxsize=1)
def engine_source_digest() -> str:
    """SHA-256 (16 hex digits) of the engine's own sources, engine/*.py.

    Keys what depends on the whole engine (the folder of Numba's compiled kernels, the golden
    self-check of a worker), so that a cache made by other code is never reused: it is rebuilt
    instead of trusted (mechanical versioning).  Packings and measured sound speeds are keyed
    by the narrower :func:`source_digest` of the code that computes them.
    """
    here = os.path.dirname(os.path.abspath(__file__))
    h = hashlib.sha256()
    for name in sorted(os.listdir(here)):
        if name.endswith(".py"):
            with open(os.path.join(here, name), "rb") as f:
                h.update(name.encode() + f.read())
    return h.hexdigest()[:16]


_HERE = os.path.dirname(os.path.abspath(__file__))


def _sources(name: str, root: str) -> list[str]:
    """The files of engine module or subpackage ``name`` under ``root``."""
    if os.path.isdir(os.path.join(root, name)):
        sub = os.path.join(root, name)
        return sorted(os.path.join(d, f) for d, _, fs in os.walk(sub) for f in fs if f.endswith(".py"))
    path = os.path.join(root, name + ".py")
    return [path] if os.path.exists(path) else []


def _engine_imports(path: str) -> set[str]:
    """The top-level engine modules or subpackages that the file at ``path`` (directly under the
    engine) imports by relative import, at module level or inside a function."""
    out = set()
    for node in ast.walk(ast.parse(open(path, encoding="utf-8").read())):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module:
                out.add(node.module.split(".")[0])
            else:
                out.update(a.name for a in node.names)
    return out


def module_closure(module: str, root: str = _HERE) -> list[str]:
    """``module`` and every engine module it imports, transitively, sorted (relative imports of
    the engine's top-level modules; a subpackage counts whole)."""
    seen, todo = set(), [module]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        for path in _sources(name, root):
            if os.path.dirname(path) == root:
                todo.extend(_engine_imports(path) - seen)
    return sorted(seen)


@functools.lru_cache(maxsize=None)
def source_digest(module: str, root: str = _HERE) -> str:
    """SHA-256 (16 hex digits) of the sources of :func:`module_closure`: keys a cache whose
    content only that code computes (packings: ``source_digest("packing")``), so that an edit
    elsewhere in the engine keeps it while any edit of the code that made it rebuilds it."""
    h = hashlib.sha256()
    for name in module_closure(module, root):
        for path in _sources(name, root):
            with open(path, "rb") as f:
                h.update(os.path.relpath(path, root).encode() + f.read())
    return h.hexdigest()[:16]


try:
    FRAGLAB_VERSION = metadata.version("fraglab")
except metadata.PackageNotFoundError:  # running from a source tree without install
    FRAGLAB_VERSION = "0+unknown"
