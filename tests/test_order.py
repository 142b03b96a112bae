"""Steinhardt q6 (Steinhardt, Nelson & Ronchetti 1983) on lattices with known values."""

import numpy as np
from fraglab.engine.run.order import packing_q6, steinhardt_q
from scipy.spatial import cKDTree


def lattice_pairs(pos, r):
    return np.array(sorted(cKDTree(pos).query_pairs(r))).T


def test_fcc_and_simple_cubic_q6():
    """Interior particles of fcc (12 neighbours) have q6 = 0.5745, simple cubic (6) 0.3536."""
    g = np.stack(np.meshgrid(*[np.arange(6)] * 3, indexing="ij"), -1).reshape(-1, 3).astype(float)
    fcc = np.concatenate([g, g + [0.5, 0.5, 0], g + [0.5, 0, 0.5], g + [0, 0.5, 0.5]])
    i, j = lattice_pairs(fcc, 0.75)
    q = steinhardt_q(fcc, i, j)
    inner = np.all((fcc > 1) & (fcc < 4), axis=1)
    assert np.allclose(q[inner], 0.57452, atol=1e-4)
    i, j = lattice_pairs(g, 1.1)
    q = steinhardt_q(g, i, j)
    inner = np.all((g > 0) & (g < 5), axis=1)
    assert np.allclose(q[inner], 0.35355, atol=1e-4)


def test_sedimented_packing_interior_is_amorphous():
    """docs/model.md 2.6 warns that slow deposition of near-monodisperse spheres crystallises.
    Interior spheres of the gravity-deposited packing have mean q6 well below hcp (0.485)
    and fcc (0.575) over the 12-neighbour shell."""
    from fraglab.engine.run.packing import make_packing
    from fraglab.engine.spec import MaterialSpec, SampleSpec

    pk = make_packing(SampleSpec(L=14, H=6), 1, MaterialSpec())
    q = packing_q6(pk.pos)
    lo, hi = pk.pos.min(axis=0) + 2.0, pk.pos.max(axis=0) - 2.0
    inner = np.all((pk.pos > lo) & (pk.pos < hi), axis=1)
    assert inner.sum() > 50
    assert q[inner].mean() < 0.45
