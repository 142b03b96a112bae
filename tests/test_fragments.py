"""Tests of engine/model/fragments.py: fragments as connected components of the intact-beam
graph (docs/model.md 10.1) and their bulk / surface / spanning classes (docs/model.md 10.6)."""

from __future__ import annotations

import numpy as np
import pytest
from fraglab.engine.model.fragments import classify, components, corner_distances, identify, sample_box
from fraglab.engine.spec import CLASS_BULK, CLASS_SPANNING, CLASS_SURFACE

I64 = np.int64


def _beams(pairs):
    pairs = np.asarray(pairs, I64).reshape(-1, 2)
    return pairs[:, 0].copy(), pairs[:, 1].copy()


def _same_partition(labels, groups):
    """``labels`` split the particles exactly into ``groups`` (each a list of indices)."""
    labels = np.asarray(labels)
    for g in groups:
        assert len({int(labels[k]) for k in g}) == 1, (g, labels)
    reps = [int(labels[g[0]]) for g in groups]
    assert len(set(reps)) == len(groups), labels
    assert sum(len(g) for g in groups) == labels.size


# --------------------------------------------------------------------------------------
# components (docs/model.md 10.1)
# --------------------------------------------------------------------------------------


def test_components_chain_is_one_fragment():
    bi, bj = _beams([(0, 1), (1, 2), (2, 3), (3, 4)])
    lab = components(5, bi, bj, np.ones(4, bool))
    assert np.unique(lab).size == 1


def test_components_two_clusters_and_isolated_particles():
    """docs/model.md 10.1: isolated particles count as fragments of size 1 ("powder")."""
    bi, bj = _beams([(0, 1), (1, 2), (4, 5), (5, 6), (4, 6)])
    lab = components(9, bi, bj, np.ones(5, bool))
    _same_partition(lab, [[0, 1, 2], [3], [4, 5, 6], [7], [8]])


def test_components_no_beams_all_isolated():
    lab = components(4, np.zeros(0, I64), np.zeros(0, I64), np.zeros(0, bool))
    assert np.unique(lab).size == 4


def test_components_broken_beam_splits_chain():
    bi, bj = _beams([(0, 1), (1, 2), (2, 3), (3, 4), (4, 5)])
    intact = np.ones(5, bool)
    intact[2] = False  # beam 2-3 broken
    _same_partition(components(6, bi, bj, intact), [[0, 1, 2], [3, 4, 5]])


def test_components_not_intact_beam_ignored_parallel_path_kept():
    """A broken beam whose endpoints are still joined another way does not split."""
    bi, bj = _beams([(0, 1), (1, 2), (0, 2), (2, 3)])
    intact = np.array([True, True, False, False])  # 0-2 and 2-3 broken
    _same_partition(components(4, bi, bj, intact), [[0, 1, 2], [3]])


def test_components_beam_order_reversed_indices():
    """Edges are undirected: (j, i) joins as (i, j) does."""
    bi, bj = _beams([(3, 0), (2, 3)])
    _same_partition(components(4, bi, bj, np.ones(2, bool)), [[0, 2, 3], [1]])


# --------------------------------------------------------------------------------------
# identify: masses, sizes, sort order, labels, boxes
# --------------------------------------------------------------------------------------


def _line_pos(n, spacing=1.0):
    pos = np.zeros((n, 3))
    pos[:, 0] = spacing * np.arange(n)
    return pos


def test_identify_mass_conservation_and_sizes():
    rng = np.random.default_rng(3)
    n = 40
    pos = rng.uniform(0, 10, (n, 3))
    mass = rng.uniform(0.9, 1.1, n)
    pairs = rng.integers(0, n, (60, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    bi, bj = _beams(pairs)
    intact = rng.random(bi.size) < 0.5
    fr = identify(pos, mass, bi, bj, intact)
    assert fr.mass.sum() == pytest.approx(mass.sum(), rel=1e-12)
    assert fr.size.sum() == n
    assert fr.n == fr.mass.size == fr.size.size == fr.bbox.shape[0] == fr.cls.size
    # masses / sizes recomputed from labels
    for f in range(fr.n):
        members = np.flatnonzero(fr.labels == f)
        assert members.size == fr.size[f]
        assert mass[members].sum() == pytest.approx(fr.mass[f], rel=1e-12)
    assert set(np.unique(fr.labels)) == set(range(fr.n))


def test_identify_sorted_by_decreasing_mass_labels_consistent():
    # clusters: {0,1} light, {2,3,4} heavy, {5} heaviest single, {6,7} medium
    pos = _line_pos(8)
    mass = np.array([1.0, 1.0, 2.0, 2.0, 2.0, 10.0, 1.5, 1.5])
    bi, bj = _beams([(0, 1), (2, 3), (3, 4), (6, 7)])
    fr = identify(pos, mass, bi, bj, np.ones(4, bool))
    np.testing.assert_allclose(fr.mass, [10.0, 6.0, 3.0, 2.0])
    np.testing.assert_array_equal(fr.size, [1, 3, 2, 2])
    np.testing.assert_array_equal(fr.labels, [3, 3, 1, 1, 1, 0, 2, 2])
    assert np.all(np.diff(fr.mass) <= 0)


def test_identify_ties_broken_by_smallest_member_index():
    """Equal masses: the fragment holding the smallest particle index comes first."""
    pos = _line_pos(7)
    mass = np.ones(7)
    # fragments {4,6} (first 4), {1,5} (first 1), {0} , {2}, {3}: sizes 2,2,1,1,1
    bi, bj = _beams([(6, 4), (5, 1)])
    fr = identify(pos, mass, bi, bj, np.ones(2, bool))
    np.testing.assert_allclose(fr.mass, [2, 2, 1, 1, 1])
    # {1,5} before {4,6}; singles 0, 2, 3 in index order
    np.testing.assert_array_equal(fr.labels, [2, 0, 3, 4, 1, 0, 1])


def test_identify_bboxes_from_original_positions():
    pos0 = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, -1.0], [0.5, -3.0, 4.0], [7.0, 7.0, 7.0]])
    mass = np.array([1.0, 1.0, 1.0, 0.5])
    bi, bj = _beams([(0, 1), (1, 2)])
    fr = identify(pos0, mass, bi, bj, np.ones(2, bool))
    np.testing.assert_allclose(fr.bbox[0], [0.0, 1.0, -3.0, 2.0, -1.0, 4.0])
    np.testing.assert_allclose(fr.bbox[1], [7.0, 7.0, 7.0, 7.0, 7.0, 7.0])


def test_identify_beam_not_intact_splits():
    pos = _line_pos(4)
    mass = np.array([1.0, 1.0, 1.2, 1.3])
    bi, bj = _beams([(0, 1), (1, 2), (2, 3)])
    whole = identify(pos, mass, bi, bj, np.ones(3, bool))
    assert whole.n == 1 and whole.mass[0] == pytest.approx(4.5)
    split = identify(pos, mass, bi, bj, np.array([True, False, True]))
    assert split.n == 2
    np.testing.assert_allclose(split.mass, [2.5, 2.0])
    np.testing.assert_array_equal(split.labels, [1, 1, 0, 0])
    np.testing.assert_allclose(split.bbox[0][:2], [2.0, 3.0])
    np.testing.assert_allclose(split.bbox[1][:2], [0.0, 1.0])


def test_sample_box_of_centres():
    pos = np.array([[0.0, 1.0, 2.0], [3.0, -1.0, 5.0], [1.0, 0.0, -2.0]])
    np.testing.assert_allclose(sample_box(pos), [0.0, 3.0, -1.0, 1.0, -2.0, 5.0])


# --------------------------------------------------------------------------------------
# corner distances and classes (docs/model.md 10.6)
# --------------------------------------------------------------------------------------

SAMPLE = np.array([0.0, 10.0, 0.0, 10.0, 0.0, 3.0])  # X0, X1, Y0, Y1, Z0, Z1


def test_corner_distances_hand_box():
    """docs/model.md 10.6 item 4: min over the 6 face distances, for each of the 8 corners."""
    box = np.array([[1.0, 2.0, 4.0, 9.5, 1.0, 1.5]])
    d = corner_distances(box, SAMPLE)
    assert d.shape == (1, 8)
    expect = sorted(min(x, 10 - x, y, 10 - y, z, 3 - z) for x in (1.0, 2.0) for y in (4.0, 9.5) for z in (1.0, 1.5))
    np.testing.assert_allclose(sorted(d[0]), expect)


def test_corner_distances_point_box():
    d = corner_distances(np.array([[5.0, 5.0, 5.0, 5.0, 1.5, 1.5]]), SAMPLE)
    np.testing.assert_allclose(d, 1.5)


@pytest.mark.parametrize("rule", ["axis", "corners"])
def test_classify_bulk_surface_spanning(rule):
    """docs/model.md 10.6 item 5 on hand-made boxes, under both rules."""
    boxes = np.array(
        [
            [4.0, 6.0, 4.0, 6.0, 1.0, 2.0],  # bulk: every corner >= 1 from the surface
            [0.1, 6.0, 4.0, 6.0, 1.0, 2.0],  # surface: x0 within delta of X0
            [4.0, 6.0, 4.0, 6.0, 1.0, 2.9],  # surface: top face
            [0.1, 9.9, 4.0, 6.0, 1.0, 2.0],  # spanning in x
            [4.0, 6.0, 0.0, 10.0, 1.0, 2.0],  # spanning in y
            [4.0, 6.0, 4.0, 6.0, 0.15, 2.85],  # spanning in z (thickness)
            [0.0, 10.0, 0.0, 10.0, 0.0, 3.0],  # the whole sample
        ]
    )
    cls = classify(boxes, SAMPLE, delta=0.2, rule=rule)
    np.testing.assert_array_equal(
        cls, [CLASS_BULK, CLASS_SURFACE, CLASS_SURFACE, CLASS_SPANNING, CLASS_SPANNING, CLASS_SPANNING, CLASS_SPANNING]
    )
    assert cls.dtype == np.int8


def test_classify_default_rule_is_axis_and_delta_02():
    # single particle in the wall layer: axis -> surface (default), corners -> spanning
    box = np.array([[0.1, 0.1, 5.0, 5.0, 1.5, 1.5]])
    assert classify(box, SAMPLE)[0] == CLASS_SURFACE
    # 0.25 from the face: not near with the default delta 0.2
    assert classify(np.array([[0.25, 0.25, 5, 5, 1.5, 1.5]]), SAMPLE)[0] == CLASS_BULK


@pytest.mark.parametrize(
    "box",
    [
        [0.1, 0.1, 5.0, 5.0, 1.5, 1.5],  # size-1 fragment in the x0 wall layer
        [5.0, 5.0, 9.9, 9.9, 1.5, 1.5],  # size-1 fragment in the y1 wall layer
        [5.0, 5.0, 5.0, 5.0, 2.95, 2.95],  # size-1 fragment in the top layer
        [0.0, 0.15, 2.0, 8.0, 0.5, 2.5],  # one-layer wall fragment, x0 ~ x1 ~ X0
    ],
)
def test_classify_degenerate_wall_boxes(box):
    """docs/model.md 10.6 item 5, degenerate case: a box lying entirely within delta of one face
    is "surface" under rule="axis" ([PROPOSED]) but "spanning" under the literal
    all-corners rule="corners"."""
    b = np.array([box])
    assert classify(b, SAMPLE, 0.2, rule="axis")[0] == CLASS_SURFACE
    assert classify(b, SAMPLE, 0.2, rule="corners")[0] == CLASS_SPANNING


def test_classify_rules_agree_on_non_degenerate_boxes():
    """docs/model.md 10.6: the two rules agree for every box not lying within delta of one face."""
    rng = np.random.default_rng(7)
    lo = rng.uniform(0, 1, (500, 3)) * [10, 10, 3]
    hi = lo + rng.uniform(0, 1, (500, 3)) * ([10, 10, 3] - lo)
    boxes = np.stack([lo[:, 0], hi[:, 0], lo[:, 1], hi[:, 1], lo[:, 2], hi[:, 2]], axis=1)
    delta = 0.2
    X = SAMPLE.reshape(3, 2)
    within_one_face = np.zeros(len(boxes), bool)
    for a in range(3):
        within_one_face |= boxes[:, 2 * a + 1] <= X[a, 0] + delta
        within_one_face |= boxes[:, 2 * a] >= X[a, 1] - delta
    keep = ~within_one_face
    a = classify(boxes[keep], SAMPLE, delta, "axis")
    c = classify(boxes[keep], SAMPLE, delta, "corners")
    np.testing.assert_array_equal(a, c)


def test_classify_delta_threshold_inclusive():
    """docs/model.md 10.6 item 4: a corner is near when its distance is <= delta (exact values)."""
    sample = np.array([0.0, 8.0, 0.0, 8.0, 0.0, 4.0])
    delta = 0.25  # exactly representable
    at = np.array([[0.25, 4.0, 3.0, 5.0, 1.0, 3.0]])  # x0 exactly delta from X0
    beyond = np.array([[0.25 + 2**-20, 4.0, 3.0, 5.0, 1.0, 3.0]])
    assert classify(at, sample, delta)[0] == CLASS_SURFACE
    assert classify(beyond, sample, delta)[0] == CLASS_BULK
    # spanning with both bounds exactly at delta of opposite faces
    span = np.array([[0.25, 7.75, 3.0, 5.0, 1.0, 3.0]])
    assert classify(span, sample, delta, "axis")[0] == CLASS_SPANNING
    assert classify(span, sample, delta, "corners")[0] == CLASS_SPANNING
    short = np.array([[0.25, 7.75 - 2**-20, 3.0, 5.0, 1.0, 3.0]])
    assert classify(short, sample, delta, "axis")[0] == CLASS_SURFACE


def test_classify_larger_delta_changes_class():
    box = np.array([[0.4, 5.0, 4.0, 6.0, 1.0, 2.0]])
    assert classify(box, SAMPLE, 0.2)[0] == CLASS_BULK
    assert classify(box, SAMPLE, 0.5)[0] == CLASS_SURFACE


def test_classify_bad_rule():
    with pytest.raises(ValueError, match="rule"):
        classify(np.zeros((1, 6)), SAMPLE, rule="nope")


def test_identify_classes_in_lattice_sample():
    """docs/model.md 10.6 end to end: a 5 x 5 x 3 lattice cut into pieces, boxes from pos0."""
    g = np.stack(np.meshgrid(np.arange(5.0), np.arange(5.0), np.arange(3.0), indexing="ij"), -1)
    pos0 = g.reshape(-1, 3)
    n = pos0.shape[0]
    idx = np.arange(n).reshape(5, 5, 3)
    pairs = []
    # fragment A: a 3 x 2 patch of the x = 0 wall layer (y 1..3, z 0..1), one layer thick:
    # degenerate (docs/model.md 10.6), it spans no axis
    for a in range(1, 4):
        for b in range(2):
            if a + 1 < 4:
                pairs.append((idx[0, a, b], idx[0, a + 1, b]))
            if b + 1 < 2:
                pairs.append((idx[0, a, b], idx[0, a, b + 1]))
    # fragment B: a column along x through y = 2, z = 1 from x = 1 to x = 4 (touches X1 only)
    for x in range(1, 4):
        pairs.append((idx[x, 2, 1], idx[x + 1, 2, 1]))
    # fragment C: the z-column at (2, 1): spans the thickness
    pairs.append((idx[2, 1, 0], idx[2, 1, 1]))
    pairs.append((idx[2, 1, 1], idx[2, 1, 2]))
    bi, bj = _beams(pairs)
    mass = np.ones(n)
    frA, frB, frC = idx[0, 1, 0], idx[1, 2, 1], idx[2, 1, 1]
    for rule, wall_cls in (("axis", CLASS_SURFACE), ("corners", CLASS_SPANNING)):
        fr = identify(pos0, mass, bi, bj, np.ones(len(pairs), bool), delta=0.2, rule=rule)
        assert fr.mass.sum() == pytest.approx(n)
        assert fr.size[fr.labels[frA]] == 6
        np.testing.assert_allclose(fr.bbox[fr.labels[frA]], [0, 0, 1, 3, 0, 1])
        assert fr.cls[fr.labels[frA]] == wall_cls
        assert fr.size[fr.labels[frB]] == 4
        assert fr.cls[fr.labels[frB]] == CLASS_SURFACE
        np.testing.assert_allclose(fr.bbox[fr.labels[frB]], [1, 4, 2, 2, 1, 1])
        assert fr.size[fr.labels[frC]] == 3
        assert fr.cls[fr.labels[frC]] == CLASS_SPANNING
        # isolated interior particle (3, 3, 1) is bulk; isolated corner particle is surface (axis)
        assert fr.cls[fr.labels[idx[3, 3, 1]]] == CLASS_BULK
        corner = fr.cls[fr.labels[idx[4, 4, 2]]]
        assert corner == (CLASS_SURFACE if rule == "axis" else CLASS_SPANNING)
