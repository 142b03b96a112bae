"""Single-beam verification of the co-rotational Euler-Bernoulli beam (docs/model.md 3.4, 4)."""

import math

import numpy as np
import pytest
from fraglab.engine.model.beam_law import breaking_index, exact_angle, series_angle
from fraglab.engine.model.beams import make_beams
from fraglab.engine.model.dynamics import Simulation
from fraglab.engine.model.rigid import quat_from_axis_angle, rotations
from fraglab.engine.model.state import Particles
from fraglab.engine.spec import MaterialSpec

from .beam_eval import evaluate_beams

MAT = MaterialSpec()


def pair(l0=1.0, R=0.5):
    """Two spheres on the x axis with one beam (r_b = R)."""
    p = Particles.at_rest(np.array([[0.0, 0, 0], [l0, 0, 0]]), np.array([R, R]))
    b = make_beams(p.pos, p.radius, p.mass, p.inertia, p.quat, MAT, 2.0, edges=np.array([[0, 1]]))
    return p, b


def response(p, b, zeta=0.0):
    """The engine's beam law for the pair's one beam (tests/beam_eval.py)."""
    r = evaluate_beams(Simulation(p, b, MAT, zeta_b=zeta, breaking=False))
    return r["f_j"][0], r["t_i"][0], r["t_j"][0], r["eps"][0], r["theta_i"][0], r["theta_j"][0], r["U"][0]


def test_axial_stiffness():
    """Axial force F = E_b A (l - l_0)/l_0 along the chord, pulling j back (docs/model.md 3.4)."""
    p, b = pair()
    p.pos[1, 0] += 1e-4
    fj, ti, tj, eps, th_i, th_j, U = response(p, b)
    A = math.pi * 0.25
    assert fj[0] == pytest.approx(-MAT.E_b * A * 1e-4 / 1.0, rel=1e-9)
    assert np.allclose(fj[1:], 0) and np.allclose(ti, 0) and np.allclose(tj, 0)
    assert eps == pytest.approx(1e-4, rel=1e-9)
    assert U == pytest.approx(0.5 * MAT.E_b * A * 1e-4**2, rel=1e-6)


def test_cantilever_tip_force_and_rotation():
    """Clamped end i, free end j loaded by tip force P: Euler-Bernoulli gives
    deflection delta = P l^3/(3 E I) and end rotation phi = P l^2/(2 E I).
    Inverting the beam stiffness: imposing (delta, phi) must give tip force P
    and zero moment at j.  Here delta = 1e-5, phi = 3 delta/(2 l)."""
    l0 = 1.0
    p, b = pair(l0)
    E, I = MAT.E_b, math.pi * 0.5**4 / 4
    delta = 1e-5
    phi = 1.5 * delta / l0
    p.pos[1, 1] += delta
    p.quat[1] = quat_from_axis_angle([0, 0, 1], phi)
    fj, ti, tj, *_ = response(p, b)
    P = 3 * E * I * delta / l0**3
    # the chord frame is rotated by ~delta/l: compare in the world frame to first order
    assert fj[1] == pytest.approx(-P, rel=2e-4)  # restoring tip force
    assert abs(tj[2]) < 1e-4 * P * l0  # free end: no moment
    # the beam's moment on the clamp: M_i = +P l about z (the chord turned by +delta/l)
    assert ti[2] == pytest.approx(P * l0, rel=2e-4)
    # moment balance of the whole beam: l e x F_j + T_i + T_j = 0
    e = (p.pos[1] - p.pos[0]) / np.linalg.norm(p.pos[1] - p.pos[0])
    lev = np.linalg.norm(p.pos[1] - p.pos[0]) * np.cross(e, fj)
    assert np.allclose(lev + ti + tj, 0, atol=1e-15)


def test_end_rotation_moments():
    """Rotating end j by theta about z with both centres fixed gives end moments
    M_j = 4 E I theta / l and carry-over M_i = 2 E I theta / l, shear 6 E I theta / l^2."""
    l0, th = 1.0, 1e-4
    p, b = pair(l0)
    p.quat[1] = quat_from_axis_angle([0, 0, 1], th)
    fj, ti, tj, eps, th_i, th_j, U = response(p, b)
    EI_l = MAT.E_b * math.pi * 0.5**4 / 4 / l0
    assert tj[2] == pytest.approx(-4 * EI_l * th, rel=1e-6)
    assert ti[2] == pytest.approx(-2 * EI_l * th, rel=1e-6)
    assert fj[1] == pytest.approx(6 * EI_l * th / l0, rel=1e-6)
    assert th_j == pytest.approx(th, rel=1e-6) and th_i == pytest.approx(0, abs=1e-12)
    assert U == pytest.approx(2 * EI_l * th**2, rel=1e-6)


def test_torsion_stiffness():
    """Twist of end j by phi about the beam axis: T_j = -G_b J phi / l, T_i = +G_b J phi / l."""
    l0, phi = 1.2, 1e-3
    p, b = pair(l0)
    p.quat[1] = quat_from_axis_angle([1, 0, 0], phi)
    fj, ti, tj, *_ = response(p, b)
    GJ_l = MAT.G_b * math.pi * 0.5**4 / 2 / l0
    assert tj[0] == pytest.approx(-GJ_l * phi, rel=1e-6)
    assert ti[0] == pytest.approx(GJ_l * phi, rel=1e-6)
    assert np.allclose(fj, 0, atol=1e-15)


def test_rigid_rotation_is_force_free():
    """Objectivity (docs/model.md 3.3): a rigid rotation of a bonded pair produces no force."""
    p, b = pair(1.05)
    q = quat_from_axis_angle([1, 2, 3], 0.7)
    R = rotations(q[None, :]).reshape(3, 3)
    p.pos = p.pos @ R.T
    p.quat[:] = q
    fj, ti, tj, eps, th_i, th_j, U = response(p, b)
    assert np.abs(fj).max() < 1e-14 and np.abs(ti).max() < 1e-14 and np.abs(tj).max() < 1e-14


@pytest.mark.parametrize("tension_only", [True, False])
def test_breaking_rule_pure_stretching(tension_only):
    """f_b = (eps/eps_th)^2 >= 1 breaks exactly at eps = eps_th (docs/model.md 4); compression
    breaks only with the literal eps^2 form."""
    e_th, t_th = 0.002, math.radians(2)
    assert breaking_index(0.999 * e_th, 0, 0, e_th, t_th, tension_only)[0] < 1
    fb, stretch = breaking_index(1.0001 * e_th, 0, 0, e_th, t_th, tension_only)
    assert fb >= 1 and stretch
    fb_c = breaking_index(-1.0001 * e_th, 0, 0, e_th, t_th, tension_only)[0]
    assert (fb_c >= 1) == (not tension_only)


def test_breaking_rule_pure_bending_via_beam():
    """Pure bending: Theta_j just below/above Theta_th = 2 deg gives f_b below/above 1."""
    for factor, breaks in ((0.999, False), (1.001, True)):
        p, b = pair()
        p.quat[1] = quat_from_axis_angle([0, 1, 0], factor * math.radians(2))
        *_, eps, th_i, th_j, U = response(p, b)
        fb, stretch = breaking_index(eps, th_i, th_j, MAT.eps_th, MAT.theta_th, True)
        assert (fb >= 1) == breaks and not stretch


def test_small_angle_series_matches_atan2():
    """The asin series used below 0.1 rad agrees with atan2 to 1e-9 relative; the exact rule
    gives the series' very bits there, and atan2 exactly for large or obtuse angles."""
    for x in np.concatenate([np.linspace(-0.1, 0.1, 2001), [0.3, 1.0, 2.5, -2.0]]):
        s, c = math.sin(x), math.cos(x)
        assert exact_angle(s, c) == pytest.approx(math.atan2(s, c), rel=1e-9, abs=1e-300)
        if abs(s) < 0.1 and c > 0:
            assert exact_angle(s, c) == series_angle(s, c)
        else:
            assert exact_angle(s, c) == math.atan2(s, c)
