"""Energy ledger of the step kernel (docs/model.md 9.7): every joule that leaves the mechanical
energy is booked, so  E(0) = E_kin + E_el + W_dashpot + W_normal + W_friction + W_relax + E_broken
holds to the integration error (docs/model.md 6): O(dt^2) for the contacts and the
fragment-frame damping, O(zeta omega dt) for the beam dashpots (see the dashpot test)."""

import numpy as np
import pytest
from fraglab.engine.model.beams import BeamArrays, make_beams
from fraglab.engine.model.dynamics import Simulation
from fraglab.engine.model.state import Particles
from fraglab.engine.spec import MaterialSpec

from tests.test_integrator import block


def _closure(sim, e0):
    ek, el, _ = sim.energies()
    booked = sum(sim.ledger())
    return ek + el + booked - e0, booked


def test_damped_head_on_collision_books_the_lost_kinetic_energy():
    """Head-on Hertz collision with normal damping (zeta_n = 0.3), no friction: the kinetic energy
    lost by the pair, 1/2 m_eff v^2 (1 - e^2), equals the booked normal-damping work."""
    mat = MaterialSpec(zeta_n=0.3, gamma_t=0.0)
    p = Particles.at_rest(np.array([[0.0, 0, 0], [1.01, 0, 0]]), np.array([0.5, 0.5]))
    p.vel[0, 0], p.vel[1, 0] = 0.05, -0.05
    sim = Simulation(p, BeamArrays.empty(), mat, dt=0.002, zeta_b=0.0, breaking=False)
    e0 = sum(sim.energies()[:2])
    sim.run(40000)  # long after separation
    assert np.linalg.norm(p.pos[1] - p.pos[0]) > 1.0
    w_dash, w_n, w_t, w_relax, e_br = sim.ledger()
    ek = sim.energies()[0]
    assert e0 - ek > 0.05 * e0  # the collision was inelastic
    assert w_n == pytest.approx(e0 - ek, rel=1e-3)
    assert w_t == 0.0 and w_dash == 0.0 and w_relax == 0.0 and e_br == 0.0


def test_oblique_collision_with_friction_books_sliding_work():
    """An oblique collision with spin-free spheres slides: friction work -F_t.v_t > 0 is booked,
    and normal damping plus friction account for the lost energy (translation and rotation)."""
    mat = MaterialSpec(zeta_n=0.1, gamma_t=5.0, mu=0.5)
    p = Particles.at_rest(np.array([[0.0, 0, 0], [1.01, 0.4, 0]]), np.array([0.5, 0.5]))
    p.vel[0, 0], p.vel[1, 0] = 0.05, -0.05
    sim = Simulation(p, BeamArrays.empty(), mat, dt=0.002, zeta_b=0.0, breaking=False)
    e0 = sum(sim.energies()[:2])
    sim.run(40000)
    _, w_n, w_t, _, _ = sim.ledger()
    assert w_t > 0.0 and w_n > 0.0
    err, booked = _closure(sim, e0)
    assert abs(err) < 1e-3 * e0


def test_ringing_block_with_dashpots_closes_the_budget():
    """A bonded block ringing with beam dashpots (zeta_b = 0.1): E(0) - E(t) equals the booked
    dashpot work sum_b int (zeta c_ax v_n^2 + zeta c_rot |w_j - w_i|^2) dt.  The power is booked
    with the half-step velocity v_{n+1/2} that the dashpot force uses, while that force does the
    work F.(v_{n+1/2} + v_{n+3/2}) dt / 2 in velocity Verlet: the booking is first order, with
    a relative error ~ zeta omega dt (here ~ 1.6 % at dt = 0.02 for the stiffest modes, halving
    with dt).  The mechanical energy itself is the same at every dt (the dynamics is second order)."""
    errs, left = [], []
    for step in (0.02, 0.01):
        p, b, mat = block(seed=2, n=4)
        sim = Simulation(p, b, mat, dt=step, zeta_b=0.1, breaking=False)
        e0 = sum(sim.energies()[:2])
        sim.run(int(round(40.0 / step)))
        err, booked = _closure(sim, e0)
        assert booked > 0.5 * e0
        errs.append(err / e0)
        left.append(sum(sim.energies()[:2]) / e0)
    assert 0 < errs[0] < 0.02
    assert errs[0] / errs[1] == pytest.approx(2.0, rel=0.1)
    assert left[0] == pytest.approx(left[1], rel=1e-3)


def test_fragment_frame_damping_books_the_removed_energy():
    """With only the fragment-frame damping on, the booked W_relax equals the kinetic energy it
    removed (exactly (1 - f^2) K_def per step), so the budget closes to the Verlet error."""
    p, b, mat = block(seed=4, n=4)
    sim = Simulation(p, b, mat, dt=0.01, zeta_b=0.0, breaking=False)
    sim.set_fragment_damping(0.2)
    e0 = sum(sim.energies()[:2])
    sim.run(4000)
    err, booked = _closure(sim, e0)
    assert sim.ledger()[3] == pytest.approx(booked) and booked > 0.9 * e0
    assert abs(err) < 2e-3 * e0


def test_breaking_books_the_energy_of_the_broken_beam():
    """A dimer pulled apart: when its beam breaks, the elastic energy U it held leaves E_el at once
    and is booked as E_broken.  The force of the breaking step is still applied in the half kick
    after it (docs/model.md 4), pulling the spheres back: that unbooked work is
    -F_th v_rel dt / 2 with F_th = k_ax eps_th l_0, so the closure residual is that, no more."""
    pos = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    p = Particles.at_rest(pos, np.array([0.5, 0.5]))
    b = make_beams(p.pos, p.radius, p.mass, p.inertia, p.quat, MaterialSpec(), 1.6, edges=np.array([[0, 1]]))
    p.vel[1, 0] = 1e-2
    sim = Simulation(p, b, MaterialSpec(), dt=0.005, zeta_b=0.0, breaking=True)
    e0 = sum(sim.energies()[:2])
    sim.run(4000)
    assert b.intact[0] == 0
    e_br = sim.ledger()[4]
    # eps at the break is eps_th to within one step: U = 1/2 k_ax (eps_th l0)^2
    u_th = 0.5 * b.k_ax[0] * (2e-3 * b.l0[0]) ** 2
    assert e_br == pytest.approx(u_th, rel=0.02)
    err, _ = _closure(sim, e0)
    v_rel = p.vel[1, 0] - p.vel[0, 0]
    assert err == pytest.approx(-b.k_ax[0] * 2e-3 * b.l0[0] * v_rel * 0.005 / 2, rel=0.1)
