"""Verlet pair list (docs/model.md 5.6, contact detection) against brute force."""

import numpy as np
import pytest
from fraglab.engine.model.neighbours import PairList, neighbour_table


def brute(pos, cutoff):
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    i, j = np.nonzero(np.triu(d < cutoff, 1))
    return set(zip(i.tolist(), j.tolist()))


@pytest.mark.parametrize("spread", [6.0, 1e4])  # compact and exploded systems
def test_pairs_equal_brute_force(spread):
    """Every pair closer than the cutoff is found once, compact or spread out, with its beam index."""
    rng = np.random.default_rng(3)
    n = 400
    pos = rng.uniform(0, 6.0, (n, 3))
    pos[: n // 2] += rng.uniform(0, spread, (n // 2, 3)) if spread > 100 else 0.0
    bi = np.array([0, 5, 7], np.int64)
    bj = np.array([1, 9, 300], np.int64)
    pl = PairList(n, bi, bj, cutoff=1.15, skin=0.15, capacity=8)  # tiny capacity: forces reallocation
    cnt = pl.build(pos)
    found = set(zip(pl.pair_i[:cnt].tolist(), pl.pair_j[:cnt].tolist()))
    assert found == brute(pos, 1.15) and cnt == len(found)
    beams = dict(zip(zip(bi.tolist(), bj.tolist()), range(3)))
    for a, b, k in zip(pl.pair_i[:cnt], pl.pair_j[:cnt], pl.pair_beam[:cnt]):
        assert k == beams.get((int(a), int(b)), -1)


def test_neighbour_table_is_sorted_per_particle():
    ptr, other, beam = neighbour_table(4, np.array([0, 0, 2]), np.array([3, 1, 1]))
    assert ptr.tolist() == [0, 2, 4, 5, 6]
    assert other[ptr[0] : ptr[1]].tolist() == [1, 3] and beam[ptr[0] : ptr[1]].tolist() == [1, 0]
    assert other[ptr[1] : ptr[2]].tolist() == [0, 2]


def test_dense_and_sparse_cells_give_the_same_list_in_the_same_order():
    """The dense cell grid (compact systems) and the sorted cell keys (spread systems) list the
    same pairs in the same order, so results do not depend on which one a rebuild used: one far
    particle appended to a compact cloud switches the build to sorted keys and adds no pair."""
    rng = np.random.default_rng(5)
    n = 500
    pos = rng.uniform(0, 7.0, (n, 3))
    far = np.vstack([pos, [[1e6, -1e6, 3e5]]])
    lists = []
    for p in (pos, far):
        pl = PairList(p.shape[0], np.zeros(0, np.int64), np.zeros(0, np.int64), cutoff=1.15, skin=0.15)
        cnt = pl.build(p)
        lists.append((pl.pair_i[:cnt].copy(), pl.pair_j[:cnt].copy()))
    assert lists[0][0].size == len(brute(pos, 1.15)) > 0
    assert np.array_equal(lists[0][0], lists[1][0]) and np.array_equal(lists[0][1], lists[1][1])
