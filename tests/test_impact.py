"""Tests of engine/run/impact.py: selection of the impacted group and its initial velocities
(docs/model.md 7)."""

from __future__ import annotations

import numpy as np
import pytest
from fraglab.engine.run.impact import CONTACT_TOL, SURFACE_TOL, impact_velocities, select_impacted

NX, NY, NZ = 7, 5, 3  # non-square on purpose: a swapped axis shows up


def lattice(nx=NX, ny=NY, nz=NZ, spacing=1.0, radius=0.5):
    """Simple cubic packing of touching spheres; idx[x, y, z] -> particle index."""
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1)
    pos = spacing * g.reshape(-1, 3).astype(float)
    rad = np.full(pos.shape[0], radius)
    idx = np.arange(pos.shape[0]).reshape(nx, ny, nz)
    return pos, rad, idx


def test_tolerances_are_five_hundredths():
    """docs/model.md 7, steps 2 and 4: both tolerances are 0.05 <d>, and the selection uses
    them: a neighbour at a surface gap just under 0.05 <d> is in the group, just over it is
    not; a particle just under 0.05 <d> behind the face is still a surface particle, just
    over it is not (comparing the constants alone could not fail with the selection)."""
    assert SURFACE_TOL == pytest.approx(0.05)
    assert CONTACT_TOL == pytest.approx(0.05)
    pos, rad, idx = lattice()
    s, behind = idx[0, 2, 1], idx[1, 2, 1]
    for gap, inside in ((0.049, True), (0.051, False)):
        p = pos.copy()
        p[idx[1:, :, :].ravel(), 0] += gap  # every deeper layer moves back by the gap
        g = select_impacted(p, rad)
        assert g[0] == s and (behind in g[1:]) is inside, gap
    for depth, surface in ((0.049, True), (0.051, False)):
        p = pos.copy()
        p[s, 0] += depth  # the centre particle sinks into the face
        assert bool(select_impacted(p, rad)[0] == s) is surface, depth


def test_x0_face_centre_particle_and_contact_neighbours():
    """docs/model.md 7, steps 2-4: s is the x0 surface particle nearest (L/2, H/2) in (y, z); its
    contact neighbours in a simple cubic packing are its 5 face neighbours (gap 0); the
    diagonal ones (gap sqrt(2) - 1) are not in contact."""
    pos, rad, idx = lattice()
    g = select_impacted(pos, rad)  # defaults: face x0, contact
    assert g.dtype == np.int64
    assert g[0] == idx[0, 2, 1]
    expect = sorted([idx[1, 2, 1], idx[0, 1, 1], idx[0, 3, 1], idx[0, 2, 0], idx[0, 2, 2]])
    np.testing.assert_array_equal(g[1:], expect)


@pytest.mark.parametrize(
    "face, s, nbrs",
    [
        ("x0", (0, 2, 1), [(1, 2, 1), (0, 1, 1), (0, 3, 1), (0, 2, 0), (0, 2, 2)]),
        ("x1", (6, 2, 1), [(5, 2, 1), (6, 1, 1), (6, 3, 1), (6, 2, 0), (6, 2, 2)]),
        ("y0", (3, 0, 1), [(3, 1, 1), (2, 0, 1), (4, 0, 1), (3, 0, 0), (3, 0, 2)]),
        ("y1", (3, 4, 1), [(3, 3, 1), (2, 4, 1), (4, 4, 1), (3, 4, 0), (3, 4, 2)]),
    ],
)
def test_all_side_faces(face, s, nbrs):
    """docs/model.md 7, step 1: any of the four side faces; the face centre uses the other in-plane
    axis and z."""
    pos, rad, idx = lattice()
    g = select_impacted(pos, rad, face=face)
    assert g[0] == idx[s]
    np.testing.assert_array_equal(g[1:], sorted(idx[n] for n in nbrs))


def test_offset_sample_uses_actual_bounding_box():
    """docs/model.md 7, step 3: the face centre comes from the sample's actual bounding box."""
    pos, rad, idx = lattice()
    pos = pos + np.array([10.0, -3.0, 2.5])
    assert select_impacted(pos, rad)[0] == idx[0, 2, 1]
    assert select_impacted(pos, rad, face="y1")[0] == idx[3, 4, 1]


def test_surface_tolerance():
    """docs/model.md 7, step 2: x_i - R_i <= x_min + 0.05 <d> is a surface particle."""
    pos, rad, idx = lattice()
    c = idx[0, 2, 1]
    pos_in = pos.copy()
    pos_in[c, 0] += 0.04  # recessed but within tolerance: still selected
    assert select_impacted(pos_in, rad)[0] == c
    pos_out = pos.copy()
    pos_out[c, 0] += 0.06  # recessed beyond the tolerance: not surface
    s = select_impacted(pos_out, rad)[0]
    assert s != c
    assert s in {idx[0, 1, 1], idx[0, 3, 1], idx[0, 2, 0], idx[0, 2, 2]}
    # a smaller particle whose surface reaches the wall is a surface particle
    pos_r, rad_r = pos.copy(), rad.copy()
    rad_r[c] = 0.4
    pos_r[c, 0] = -0.1 + 0.03  # x - R = -0.47 <= -0.5 + 0.05
    assert select_impacted(pos_r, rad_r)[0] == c


def test_surface_tolerance_x1_mirrored():
    pos, rad, idx = lattice()
    c = idx[NX - 1, 2, 1]
    p = pos.copy()
    p[c, 0] -= 0.04
    assert select_impacted(p, rad, face="x1")[0] == c
    p[c, 0] -= 0.02
    assert select_impacted(p, rad, face="x1")[0] != c


def _gap_cloud():
    """s at the origin on the x0 face with neighbours at known surface gaps."""
    pos = [[0.0, 0.0, 0.0]]  # 0: s
    rad = [0.5]
    gaps = {}

    def add(p, r, gap):
        pos.append(p)
        rad.append(r)
        gaps[len(pos) - 1] = gap

    add([1.0 + 0.03, 0.0, 0.0], 0.5, 0.03)  # 1 in
    add([0.0, 1.0 + 0.07, 0.0], 0.5, 0.07)  # 2 out (but a surface particle)
    add([0.0, -(1.0 + 0.049), 0.0], 0.5, 0.049)  # 3 in
    add([0.0, 0.0, 0.9 + 0.04], 0.4, 0.04)  # 4 in, other radius
    add([0.0, 0.0, -(0.9 + 0.06)], 0.4, 0.06)  # 5 out
    add([0.95, 0.0, 0.0 + 0.0], 0.45, -0.0)  # 6 overlapping (gap 0) - in
    add([3.0, 0.0, 0.0], 0.5, 2.0)  # 7 far
    add([0.7, 0.7, 0.0], 0.5, np.hypot(0.7, 0.7) - 1.0)  # 8 overlapping, gap < 0 - in
    add([0.0, 0.6, 0.9], 0.5, np.hypot(0.6, 0.9) - 1.0)  # 9 gap ~0.0817 - out
    return np.array(pos), np.array(rad), gaps


def test_contact_neighbours_within_gap_tolerance():
    """docs/model.md 7, step 4, default: j with |r_j - r_s| - R_s - R_j <= 0.05 <d>."""
    pos, rad, gaps = _gap_cloud()
    g = select_impacted(pos, rad, face="x0", neighbours="contact")
    assert g[0] == 0
    expect = sorted(k for k, gap in gaps.items() if gap <= 0.05)
    assert expect == [1, 3, 4, 6, 8]
    np.testing.assert_array_equal(g[1:], expect)


def test_beam_neighbours():
    """docs/model.md 7, step 4, option: the particles bonded to s, whichever end of the beam s is."""
    pos, rad, idx = lattice()
    s = idx[0, 2, 1]
    far1, far2, near = idx[5, 4, 2], idx[3, 0, 0], idx[0, 2, 2]
    other = idx[6, 1, 1]
    beam_i = np.array([s, far1, other, s, near, idx[1, 2, 1]], np.int64)
    beam_j = np.array([far1, other, idx[6, 2, 1], near, idx[0, 3, 2], idx[2, 2, 1]], np.int64)
    beam_i = np.append(beam_i, far2)
    beam_j = np.append(beam_j, s)  # s as the j end
    g = select_impacted(pos, rad, neighbours="beam", beam_i=beam_i, beam_j=beam_j)
    assert g[0] == s
    np.testing.assert_array_equal(g[1:], sorted([far1, near, far2]))


def test_beam_neighbours_duplicates_collapsed():
    pos, rad, idx = lattice()
    s = idx[0, 2, 1]
    a = idx[1, 2, 1]
    g = select_impacted(
        pos, rad, neighbours="beam", beam_i=np.array([s, a], np.int64), beam_j=np.array([a, s], np.int64)
    )
    np.testing.assert_array_equal(g, [s, a])


def test_radius_neighbours_are_the_lattice_shells_within_reach():
    """docs/model.md 7, step 4, option "radius": on a simple cubic lattice of spacing 1 the
    neighbours of s within |r_j - r_s| <= R are the sites with integer offsets n,
    |n|^2 <= R^2: the 6 faces' shell (|n| = 1) and the 12 edges' (sqrt 2) for R = 1.5,
    plus the 8 corners' (sqrt 3) for R = 1.8, cut by the sample's boundary."""
    pos, rad, idx = lattice()
    g0 = select_impacted(pos, rad)  # the selected particle s
    s = g0[0]
    off = np.rint(pos - pos[s]).astype(int)
    for reach, shells in ((1.5, 2), (1.8, 3)):
        g = select_impacted(pos, rad, neighbours="radius", group_radius=reach)
        assert g[0] == s
        n2 = (off**2).sum(axis=1)
        expected = np.flatnonzero((n2 >= 1) & (n2 <= shells))
        np.testing.assert_array_equal(g[1:], expected)
    # s on the x = 0 face: 5 face neighbours (none at -x) and 8 edge neighbours
    assert select_impacted(pos, rad, neighbours="radius", group_radius=1.5).size == 1 + 5 + 8


def test_bad_neighbours_option():
    pos, rad, _ = lattice()
    with pytest.raises(ValueError, match="neighbours"):
        select_impacted(pos, rad, neighbours="bogus")


def _masses(n, seed=0):
    return np.random.default_rng(seed).uniform(0.85, 1.15, n)


def test_common_direction():
    """docs/model.md 7, step 5: every particle of the group gets v0 (R_cm - r_s)/|R_cm - r_s|, R_cm the
    mass-weighted centre of the whole sample."""
    pos, rad, _ = lattice()
    pos = pos + np.random.default_rng(1).normal(0, 0.02, pos.shape)
    mass = _masses(pos.shape[0])
    g = select_impacted(pos, rad)
    v0 = 0.37
    vel = impact_velocities(pos, mass, g, v0)  # default "common"
    r_cm = (mass[:, None] * pos).sum(0) / mass.sum()
    d = r_cm - pos[g[0]]
    expect = v0 * d / np.linalg.norm(d)
    assert vel.shape == (g.size, 3)
    np.testing.assert_allclose(vel, np.tile(expect, (g.size, 1)), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(vel, axis=1), v0, rtol=1e-12)
    assert vel[0, 0] > 0.9 * v0  # x0 face: inward, roughly along +x
    # R_cm is mass weighted: not the plain mean
    mass2 = mass.copy()
    mass2[-1] *= 50.0
    vel2 = impact_velocities(pos, mass2, g, v0, "common")
    r_cm2 = (mass2[:, None] * pos).sum(0) / mass2.sum()
    d2 = r_cm2 - pos[g[0]]
    np.testing.assert_allclose(vel2[0], v0 * d2 / np.linalg.norm(d2), rtol=1e-12)
    assert not np.allclose(vel2[0], vel[0])


def test_each_direction():
    """direction="each": every particle moves toward R_cm from its own centre, speed v0."""
    pos, rad, _ = lattice()
    mass = _masses(pos.shape[0], 2)
    g = select_impacted(pos, rad)
    v0 = 0.2
    vel = impact_velocities(pos, mass, g, v0, direction="each")
    r_cm = (mass[:, None] * pos).sum(0) / mass.sum()
    for row, k in zip(vel, g):
        d = r_cm - pos[k]
        np.testing.assert_allclose(row, v0 * d / np.linalg.norm(d), rtol=1e-12, atol=1e-15)
    # directions differ between particles of the group
    assert not np.allclose(vel, vel[0])


def test_bad_direction():
    pos, rad, _ = lattice()
    g = select_impacted(pos, rad)
    with pytest.raises(ValueError, match="direction"):
        impact_velocities(pos, np.ones(pos.shape[0]), g, 0.1, direction="sideways")


@pytest.mark.parametrize("direction", ["common", "each"])
def test_impact_energy(direction):
    """E_imp = 1/2 sum_{i in group} m_i v0^2 (every impacted particle has speed v0)."""
    pos, rad, _ = lattice()
    mass = _masses(pos.shape[0], 3)
    g = select_impacted(pos, rad)
    v0 = 0.45
    vel = impact_velocities(pos, mass, g, v0, direction)
    e = 0.5 * float((mass[g] * (vel**2).sum(axis=1)).sum())
    assert e == pytest.approx(0.5 * mass[g].sum() * v0**2, rel=1e-12)


def test_prepare_on_real_packing_energy_and_group():
    """On a generated packing (L = 6, H = 3): the group is s plus the spheres bonded to it
    (the default, docs/model.md 7), s lies on the x0 face, every group particle has speed v0 c and E_imp = 1/2 sum m (v0 c)^2."""
    from fraglab.engine.run.realisation import prepare
    from fraglab.engine.spec import RealisationSpec

    spec = RealisationSpec.from_dict({"sample": {"L": 6.0, "H": 3.0}, "impact": {"v0": 0.3}, "seed": 1})
    c = 1.5
    part, beams, group, e_imp, _ = prepare(spec, c)
    np.testing.assert_array_equal(
        group, select_impacted(part.pos, part.radius, neighbours="beam", beam_i=beams.i, beam_j=beams.j)
    )
    s = group[0]
    depth = part.pos[:, 0] - part.radius
    assert depth[s] <= depth.min() + SURFACE_TOL
    assert 4 <= group.size <= 12
    speed = np.linalg.norm(part.vel, axis=1)
    np.testing.assert_allclose(speed[group], 0.3 * c, rtol=1e-12)
    rest = np.setdiff1d(np.arange(part.n), group)
    assert np.all(speed[rest] == 0)
    assert e_imp == pytest.approx(0.5 * part.mass[group].sum() * (0.3 * c) ** 2, rel=1e-12)


@pytest.mark.parametrize("reach", [1.2, 2.0])
def test_prepare_passes_the_group_radius(reach):
    """realisation.prepare hands impact.group_radius to the radius group: the impacted
    particles are exactly those whose centres lie within the reach of s (docs/model.md 7)."""
    from fraglab.engine.run.realisation import prepare
    from fraglab.engine.spec import RealisationSpec

    spec = RealisationSpec.from_dict(
        {
            "sample": {"L": 6.0, "H": 3.0},
            "impact": {"v0": 0.3, "neighbours": "radius", "group_radius": reach},
            "seed": 1,
        }
    )
    part, _beams, group, _e, _ = prepare(spec, 1.5)
    s = group[0]
    within = np.flatnonzero(np.linalg.norm(part.pos - part.pos[s], axis=1) <= reach)
    np.testing.assert_array_equal(np.sort(group), within)
    assert np.flatnonzero(np.linalg.norm(part.vel, axis=1) > 0).size == within.size


def test_radius_group_needs_its_radius():
    pos, rad, _ = lattice()
    with pytest.raises(ValueError, match="group_radius"):
        select_impacted(pos, rad, neighbours="radius")
