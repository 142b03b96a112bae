"""The Hertz-Mindlin tangential spring (MaterialSpec.friction = "spring", docs/model.md 5.4):
the force law against Mindlin's stiffness and Coulomb's cap, the energy it books, the
pair histories carried through the list's rebuilds, and the dynamics it gives."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from fraglab.engine.model import integrator
from fraglab.engine.model.beams import BeamArrays
from fraglab.engine.model.dynamics import Simulation
from fraglab.engine.model.hertz import _into_plane, spring_friction
from fraglab.engine.model.neighbours import SHEAR_COLUMNS, PairList, carry_shear
from fraglab.engine.model.state import Particles, step_params
from fraglab.engine.spec import MaterialSpec, RealisationSpec, SpecError

R_EFF, M_EFF, XI = 0.25, 0.26, 2e-3


def params(**material):
    return step_params(
        MaterialSpec(friction="spring", **material), dt=0.02, zeta_b=0.0, cutoff=1.2, skin=0.1, breaking=False
    )


def k_t(prm) -> float:
    """Mindlin (1949): k_t / k_n = 2 (1 - nu) / (2 - nu) for equal spheres, k_n = 2 E* sqrt(R_eff xi)."""
    nu = 0.25
    return 2 * (1 - nu) / (2 - nu) * 2 * prm.e_star * math.sqrt(R_EFF * XI)


def test_the_spring_sticks_with_mindlin_stiffness():
    """Below the cap F_t = -k_t xi_t with xi_t = n v dt after n steps at tangential speed v,
    U_t = k_t xi_t^2 / 2, and nothing is dissipated without a dashpot (zeta_n = 0)."""
    prm = params(zeta_n=0.0, mu=1.0)
    assert prm.kt_ratio == pytest.approx(1.5 / 1.75)
    shear = np.zeros((1, SHEAR_COLUMNS))
    v = 1e-4
    for step in range(1, 6):
        fx, fy, fz, p_t, u = spring_friction(shear, 0, (0.0, 0.0, 1.0), (v, 0.0, 0.0), 1.0, XI, R_EFF, M_EFF, prm)
        xi_t = step * v * prm.dt
        assert fx == pytest.approx(-k_t(prm) * xi_t, rel=1e-12) and fy == 0.0 and fz == 0.0
        assert u == pytest.approx(0.5 * k_t(prm) * xi_t**2, rel=1e-12)
        assert abs(p_t * prm.dt) < 1e-12 * u  # the trapezoid work is what the spring stored
    assert shear[0, 0] == pytest.approx(5 * v * prm.dt, rel=1e-12)


def test_the_dashpot_dissipates_c_t_v_squared():
    """With zeta_n > 0 the stuck spring adds -c_t v_t, c_t = 2 zeta_n sqrt(m_eff k_t); at a
    steady v_t the power lost is c_t |v_t|^2 (the spring's part of the work is stored)."""
    prm = params(zeta_n=0.1, mu=1.0)
    shear = np.zeros((1, SHEAR_COLUMNS))
    v = 1e-4
    for _ in range(3):
        fx, _, _, p_t, _ = spring_friction(shear, 0, (0.0, 0.0, 1.0), (v, 0.0, 0.0), 1.0, XI, R_EFF, M_EFF, prm)
    c_t = 2 * 0.1 * math.sqrt(M_EFF * k_t(prm))
    assert fx == pytest.approx(-k_t(prm) * 3 * v * prm.dt - c_t * v, rel=1e-12)
    assert p_t == pytest.approx(c_t * v * v, rel=1e-9)


def test_a_sliding_contact_holds_coulombs_force_and_books_mu_f_n_v():
    """Past the cap |F_t| = mu F_n, the spring stays at xi_t = mu F_n / k_t, and each step books
    the sliding work mu F_n v dt (Coulomb's force along the slip; the spring stores nothing)."""
    prm = params(zeta_n=0.0, mu=0.2)
    shear = np.zeros((1, SHEAR_COLUMNS))
    fn, v = 1e-4, 1e-3
    for _ in range(200):
        fx, _, _, p_t, _ = spring_friction(shear, 0, (0.0, 0.0, 1.0), (v, 0.0, 0.0), fn, XI, R_EFF, M_EFF, prm)
    kt = k_t(prm)
    assert fx == pytest.approx(-0.2 * fn, rel=1e-12)
    assert shear[0, 0] == pytest.approx(0.2 * fn / kt, rel=1e-12)
    assert p_t == pytest.approx(0.2 * fn * v, rel=1e-9)


def test_the_spring_turns_with_the_contact():
    """xi_t is turned into the plane normal to the current n with its length kept."""
    n = (math.sqrt(0.5), 0.0, math.sqrt(0.5))
    sx, sy, sz = _into_plane(1.0, 0.0, 0.0, *n)
    assert sx * n[0] + sy * n[1] + sz * n[2] == pytest.approx(0.0, abs=1e-15)
    assert math.sqrt(sx * sx + sy * sy + sz * sz) == pytest.approx(1.0, rel=1e-15)
    assert _into_plane(0.0, 0.0, 0.0, *n) == (0.0, 0.0, 0.0)


def test_histories_follow_their_pairs_through_a_rebuild():
    old_i, old_j = np.array([0, 0, 1, 3]), np.array([1, 2, 3, 4])
    old = np.arange(4 * SHEAR_COLUMNS, dtype=float).reshape(4, SHEAR_COLUMNS) + 1
    new_i, new_j = np.array([0, 1, 1, 2, 3]), np.array([2, 2, 3, 4, 4])
    new = np.full((6, SHEAR_COLUMNS), np.nan)
    carry_shear(old_i, old_j, old, new_i, new_j, new, 5)
    np.testing.assert_array_equal(new[0], old[1])  # (0, 2)
    np.testing.assert_array_equal(new[1], 0.0)  # (1, 2) is new
    np.testing.assert_array_equal(new[2], old[2])  # (1, 3)
    np.testing.assert_array_equal(new[3], 0.0)  # (2, 4) is new
    np.testing.assert_array_equal(new[4], old[3])  # (3, 4)
    assert np.isnan(new[5]).all()  # beyond n_new: untouched


def test_the_host_rebuild_carries_histories_across_a_reallocation():
    rng = np.random.default_rng(2)
    pos = rng.uniform(0, 4, (40, 3))
    empty = np.zeros(0, np.int64)
    pl = PairList(40, empty, empty, cutoff=1.2, skin=0.1, capacity=8, shear=True)
    n = pl.build(pos)
    pl.shear[:n, 0] = pl.pair_i[:n] * 100 + pl.pair_j[:n]  # a history that names its pair
    keep = {(int(i), int(j)) for i, j in zip(pl.pair_i[:n], pl.pair_j[:n], strict=True)}
    pl.cutoff = 1.5  # more pairs: a larger list
    with pytest.raises(ValueError, match="n_now"):
        pl.build(pos)  # which of its pairs hold histories must be said
    m = pl.build(pos, n)
    assert m > n
    for i, j, h in zip(pl.pair_i[:m], pl.pair_j[:m], pl.shear[:m, 0], strict=True):
        assert h == (i * 100 + j if (int(i), int(j)) in keep else 0.0)


def collide(friction: str, mu: float, steps=6000):
    mat = MaterialSpec(zeta_n=0.1, gamma_t=5.0, mu=mu, friction=friction)
    p = Particles.at_rest(np.array([[0.0, 0, 0], [1.01, 0.4, 0]]), np.array([0.5, 0.5]))
    p.vel[0, 0], p.vel[1, 0] = 0.05, -0.05
    sim = Simulation(p, BeamArrays.empty(), mat, dt=0.002, zeta_b=0.0, breaking=False)
    e0 = sum(sim.energies()[:2])
    sim.run(steps)
    return sim, p, e0


def cloud(steps=2500):
    """64 spheres of a jittered 4 x 4 x 4 lattice (spacing 1.6: no pair in the list yet)
    falling together: contacts form, stick, slide and open while the pair list is rebuilt
    and grows from 0 to more than 64 + 1.5 times its first size (a reallocation)."""
    rng = np.random.default_rng(5)
    g = np.stack(np.meshgrid(*[np.arange(4.0)] * 3, indexing="ij"), -1).reshape(-1, 3) * 1.6
    p = Particles.at_rest(g + rng.uniform(-0.05, 0.05, g.shape), rng.uniform(0.45, 0.55, len(g)))
    p.vel[:] = -0.05 * (p.pos - p.pos.mean(axis=0)) + rng.normal(0, 0.01, p.pos.shape)
    sim = Simulation(
        p, BeamArrays.empty(), MaterialSpec(zeta_n=0.1, mu=0.5, friction="spring"), dt=0.01, breaking=False
    )
    e0 = sum(sim.energies()[:2])
    sim.run(steps)
    return sim, p, e0


def test_a_list_that_outgrows_its_capacity_keeps_every_history(monkeypatch):
    """The same run with a list that must grow inside the kernel (put back, reallocated and
    rebuilt by the host, the step resumed) and with one that never does: the same bits."""
    sim, ref, e0 = cloud()
    assert sim.pair_rebuilds > 5 and np.abs(ref.omega).max() > 0
    assert abs(sum(sim.energies()[:2]) + sum(sim.ledger()) - e0) < 1e-3 * e0
    allocs: list[int] = []
    alloc = PairList._alloc
    monkeypatch.setattr(PairList, "_alloc", lambda self, cap, n: (allocs.append(cap), alloc(self, cap, n))[1])
    monkeypatch.setattr(integrator, "PairList", functools.partial(PairList, capacity=1))
    small, p, _ = cloud()
    assert len(allocs) >= 4 and allocs[-1] <= 8 * 64  # 1, the first build's, then grown during the run
    np.testing.assert_array_equal(p.pos, ref.pos)
    np.testing.assert_array_equal(p.omega, ref.omega)


def test_an_oblique_collision_closes_the_ledger():
    """Sticking, sliding and letting go: E(0) = E_kin + E_el + booked within 1e-3 (docs/model.md
    9.7), friction work booked, the spheres spun up by the tangential force."""
    sim, p, e0 = collide("spring", 0.5)
    assert np.linalg.norm(p.pos[1] - p.pos[0]) > 1.0  # apart again
    ek, el, _ = sim.energies()
    _, w_n, w_t, _, _ = sim.ledger()
    assert w_t > 0 and w_n > 0 and np.abs(p.omega).max() > 1e-4
    assert abs(ek + el + sum(sim.ledger()) - e0) < 1e-3 * e0


def test_the_initial_state_moves_no_spring():
    """The forces of the initial state (step 0) do not grow the springs of touching pairs."""
    mat = MaterialSpec(friction="spring", mu=0.5)
    p = Particles.at_rest(np.array([[0.0, 0, 0], [0.99, 0, 0]]), np.array([0.5, 0.5]))
    p.vel[1, 1] = 0.01  # sliding past each other
    sim = Simulation(p, BeamArrays.empty(), mat, dt=0.002, zeta_b=0.0, breaking=False)
    assert sim.n_pairs == 1 and not sim.pairs.shear[0, :4].any() and sum(sim.ledger()) == 0.0
    sim.run(1)
    assert sim.pairs.shear[0, 1] == pytest.approx(0.01 * 0.002, rel=1e-3)  # one step of v_t dt (not two)


def row(skin: float):
    """A sphere pressed onto a row of three and sliding along it: contacts close, stick,
    slide and open; ``skin`` sets how often the pair list is rebuilt."""
    pos = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [-0.5, 0.0, 0.985]])
    p = Particles.at_rest(pos, np.full(4, 0.5))
    p.vel[3] = (0.02, 0.0, -0.002)
    mat = MaterialSpec(friction="spring", mu=0.4, zeta_n=0.05)
    sim = Simulation(p, BeamArrays.empty(), mat, dt=0.005, skin=skin, breaking=False)
    e0 = sum(sim.energies()[:2])
    sim.run(4000)
    return sim, p, e0


def test_the_history_survives_every_rebuild():
    """A list rebuilt every few steps (skin 0.004) and one never rebuilt (skin 2: every pair in
    it from the start) give the same motion to round-off: the springs' histories follow their
    pairs through the kernel's rebuilds (a lost or misplaced history changes F_t at once)."""
    often, a, e0 = row(0.004)
    never, b, _ = row(2.0)
    assert often.pair_rebuilds > 50 and never.pair_rebuilds == 1
    assert never.ledger()[2] > 0 and np.abs(b.omega).max() > 1e-4  # it slid and spun
    np.testing.assert_allclose(a.pos, b.pos, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.omega, b.omega, rtol=0, atol=1e-9 * np.abs(b.omega).max() + 1e-12)
    assert abs(sum(never.energies()[:2]) + sum(never.ledger()) - e0) < 1e-3 * e0


def test_without_friction_both_laws_are_the_same():
    """mu = 0: no tangential force in either law, the same trajectories to the bit."""
    _, a, _ = collide("spring", 0.0)
    _, b, _ = collide("viscous", 0.0)
    np.testing.assert_array_equal(a.pos, b.pos)
    np.testing.assert_array_equal(a.vel, b.vel)
    assert np.abs(a.omega).max() == 0.0


def test_the_friction_law_is_part_of_the_spec():
    spec = RealisationSpec()
    assert spec.material.friction == "viscous"
    assert "friction" not in spec.canonical_json()  # keys stored before the field existed hold
    spring = spec.replace(material={"friction": "spring"})
    assert '"friction":"spring"' in spring.canonical_json() and spring.spec_hash() != spec.spec_hash()
    with pytest.raises(SpecError, match="material.friction"):
        spec.replace(material={"friction": "sticky"})
