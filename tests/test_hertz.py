"""Hertz contact verification (docs/model.md 5)."""

import numpy as np
import pytest
from fraglab.engine.model.beams import BeamArrays
from fraglab.engine.model.dynamics import Simulation
from fraglab.engine.model.hertz import hertz_collision_time, hertz_normal
from fraglab.engine.model.state import Particles
from fraglab.engine.spec import MaterialSpec


def test_normal_force_law():
    """F_n = (4/3) E* sqrt(R_eff) xi^(3/2) without damping, U = (8/15) E* sqrt(R_eff) xi^(5/2),
    and dU/dxi = F_n."""
    e_star, r_eff, xi = 0.5333, 0.25, 1e-3
    f_n, f_el, u = hertz_normal(xi, r_eff, 0.1, 0.0, e_star, 0.0)
    assert f_n == f_el == pytest.approx(4 / 3 * e_star * 0.5 * xi**1.5)
    assert u == pytest.approx(8 / 15 * e_star * 0.5 * xi**2.5, rel=1e-12)
    h = 1e-7
    dU = (
        hertz_normal(xi + h, r_eff, 0.1, 0.0, e_star, 0.0)[2] - hertz_normal(xi - h, r_eff, 0.1, 0.0, e_star, 0.0)[2]
    ) / (2 * h)
    assert dU == pytest.approx(f_n, rel=1e-6)
    # the contact never pulls: separating fast with damping gives zero force
    assert hertz_normal(xi, r_eff, 0.1, 10.0, e_star, 0.5)[0] == 0.0


def head_on(v_rel, zeta_n=0.0, dt=0.005):
    mat = MaterialSpec(zeta_n=zeta_n, gamma_t=0.0)
    R = 0.5
    gap = 0.02
    p = Particles.at_rest(np.array([[0.0, 0, 0], [2 * R + gap, 0, 0]]), np.array([R, R]))
    p.vel[0, 0] = v_rel / 2
    p.vel[1, 0] = -v_rel / 2
    sim = Simulation(p, BeamArrays.empty(), mat, dt=dt, zeta_b=0.0, breaking=False)
    t_touch = gap / v_rel
    in_contact = []
    while sim.t < t_touch + 200:
        sim.run(1)
        in_contact.append(np.linalg.norm(p.pos[1] - p.pos[0]) < 2 * R)
        if len(in_contact) > 2 and in_contact[-2] and not in_contact[-1]:
            break
    steps = np.flatnonzero(in_contact)
    return (steps[-1] - steps[0] + 1) * dt, (p.vel[1, 0] - p.vel[0, 0]) / v_rel, mat, p


@pytest.mark.parametrize("v_rel", [0.01, 0.1])
def test_head_on_collision_time_and_restitution(v_rel):
    """Undamped head-on collision of two equal spheres: duration
    t_c = 2 (xi_m/v) (2/5) B(2/5, 1/2) with xi_m = (5 m_eff v^2/(4 k))^(2/5), k = (4/3) E* sqrt(R_eff)
    (Landau & Lifshitz section 9), and restitution coefficient e = 1."""
    t_c, e, mat, p = head_on(v_rel)
    m_eff = p.mass[0] / 2
    expected = hertz_collision_time(m_eff, 0.25, mat.E_star, v_rel)
    assert t_c == pytest.approx(expected, abs=0.005 * 2)
    assert e == pytest.approx(1.0, abs=1e-4)


def test_damping_reduces_restitution():
    """With normal damping zeta_n > 0 the collision dissipates energy: 0 < e < 1."""
    _, e, _, _ = head_on(0.1, zeta_n=0.1)
    assert 0.5 < e < 0.99


@pytest.mark.parametrize("rest_contact", [True, False])
def test_broken_pair_contact_reference(rest_contact):
    """A pair bonded at a sedimentation overlap (l_0 < R_i + R_j) whose beam breaks: with
    rest_contact the contact distance is l_0, so the pair at its rest distance feels no force;
    with plain Hertz it is pushed apart by (4/3) E* sqrt(R_eff) xi^(3/2), xi = R_i + R_j - l_0."""
    from fraglab.engine.model.beams import make_beams

    mat = MaterialSpec(rest_contact=rest_contact, zeta_n=0.0)
    l0 = 0.996
    p = Particles.at_rest(np.array([[0.0, 0, 0], [l0, 0, 0]]), np.array([0.5, 0.5]))
    b = make_beams(p.pos, p.radius, p.mass, p.inertia, p.quat, mat, 1.6, edges=np.array([[0, 1]]))
    b.intact[0] = 0
    sim = Simulation(p, b, mat, dt=0.01, zeta_b=0.0)
    f = sim.P.force[1, 0]
    if rest_contact:
        assert f == 0.0 and sim.energies()[1] == 0.0
    else:
        assert f == pytest.approx(4 / 3 * mat.E_star * 0.5 * (1 - l0) ** 1.5, rel=1e-12)
