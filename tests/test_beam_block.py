"""The blocked beam pass (engine/model/beam_block.py) against the beam law of docs/model.md 3.4-3.6
written again here, independently, in numpy with atan2 angles.

The engine evaluates the law once (engine/model/beam_law.py) with two angle rules: the branch-free
series of the vectorised blocks and the exact rule (atan2 beyond the series' range) for the
lanes that leave it.  The pass must agree with the reference beam by beam, also for beams
beyond the series (settled with the exact rule), for broken beams (zero force) and for a
last, partial block; the two rules must give the same bits where the series holds.
Bit-identity of whole runs is held by tests/test_golden.py.
"""

import numpy as np
import pytest
from fraglab.engine.model import dynamics as dyn
from fraglab.engine.model.beam_block import BLOCK, F_FJ, F_TI, F_TJ
from fraglab.engine.model.beams import make_beams
from fraglab.engine.model.forces import beam_pass
from fraglab.engine.model.rigid import quat_from_axis_angle, rotations
from fraglab.engine.model.state import Particles
from fraglab.engine.spec import MaterialSpec

from .beam_eval import evaluate_beams

MAT = MaterialSpec()


def _straight_chain(n):
    """n spheres 0.5 apart along x, bonded i -> i+1 and i -> i+2, at rest."""
    pos = np.zeros((n, 3))
    pos[:, 0] = np.arange(n) * 0.5
    part = Particles.at_rest(pos, np.full(n, 0.25))
    edges = np.array([(i, i + d) for i in range(n) for d in (1, 2) if i + d < n], np.int64)
    return part, make_beams(part.pos, part.radius, part.mass, part.inertia, part.quat, MAT, 10.0, edges=edges)


def _chain(n, rng, tilt):
    """A jittered chain (bonds as in _straight_chain), then displaced, set moving and turned by
    up to ``tilt`` rad."""
    pos = np.zeros((n, 3))
    pos[:, 0] = np.arange(n) * 0.5
    pos += 0.02 * rng.standard_normal((n, 3))
    part = Particles.at_rest(pos, np.full(n, 0.25))
    edges = np.array([(i, i + d) for i in range(n) for d in (1, 2) if i + d < n], np.int64)
    beams = make_beams(part.pos, part.radius, part.mass, part.inertia, part.quat, MAT, 10.0, edges=edges)
    part.pos += 1e-3 * rng.standard_normal((n, 3))
    part.vel[:] = 1e-2 * rng.standard_normal((n, 3))
    part.omega[:] = 1e-2 * rng.standard_normal((n, 3))
    for p in range(n):
        part.quat[p] = quat_from_axis_angle(rng.standard_normal(3), tilt * rng.random())
    return part, beams


def _transport(y, w, c):
    """y carried by the smallest rotation taking a onto e: c y + w x y + w (w.y)/(1 + c)."""
    return c[:, None] * y + np.cross(w, y) + w * (np.sum(w * y, axis=1) / (1.0 + c))[:, None]


def reference_law(part, beams, zeta):
    """docs/model.md 3.3-3.6 for every beam, in numpy: (F_j, T_i, T_j, dashpot power)."""
    R = rotations(part.quat).reshape(-1, 3, 3)
    i, j = beams.i, beams.j
    d = part.pos[j] - part.pos[i]
    ln = np.linalg.norm(d, axis=1)
    e = d / ln[:, None]
    ends = []
    for idx, bx, by in ((i, beams.bx_i, beams.by_i), (j, beams.bx_j, beams.by_j)):
        a = np.einsum("bkl,bl->bk", R[idx], bx)
        w = np.cross(a, e)
        c = np.sum(a * e, axis=1)
        s = np.linalg.norm(w, axis=1)
        theta = -(np.arctan2(s, c) / s)[:, None] * w  # Theta (e x a)/|e x a|
        ends.append((theta, _transport(np.einsum("bkl,bl->bk", R[idx], by), w, c)))
    (th_i, yi), (th_j, yj) = ends
    phi = np.arctan2(np.sum(np.cross(yi, yj) * e, axis=1), np.sum(yi * yj, axis=1))
    dv = part.vel[j] - part.vel[i]
    dw = part.omega[j] - part.omega[i]
    vn = np.sum(dv * e, axis=1)
    fax = -beams.k_ax * (ln - beams.l0) - zeta * beams.c_ax * vn
    f_j = fax[:, None] * e + (6.0 * beams.k_b / ln)[:, None] * np.cross(th_i + th_j, e)
    rot_damp = (zeta * beams.c_rot)[:, None] * dw
    tq = (beams.k_t * phi)[:, None] * e
    t_i = -beams.k_b[:, None] * (4.0 * th_i + 2.0 * th_j) + tq + rot_damp
    t_j = -beams.k_b[:, None] * (2.0 * th_i + 4.0 * th_j) - tq - rot_damp
    p_damp = zeta * beams.c_ax * vn**2 + zeta * beams.c_rot * np.sum(dw * dw, axis=1)
    return f_j, t_i, t_j, p_damp


@pytest.mark.parametrize("tilt", [0.01, 0.5])  # all beams in the series' range / many beyond it
def test_blocked_pass_matches_the_beam_law(tilt):
    rng = np.random.default_rng(7)
    part, beams = _chain(2 * BLOCK + 13, rng, tilt)  # two full blocks and a partial one
    beams.intact[::7] = 0  # some broken beams
    sim = dyn.Simulation(part, beams, MAT, zeta_b=0.3, breaking=False)
    B = sim.B
    w0 = B.w_damp.copy()
    beam_pass(sim.P, B, sim.prm, 0)
    ref_f, ref_ti, ref_tj, ref_p = reference_law(part, beams, sim.prm.zeta_b)
    live = beams.intact != 0
    scale = max(np.abs(ref_f[live]).max(), np.abs(ref_ti[live]).max())
    # the series' remainder (below 3e-10 relative in an angle, docs/model.md 3.3) bounds the gap
    tol = 1e-9 * scale
    np.testing.assert_allclose(B.ft[live, F_FJ : F_FJ + 3], ref_f[live], rtol=0, atol=tol)
    np.testing.assert_allclose(B.ft[live, F_TI : F_TI + 3], ref_ti[live], rtol=0, atol=tol)
    np.testing.assert_allclose(B.ft[live, F_TJ : F_TJ + 3], ref_tj[live], rtol=0, atol=tol)
    np.testing.assert_allclose((B.w_damp - w0)[live], sim.prm.dt * ref_p[live], rtol=1e-9, atol=1e-300)
    assert np.all(B.ft[~live] == 0.0) and np.all(B.w_damp[~live] == w0[~live])
    in_series = evaluate_beams(sim)["in_series"]
    assert in_series[live].all() if tilt < 0.1 else (~in_series[live]).sum() > 10
    assert scale > 0.0


def test_series_and_exact_rules_agree_bit_for_bit_in_the_series_range():
    """One law, two angle rules: where every angle is in the series' range the exact rule gives
    the series' bits, so the blocked pass and its settled lanes cannot drift apart."""
    part, beams = _chain(BLOCK + 9, np.random.default_rng(3), 0.01)
    sim = dyn.Simulation(part, beams, MAT, zeta_b=0.3, breaking=False)
    series, exact = evaluate_beams(sim), evaluate_beams(sim, exact=True)
    assert series["in_series"].all()
    for key in ("f_j", "t_i", "t_j", "U", "p_damp", "eps", "theta_i", "theta_j"):
        assert np.array_equal(series[key], exact[key]), key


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
    nb = beam_pass(sim.P, sim.B, sim.prm, 17)
    crossing = (beams.i <= 40) & (beams.j >= 41)
    eps = stretch / beams.l0
    expected = crossing & ((eps / MAT.eps_th) ** 2 >= 1.0)
    assert nb == int(expected.sum()) > 0
    assert np.array_equal(sim.B.intact == 0, expected)
    assert np.all(sim.B.break_step[expected] == 17) and np.all(sim.B.break_mode[expected] == 0)
