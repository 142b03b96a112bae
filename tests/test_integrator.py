"""Velocity Verlet on an unbroken, undamped bonded block (docs/model.md 6.3 check)."""

import numpy as np
import pytest
from fraglab.engine.model.beams import BeamArrays, make_beams
from fraglab.engine.model.dynamics import Simulation
from fraglab.engine.model.state import Particles
from fraglab.engine.spec import MaterialSpec


def block(seed=1, n=6):
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(n), np.arange(n), np.arange(3), indexing="ij"), -1).reshape(-1, 3) * 1.0
    pos = g + rng.uniform(-0.05, 0.05, g.shape)
    p = Particles.at_rest(pos, rng.uniform(0.4875, 0.5125, len(pos)))
    mat = MaterialSpec()
    b = make_beams(p.pos, p.radius, p.mass, p.inertia, p.quat, mat, 1.6)
    p.vel[:] = rng.normal(0, 1e-3, (p.n, 3))
    p.omega[:] = rng.normal(0, 1e-3, (p.n, 3))
    return p, b, mat


def energy_error(dt, t_total=200.0, samples=100):
    p, b, mat = block()
    sim = Simulation(p, b, mat, dt=dt, zeta_b=0.0, breaking=False)
    e0 = sum(sim.energies()[:2])
    steps = int(round(t_total / dt))
    err = []
    for _ in range(samples):
        sim.run(steps // samples)
        ek, el, _ = sim.energies()
        err.append((ek + el - e0) / e0)
    return np.array(err), sim


def test_energy_error_scales_as_dt_squared_without_drift():
    """Velocity Verlet is second order: the largest relative energy error over 10^4 steps at
    dt = 0.02 t0 is below 1e-3 (docs/model.md 6.3: about 6e-4) and falls as dt^2 when dt is halved
    (ratio 4 within 25 %); the error oscillates without secular drift."""
    e1, _ = energy_error(0.02)
    e2, _ = energy_error(0.01)
    m1, m2 = np.abs(e1).max(), np.abs(e2).max()
    assert m1 < 1e-3
    assert 3.0 < m1 / m2 < 5.0
    # no drift: the mean error of the last fifth equals that of the first fifth within the amplitude
    k = len(e1) // 5
    assert abs(e1[-k:].mean() - e1[:k].mean()) < 0.5 * m1


def test_momentum_conserved_to_round_off():
    """Without external forces total linear and angular momentum are conserved to round-off
    (the shear force uses the current length, docs/model.md 3.4), with beam damping on as well."""
    p, b, mat = block(seed=3)
    sim = Simulation(p, b, mat, dt=0.02, zeta_b=0.5, breaking=False)
    lin0, ang0 = sim.momentum()
    sim.run(5000)
    lin, ang = sim.momentum()
    scale_l = np.abs(p.mass[:, None] * p.vel).sum()
    assert np.abs(lin - lin0).max() < 1e-12 * max(scale_l, 1e-3)
    assert np.abs(ang - ang0).max() < 1e-12 * np.abs(ang0).max() * 1e3


def test_free_rotation_is_exact():
    """A single sphere spinning freely keeps |q| = 1 and rotates by |w| t (exact exponential update)."""
    from fraglab.engine.model.rigid import rotations

    p = Particles.at_rest(np.zeros((1, 3)), np.array([0.5]))
    p.omega[0] = [0.0, 0.0, 0.3]

    sim = Simulation(p, BeamArrays.empty(), MaterialSpec(), dt=0.02, breaking=False)
    sim.run(1000)
    angle = 0.3 * 20.0
    R = rotations(p.quat).reshape(3, 3)
    assert np.linalg.norm(p.quat[0]) == pytest.approx(1.0, abs=1e-14)
    assert R[0, 0] == pytest.approx(np.cos(angle), abs=1e-10)
    assert R[1, 0] == pytest.approx(np.sin(angle), abs=1e-10)


def _deposition_stepper(pos, vel, L, g, decay, dt):
    from fraglab.engine.model.forces import Environment
    from fraglab.engine.model.integrator import Stepper
    from fraglab.engine.model.state import beam_state, particle_state, step_params

    p = Particles.at_rest(np.asarray(pos, float), np.full(len(pos), 0.5))
    p.vel[:] = vel
    prm = step_params(MaterialSpec(), dt=dt, zeta_b=0.0, cutoff=1.1, skin=0.1, breaking=False)
    env = Environment(box=L, g=g, decay=decay)
    return p, Stepper(particle_state(p), beam_state(BeamArrays.empty(), p.n), prm, 0.1, env)


def test_the_one_integrator_falls_freely_and_drags_exactly():
    """The deposition's forces and drag go through the same Verlet steps as the dynamics.
    A constant force is integrated exactly by velocity Verlet: z(t) = z0 + v0 t - g t^2 / 2,
    v(t) = v0 - g t (to round-off); the drag alone scales v by exactly decay^n after n steps."""
    dt, g, n = 0.01, 0.5, 400
    p, run = _deposition_stepper([[0.0, 0.0, 1000.0]], [[0.0, 0.0, 2.0]], 0.0, g, 1.0, dt)
    run.run(n)
    t = n * dt
    assert p.pos[0, 2] == pytest.approx(1000.0 + 2.0 * t - 0.5 * g * t * t, rel=1e-13)
    assert p.vel[0, 2] == pytest.approx(2.0 - g * t, rel=1e-12)
    decay = np.exp(-3.0 * dt)
    p, run = _deposition_stepper([[0.0, 0.0, 0.0]], [[1.0, -2.0, 0.5]], 0.0, 0.0, decay, dt)
    run.run(n)
    np.testing.assert_allclose(p.vel[0], np.array([1.0, -2.0, 0.5]) * decay**n, rtol=1e-12)


def test_a_sphere_at_rest_on_the_floor_carries_its_weight():
    """On the floor z = 0 of the box the Hertz wall contact (R_eff = R, m_eff = m) holds a sphere's
    weight m g at the static overlap (4/3) E* sqrt(R) xi^(3/2) = m g (docs/model.md 5.2, 2.2)."""
    mat = MaterialSpec()
    m = 4.0 / 3.0 * np.pi * 0.5**3
    g = 1e-4
    xi = (m * g / (4.0 / 3.0 * mat.E_star * np.sqrt(0.5))) ** (2.0 / 3.0)
    p, run = _deposition_stepper([[5.0, 5.0, 0.5 - xi]], [[0.0, 0.0, 0.0]], 10.0, g, 1.0, 0.01)
    assert run.P.force[0] == pytest.approx([0.0, 0.0, 0.0], abs=1e-12 * m * g)
    run.run(200)
    assert p.pos[0, 2] == pytest.approx(0.5 - xi, abs=1e-9)
