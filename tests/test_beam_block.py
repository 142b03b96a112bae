"""The blocked beam pass (engine/beam_block.py) against the one-beam law ``beams.beam_response``.

Both evaluate the co-rotational beam law of docs/model.md 3.4 (forces, torques, dashpots) and
the energy of 3.6; the blocked pass must agree with the reference beam by beam, also for beams
beyond the small-angle series (evaluated again through the atan2 branch), for broken beams
(zero force) and for a last, partial block.  Bit-identity of whole runs with the engine's
previous scalar pass is held by tests/test_golden.py.
"""
import numpy as np
import pytest

from fraglab.engine import dynamics as dyn
from fraglab.engine.beam_block import BLOCK, F_FJ, F_TI, F_TJ
from fraglab.engine.beams import beam_response, make_beams
from fraglab.engine.rigid import quat_from_axis_angle
from fraglab.engine.spec import MaterialSpec

MAT = MaterialSpec()


def _straight_chain(n):
    """n spheres 0.5 apart along x, bonded i -> i+1 and i -> i+2, at rest."""
    pos = np.zeros((n, 3))
    pos[:, 0] = np.arange(n) * 0.5
    part = dyn.Particles.at_rest(pos, np.full(n, 0.25))
    edges = np.array([(i, i + d) for i in range(n) for d in (1, 2) if i + d < n], np.int64)
    return part, make_beams(part.pos, part.radius, part.mass, part.inertia, part.quat, MAT, 10.0, edges=edges)


def _chain(n, rng, tilt):
    """A jittered chain (bonds as in _straight_chain), then displaced, set moving and turned by
    up to ``tilt`` rad."""
    pos = np.zeros((n, 3))
    pos[:, 0] = np.arange(n) * 0.5
    pos += 0.02 * rng.standard_normal((n, 3))
    part = dyn.Particles.at_rest(pos, np.full(n, 0.25))
    edges = np.array([(i, i + d) for i in range(n) for d in (1, 2) if i + d < n], np.int64)
    beams = make_beams(part.pos, part.radius, part.mass, part.inertia, part.quat, MAT, 10.0, edges=edges)
    part.pos += 1e-3 * rng.standard_normal((n, 3))
    part.vel[:] = 1e-2 * rng.standard_normal((n, 3))
    part.omega[:] = 1e-2 * rng.standard_normal((n, 3))
    for p in range(n):
        part.quat[p] = quat_from_axis_angle(rng.standard_normal(3), tilt * rng.random())
    return part, beams


@pytest.mark.parametrize("tilt", [0.01, 0.5])      # all beams in the series' range / many beyond it
def test_blocked_pass_matches_the_one_beam_law(tilt):
    rng = np.random.default_rng(7)
    part, beams = _chain(2 * BLOCK + 13, rng, tilt)          # two full blocks and a partial one
    beams.intact[::7] = 0                                    # some broken beams
    sim = dyn.Simulation(part, beams, MAT, zeta_b=0.3, breaking=False)
    B, P = sim.B, sim.P
    w0 = B.w_damp.copy()
    dyn._beam_pass(P, B, sim.prm, 0)
    ref_f = np.zeros((beams.n, 3))
    ref_ti = np.zeros((beams.n, 3))
    ref_tj = np.zeros((beams.n, 3))
    scale = 0.0
    for b in range(beams.n):
        if beams.intact[b] == 0:
            continue
        fj, ti, tj = np.zeros((beams.n, 3)), np.zeros((beams.n, 3)), np.zeros((beams.n, 3))
        *_, p_damp = beam_response(b, beams.i[b], beams.j[b], P.pos, P.rot, P.vel, P.omg, beams.bx_i, beams.by_i,
                                   beams.bx_j, beams.by_j, beams.l0, beams.k_ax, beams.k_b, beams.k_t, beams.c_ax,
                                   beams.c_rot, sim.prm.zeta_b, fj, ti, tj)
        ref_f[b], ref_ti[b], ref_tj[b] = fj[b], ti[b], tj[b]
        scale = max(scale, np.abs(fj[b]).max(), np.abs(ti[b]).max())
        assert B.w_damp[b] - w0[b] == pytest.approx(sim.prm.dt * p_damp, rel=1e-12, abs=1e-300)
    tol = 1e-12 * scale
    np.testing.assert_allclose(B.ft[:, F_FJ:F_FJ + 3], ref_f, rtol=0, atol=tol)
    np.testing.assert_allclose(B.ft[:, F_TI:F_TI + 3], ref_ti, rtol=0, atol=tol)
    np.testing.assert_allclose(B.ft[:, F_TJ:F_TJ + 3], ref_tj, rtol=0, atol=tol)
    assert np.all(B.ft[beams.intact == 0] == 0.0)
    assert scale > 0.0


def test_blocked_pass_breaks_like_the_rule():
    """Beams stretched past eps_th break in the blocked pass, with the step and mode recorded
    (docs/model.md 4: f_b = (eps/eps_th)^2 + max Theta/Theta_th >= 1)."""
    part, beams = _straight_chain(BLOCK + 5)
    # stretch the spheres after sphere 40 by 2.5 eps_th of a single bond: the beam 40 -> 41 and the
    # second-neighbour beams across the gap break in tension, the others are untouched
    stretch = 2.5 * MAT.eps_th * 0.5
    part.pos[41:, 0] += stretch
    sim = dyn.Simulation(part, beams, MAT, zeta_b=0.0, breaking=False)
    sim.prm = sim.prm._replace(breaking=True)
    nb = dyn._beam_pass(sim.P, sim.B, sim.prm, 17)
    crossing = (beams.i <= 40) & (beams.j >= 41)
    eps = stretch / beams.l0
    expected = crossing & ((eps / MAT.eps_th) ** 2 >= 1.0)
    assert nb == int(expected.sum()) > 0
    assert np.array_equal(sim.B.intact == 0, expected)
    assert np.all(sim.B.break_step[expected] == 17) and np.all(sim.B.break_mode[expected] == 0)
