"""Sedimented packings (docs/model.md 2) and Delaunay beams (docs/model.md 3.1)."""

import numpy as np
import pytest
from fraglab.engine.model.beams import delaunay_edges, make_beams
from fraglab.engine.model.state import Particles
from fraglab.engine.run.packing import XI_TARGET, make_packing
from fraglab.engine.spec import MaterialSpec, SampleSpec
from scipy.spatial import cKDTree

SAMPLE = SampleSpec(L=6, H=3)
MAT = MaterialSpec()


@pytest.fixture(scope="module")
def packing():
    return make_packing(SAMPLE, 1, MAT)


def test_deterministic_per_seed_and_cached(packing, cache_dir):
    """The same seed gives the same packing, from the cache and when rebuilt without it.
    The second call is a cache hit (build_time 0, one file per key), not a silent rebuild:
    a deterministic rebuild would equal the cached copy too."""
    import os

    again = make_packing(SAMPLE, 1, MAT)
    fresh = make_packing(SAMPLE, 1, MAT, use_cache=False)
    assert np.array_equal(again.pos, packing.pos) and np.array_equal(fresh.pos, packing.pos)
    assert np.array_equal(fresh.radius, packing.radius)
    assert again.build_time == 0.0, "the second call rebuilt the packing instead of reading the cache"
    assert fresh.build_time > 0.0
    assert len([f for f in os.listdir(os.path.join(cache_dir, "packings")) if f.endswith(".npz")]) >= 1


def test_geometry_of_the_cut_plate(packing):
    """Diameters uniform in [1 - dd/2, 1 + dd/2]; centres start at the origin; every sphere lies
    wholly below the cut plane (z + R <= H in the sediment frame); the plate spans the base L."""
    d = 2 * packing.radius
    assert d.min() >= 0.975 and d.max() <= 1.025
    assert np.allclose(packing.pos.min(axis=0), 0.0)
    z_top = packing.pos[:, 2] + packing.radius
    z_floor = packing.pos[:, 2] - packing.radius
    assert (z_top - z_floor.min()).max() <= SAMPLE.H + 1e-9
    assert packing.pos[:, 0].max() == pytest.approx(SAMPLE.L - 1.0, abs=0.1)
    assert packing.settled


def test_dense_random_and_barely_overlapping(packing):
    """Gravity deposition gives a dense packing: effective solid fraction of the cut plate in the
    range docs/model.md 2.5 gives for thin plates (about 0.45-0.6).  Gravity is set so that the
    column's weight presses the lowest spheres together by XI_TARGET (docs/model.md 2.2): the
    median overlap of the touching pairs lies between 0.6 and 1.25 XI_TARGET (the upper layers
    carry less; twice the gravity would give 2^(2/3) = 1.6 times the overlap).  Contact forces in a granular pack spread
    about exponentially, so the largest of ~200 is about ln 200 = 5.3 times the mean, and the
    Hertz overlap grows as F^(2/3): the largest overlap is some 3 times the typical one, below
    4 XI_TARGET (1.6 % of <d>)."""
    assert 0.4 < packing.packing_fraction < 0.65
    tree = cKDTree(packing.pos)
    pairs = np.array(sorted(tree.query_pairs(1.05)))
    gap = (
        np.linalg.norm(packing.pos[pairs[:, 0]] - packing.pos[pairs[:, 1]], axis=1)
        - packing.radius[pairs[:, 0]]
        - packing.radius[pairs[:, 1]]
    )
    overlap = -gap[gap < 0]
    assert overlap.size > 100
    assert 0.6 * XI_TARGET < np.median(overlap) < 1.25 * XI_TARGET
    assert overlap.max() < 4 * XI_TARGET


def test_delaunay_beams_keep_short_edges_only(packing):
    """Beams are the Delaunay edges no longer than l_cut, each once with i < j, stress free at t = 0."""
    edges = delaunay_edges(packing.pos)
    assert np.all(edges[:, 0] < edges[:, 1]) and len(np.unique(edges, axis=0)) == len(edges)
    p = Particles.at_rest(packing.pos, packing.radius)
    b = make_beams(p.pos, p.radius, p.mass, p.inertia, p.quat, MAT, SAMPLE.l_cut)
    assert b.l0.max() <= SAMPLE.l_cut and b.n < len(edges)
    lengths = np.linalg.norm(packing.pos[edges[:, 1]] - packing.pos[edges[:, 0]], axis=1)
    assert b.n == int((lengths <= SAMPLE.l_cut).sum())
    # every touching pair is bonded
    tree = cKDTree(packing.pos)
    touching = {tuple(x) for x in tree.query_pairs(0.975)}
    bonded = set(zip(b.i.tolist(), b.j.tolist()))
    assert touching <= bonded
    # mean degree of the order of docs/model.md 2.5 (whole sample of a thin plate: 8-12)
    assert 7 < 2 * b.n / p.n < 13
