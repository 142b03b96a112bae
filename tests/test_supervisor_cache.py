"""Workers start warm: the supervisor compiles the kernels once and seeds every worker slot's
own Numba cache with a copy (service/supervisor.py, Supervisor.warm_caches)."""

import os
import shutil

from fraglab.service.config import Settings
from fraglab.service.supervisor import Supervisor


def _files(root):
    out = set()
    for d, _, names in os.walk(root):
        if os.path.relpath(d, root).startswith("worker-"):
            continue
        out |= {os.path.relpath(os.path.join(d, n), root) for n in names}
    return out


def test_warm_caches_seeds_every_slot(tmp_path, monkeypatch):
    """After warm_caches every slot cache holds the parent's compiled kernels (same index and
    data files), so a new worker loads them instead of compiling; the slots stay separate
    directories, so no two workers write one cache."""
    base = tmp_path / "numba"
    src = os.environ.get("NUMBA_CACHE_DIR")
    if src and os.path.isdir(src):  # start from this session's cache: the warm-up only loads
        shutil.copytree(src, base, ignore=shutil.ignore_patterns("worker-*"))
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(base))
    monkeypatch.delenv("FRAGLAB_SHARED_NUMBA_CACHE", raising=False)
    sup = Supervisor(Settings(data_dir=tmp_path / "data"), 2)
    sup.warm_caches()
    parent = _files(base)
    assert any(name.endswith(".nbi") for name in parent)  # the warm-up wrote an index
    for slot in sup.slots:
        d = base / f"worker-{slot.index}"
        assert _files(d) >= parent
