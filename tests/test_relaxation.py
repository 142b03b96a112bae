"""Fragment-frame damping of the relaxation phase (fraglab.engine.model.relaxation, docs/model.md 9.4)."""

import math

import numpy as np
import pytest
from fraglab.engine.model.beams import make_beams
from fraglab.engine.model.dynamics import Simulation
from fraglab.engine.model.relaxation import FragmentGroups, damp_fragment_frame, fragment_groups
from fraglab.engine.model.state import Particles, particle_state
from fraglab.engine.spec import MaterialSpec

from tests.test_integrator import block


def _fragment_momenta(p, members):
    m = p.mass[members]
    M = m.sum()
    R = (m[:, None] * p.pos[members]).sum(0) / M
    P = (m[:, None] * p.vel[members]).sum(0)
    L = (np.cross(p.pos[members] - R, m[:, None] * p.vel[members]) + p.inertia[members, None] * p.omega[members]).sum(0)
    return P, L


def test_fragment_groups_lists_multi_member_fragments_only():
    """Two bonded pairs and an isolated sphere: CSR of the two pairs, members sorted."""
    i = np.array([0, 3])
    j = np.array([2, 4])
    ptr, idx, _ = fragment_groups(5, i, j, np.ones(2, np.uint8))
    assert ptr.tolist() == [0, 2, 4]
    assert idx.tolist() == [0, 2, 3, 4]
    ptr, idx, _ = fragment_groups(5, i, j, np.array([0, 1], np.uint8))
    assert ptr.tolist() == [0, 2] and idx.tolist() == [3, 4]


def test_rigid_motion_is_untouched_and_deformation_scaled():
    """A velocity field that is exactly rigid (V + Omega x (r - R), omega = Omega) is a fixed
    point of the damping; an added deformation field is scaled by the factor exactly, because
    the rigid part is its mass-weighted projection (relaxation module, J Omega = L)."""
    rng = np.random.default_rng(5)
    pos = rng.uniform(0, 3, (20, 3))
    p = Particles.at_rest(pos, rng.uniform(0.45, 0.55, 20))
    V = np.array([0.1, -0.2, 0.05])
    W = np.array([0.03, 0.01, -0.02])
    R = (p.mass[:, None] * pos).sum(0) / p.mass.sum()
    p.vel[:] = V + np.cross(W, pos - R)
    p.omega[:] = W
    ptr, idx = np.array([0, 20]), np.arange(20)
    v0, w0 = p.vel.copy(), p.omega.copy()
    damp_fragment_frame(particle_state(p), FragmentGroups(ptr, idx, np.zeros(1)), 0.3)
    np.testing.assert_allclose(p.vel, v0, atol=1e-14)
    np.testing.assert_allclose(p.omega, w0, atol=1e-14)
    # deformation: project a random field, then check scaling of its non-rigid part
    dv = rng.normal(0, 1e-2, (20, 3))
    dw = rng.normal(0, 1e-2, (20, 3))
    p.vel[:] = v0 + dv
    p.omega[:] = w0 + dw
    P0, L0 = _fragment_momenta(p, idx)
    before_v, before_w = p.vel.copy(), p.omega.copy()
    damp_fragment_frame(particle_state(p), FragmentGroups(ptr, idx, np.zeros(1)), 0.3)
    P1, L1 = _fragment_momenta(p, idx)
    np.testing.assert_allclose(P1, P0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(L1, L0, rtol=0, atol=1e-14)
    # applying it again scales the remaining deformation part by 0.3 once more
    rig_v = (p.vel - 0.3 * before_v) / 0.7
    rig_w = (p.omega - 0.3 * before_w) / 0.7
    damp_fragment_frame(particle_state(p), FragmentGroups(ptr, idx, np.zeros(1)), 0.3)
    np.testing.assert_allclose(p.vel - rig_v, 0.3 * (0.3 * (before_v - rig_v)), atol=1e-13)
    np.testing.assert_allclose(p.omega - rig_w, 0.09 * (before_w - rig_w), atol=1e-13)


def dimer(stretch=1e-3, spin=0.0, drift=(0.0, 0.0, 0.0)):
    pos = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    p = Particles.at_rest(pos, np.array([0.5, 0.5]))
    b = make_beams(p.pos, p.radius, p.mass, p.inertia, p.quat, MaterialSpec(), 1.6, edges=np.array([[0, 1]]))
    p.pos[1, 0] += stretch
    p.vel[:] = np.asarray(drift)
    return p, b


def test_ringing_dimer_decays_at_gamma_over_two():
    """Axial ringing of a free bonded dimer, beam dashpots off: with fragment-frame damping the
    relative coordinate obeys x'' + gamma x' + omega^2 x = 0 (omega^2 = k_ax / m_ij), so the
    successive maxima of x decay as exp(-gamma t / 2) and are spaced by 2 pi / omega_d,
    omega_d = sqrt(omega^2 - gamma^2 / 4) (damped harmonic oscillator).  The centre-of-mass
    velocity is kept exactly."""
    gamma = 0.05
    p, b = dimer(drift=(0.01, -0.02, 0.003))
    sim = Simulation(p, b, MaterialSpec(), dt=0.01, zeta_b=0.0, breaking=False)
    sim.set_fragment_damping(gamma)
    m_ij = p.mass[0] * p.mass[1] / (p.mass.sum())
    omega = math.sqrt(b.k_ax[0] / m_ij)
    P0 = (p.mass[:, None] * p.vel).sum(0)
    t, x = [], []
    for _ in range(20000):
        sim.run(1)
        t.append(sim.t)
        x.append(np.linalg.norm(p.pos[1] - p.pos[0]) - b.l0[0])
    t, x = np.array(t), np.array(x)
    peaks = np.flatnonzero((x[1:-1] > x[:-2]) & (x[1:-1] >= x[2:]) & (x[1:-1] > 0)) + 1
    slope = np.polyfit(t[peaks], np.log(x[peaks]), 1)[0]
    assert slope == pytest.approx(-gamma / 2, rel=0.01)
    period = np.diff(t[peaks]).mean()
    assert period == pytest.approx(2 * math.pi / math.sqrt(omega**2 - gamma**2 / 4), rel=2e-3)
    np.testing.assert_allclose((p.mass[:, None] * p.vel).sum(0), P0, atol=1e-16)


def test_ringing_spinning_block_keeps_momenta_and_loses_deformation_energy():
    """A free bonded block that translates, spins and rings (random velocities, dashpots off):
    fragment-frame damping removes the elastic energy at rate ~ gamma while the total linear
    and angular momentum stay at their initial values to round-off, and the kinetic energy
    tends to that of the rigid motion, P^2 / 2M + L.J^-1.L / 2 at the final shape."""
    p, b, mat = block(seed=7, n=4)
    P0v = np.array([0.01, 0.0, -0.005])
    p.vel += P0v
    R = (p.mass[:, None] * p.pos).sum(0) / p.mass.sum()
    p.vel += np.cross([0.0, 0.0, 2e-3], p.pos - R)
    sim = Simulation(p, b, mat, dt=0.02, zeta_b=0.0, breaking=False)
    sim.run(200)
    lin0, ang0 = sim.momentum()
    el0 = sim.energies()[1]
    sim.set_fragment_damping(0.2)
    sim.run(3000)  # t = 60 t0: e^{-0.2 * 60} ~ 6e-6 for every under-damped mode
    lin, ang = sim.momentum()
    np.testing.assert_allclose(lin, lin0, rtol=0, atol=1e-13 * np.abs(lin0).max())
    np.testing.assert_allclose(ang, ang0, rtol=0, atol=1e-13 * np.abs(ang0).max() + 1e-16)
    ek, el, _ = sim.energies()
    assert el < 1e-4 * el0
    idx = np.arange(p.n)
    M = p.mass.sum()
    Pf, Lf = _fragment_momenta(p, idx)
    Rf = (p.mass[:, None] * p.pos).sum(0) / M
    d = p.pos - Rf
    J = (p.mass[:, None, None] * ((d**2).sum(1)[:, None, None] * np.eye(3) - d[:, :, None] * d[:, None, :])).sum(
        0
    ) + p.inertia.sum() * np.eye(3)
    e_rigid = Pf @ Pf / (2 * M) + 0.5 * Lf @ np.linalg.solve(J, Lf)
    assert ek == pytest.approx(e_rigid, rel=1e-6)


def test_breaking_in_the_relaxation_phase_regroups():
    """A beam broken while the damping is on splits the fragment: the groups are recomputed,
    so the two halves are damped as two fragments (their momenta are kept separately)."""
    p, b = dimer(stretch=0.0)
    p.vel[1] = [1e-2, 0.0, 0.0]  # pulls the dimer apart: strain crosses eps_th quickly
    sim = Simulation(p, b, MaterialSpec(), dt=0.01, zeta_b=0.0, breaking=True)
    sim.set_fragment_damping(0.5)
    sim.run(2000)
    assert b.intact[0] == 0
    assert sim.groups.ptr.size == 1  # no multi-member fragment is left
    # after the break each sphere moves freely: its momentum no longer changes
    v = p.vel.copy()
    sim.run(100)
    np.testing.assert_array_equal(p.vel, v)
