"""Cache keys follow the code that fills the cache (engine/version.py): a packing is keyed by the
sources of packing.py and of every engine module it imports, so an edit of the dynamics keeps
the cached packings while an edit of any code that builds them rebuilds them."""

from fraglab.engine.version import module_closure, source_digest


def _tree(root, files):
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def test_closure_follows_relative_imports_transitively(tmp_path):
    _tree(
        tmp_path,
        {
            "a.py": "from .b import f\nimport numpy\n",
            "b.py": "def f():\n    from .c import g\n    return g\n",
            "c.py": "from . import d_unused_name\nfrom .sub.x import y\n",
            "d_unused_name.py": "",
            "e.py": "from .a import f\n",  # imports a, but a does not import e
            "sub/__init__.py": "",
            "sub/x.py": "y = 1\n",
        },
    )
    assert module_closure("a", str(tmp_path)) == ["a", "b", "c", "d_unused_name", "sub.x"]
    assert module_closure("e", str(tmp_path)) == ["a", "b", "c", "d_unused_name", "e", "sub.x"]


def test_digest_changes_with_the_closure_only(tmp_path):
    _tree(tmp_path, {"a.py": "from .b import f\n", "b.py": "def f(): pass\n", "c.py": "x = 1\n"})
    before = source_digest("a", str(tmp_path))
    (tmp_path / "c.py").write_text("x = 2\n")  # outside a's closure
    source_digest.cache_clear()
    assert source_digest("a", str(tmp_path)) == before
    (tmp_path / "b.py").write_text("def f(): return 1\n")  # inside it, reached through a.py's import
    source_digest.cache_clear()
    assert source_digest("a", str(tmp_path)) != before


def test_packing_key_ignores_the_dynamics():
    closure = set(module_closure("run.packing"))
    # what builds a packing: the one integrator and its force pass (which carry the relaxation's
    # damping step too), the contacts, Hertz law, walls, pair list and states
    model = {"model." + m for m in ("integrator", "forces", "walls", "contacts", "hertz", "neighbours", "state")}
    assert {"run.packing"} | model <= closure
    # what only runs an impact on it
    assert not {"model.dynamics", "run.realisation", "run.impact", "run.soundspeed", "result"} & closure


def test_packing_key_moves_with_its_digest(monkeypatch):
    from fraglab.engine.run import packing

    material = type("M", (), {"E_p": 1.0, "nu_p": 0.25, "rho_p": 1.0, "gamma_t": 0.1})()
    key = packing._cache_key(30.0, 3.0, 0.5, 0.5, 1, material)
    monkeypatch.setattr(packing, "source_digest", lambda module: "other code")
    assert packing._cache_key(30.0, 3.0, 0.5, 0.5, 1, material) != key


def test_a_variant_of_the_impacts_contact_law_keeps_the_packing_and_its_c():
    """The deposition reads only E_p, nu_p and rho_p of the material (its friction and damping
    are the protocol's GAMMA_SED and ZETA_SED), and the plane pulse runs without contact losses
    (docs/model.md 2.4, 8.1): a material that differs in gamma_t, zeta_n or mu has the same
    packings, bit for bit, and the same sound-speed key.  Before model 6.1 the packing used the
    material's gamma_t while c's key ignored it, so whichever variant measured c first set it
    for all."""
    import dataclasses

    import numpy as np
    from fraglab.engine.run import packing, soundspeed
    from fraglab.engine.spec import MaterialSpec, SampleSpec

    base = MaterialSpec()
    other = dataclasses.replace(base, gamma_t=0.0, zeta_n=0.0, mu=0.3)
    sample = SampleSpec(L=6.0, H=3.0)
    a = packing.make_packing(sample, 7, base, use_cache=False)
    b = packing.make_packing(sample, 7, other, use_cache=False)
    assert np.array_equal(a.pos, b.pos) and np.array_equal(a.radius, b.radius)
    assert soundspeed._key(base, sample, 1) == soundspeed._key(other, sample, 1)
    assert packing._cache_key(6.0, 3.0, 0.05, 0.1, 7, base) == packing._cache_key(6.0, 3.0, 0.05, 0.1, 7, other)
