"""Equations of motion of the bonded packing: forces, breaking and velocity Verlet (docs/model.md 4-6).

One step (docs/model.md 6.2, velocity Verlet with half-step velocities in the dashpots):
  1. v += dt/2 F/m,  w += dt/2 T/I
  2. r += dt v,  q <- exp(dt w/2) (x) q  (exact rotation, renormalised)
  3. forces and torques at the new positions with the half-step v, w
     (beams with dashpots, Hertz contacts of unbonded pairs), then the breaking
     rule on every intact beam; beams that reach f_b >= 1 are marked broken and
     take no part in the next force evaluation (their force of this step is the
     one just computed; docs/model.md 4)
  4. v += dt/2 F/m,  w += dt/2 T/I
Spheres have an isotropic inertia tensor, so the world-frame rotation equation has
no gyroscopic term.

Kernel interfaces are named tuples of arrays (:mod:`fraglab.engine.state`: ``ParticleState``,
``BeamState``, ``PairState``; :class:`~fraglab.engine.relaxation.FragmentGroups`) and of scalars
(``StepParams``).  Every dissipated or released energy is booked (``sinks`` and the
per-beam ``w_damp``, ``e_break``) for the energy budget of a realisation.

Determinism: beam forces are computed per beam (in parallel) into per-beam arrays
and gathered per particle in a fixed (beam index) order; contacts are summed
serially (:mod:`fraglab.engine.contacts`).  The result is bit-identical whatever the number of Numba threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .beam_block import (
    F_FJ,
    F_TI,
    F_TJ,
    N_FORCE,
    beam_energy,
    block_scratch,
    blocked_constants,
    book_block,
    evaluate_block,
    n_blocks,
)
from .beam_law import FASTMATH
from .beams import BeamArrays, incidence
from .contacts import contact_energy, contact_pass
from .neighbours import PairList, build_pairs, max_displacement_sq
from .relaxation import damp_fragment_frame, fragment_groups, no_groups
from .rigid import quat_to_rot, rotate_quat
from .spec import ControlSpec
from .state import SINK_FRICTION, SINK_NORMAL, SINK_RELAX, BeamState, PairState, Particles, ParticleState, StepParams

STATUS_DONE, STATUS_OVERFLOW, STATUS_RELABEL = 0, 1, 2


@njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def _beam_pass(P, B, prm, step):
    """Per-beam forces (into B.ft), dashpot work and the breaking rule, block by block in parallel
    (:mod:`fraglab.engine.beam_block`); returns the beams broken now."""
    # Numba 0.68 loses the writes of a parallel loop to an array reached through a tuple
    # attribute in the loop's body (tests/test_energy_ledger.py fails then); the functions it
    # calls (evaluate_block, book_block) take the named tuples themselves.
    zeta = prm.zeta_b
    nbroken = 0
    nblk = n_blocks(B.i.size)
    for blk in prange(nblk):
        S, O = block_scratch()
        b0, n, K = evaluate_block(S, O, blk, P, B, zeta)
        nbroken += book_block(S, K, O, b0, n, step, prm, B)
    return nbroken


@njit(cache=True, parallel=True, error_model="numpy")
def _gather(P, B):
    """force[p], torque[p] = sum over incident beams, in increasing beam order."""
    force = P.force
    torque = P.torque
    bj = B.j
    ft = B.ft
    inc_ptr = B.inc_ptr
    inc_beam = B.inc_beam
    for p in prange(force.shape[0]):
        fx = 0.0
        fy = 0.0
        fz = 0.0
        tx = 0.0
        ty = 0.0
        tz = 0.0
        for k in range(inc_ptr[p], inc_ptr[p + 1]):
            b = inc_beam[k]
            if bj[b] == p:
                fx += ft[b, F_FJ]
                fy += ft[b, F_FJ + 1]
                fz += ft[b, F_FJ + 2]
                tx += ft[b, F_TJ]
                ty += ft[b, F_TJ + 1]
                tz += ft[b, F_TJ + 2]
            else:
                fx -= ft[b, F_FJ]
                fy -= ft[b, F_FJ + 1]
                fz -= ft[b, F_FJ + 2]
                tx += ft[b, F_TI]
                ty += ft[b, F_TI + 1]
                tz += ft[b, F_TI + 2]
        force[p, 0] = fx
        force[p, 1] = fy
        force[p, 2] = fz
        torque[p, 0] = tx
        torque[p, 1] = ty
        torque[p, 2] = tz


@njit(cache=True, error_model="numpy")
def compute_forces(P, B, C, prm, sinks, step):
    """Forces and torques at the current state (beams, then contacts); returns the beams broken
    in this evaluation."""
    nb = _beam_pass(P, B, prm, step)
    _gather(P, B)
    contact_pass(P, B, C, prm, sinks)
    return nb


@njit(cache=True, error_model="numpy")
def _half_kick(p, h, vel, omg, force, torque, mass, inertia):
    """Steps 1 and 4 of docs/model.md 6.2 for particle p: v += h F/m, w += h T/I (h = dt/2)."""
    a = h / mass[p]
    c = h / inertia[p]
    for k in range(3):
        vel[p, k] += a * force[p, k]
        omg[p, k] += c * torque[p, k]


@njit(cache=True, parallel=True, error_model="numpy")
def _kick(P, h):
    vel = P.vel
    omg = P.omg
    force = P.force
    torque = P.torque
    mass = P.mass
    inertia = P.inertia
    for p in prange(vel.shape[0]):
        _half_kick(p, h, vel, omg, force, torque, mass, inertia)


@njit(cache=True, parallel=True, error_model="numpy")
def _kick_drift(P, h, dt):
    """Half kick, then the drift r += dt v and the exact rotation of q, fused in one pass."""
    pos = P.pos
    vel = P.vel
    quat = P.quat
    omg = P.omg
    rot = P.rot
    force = P.force
    torque = P.torque
    mass = P.mass
    inertia = P.inertia
    for p in prange(pos.shape[0]):
        _half_kick(p, h, vel, omg, force, torque, mass, inertia)
        for k in range(3):
            pos[p, k] += dt * vel[p, k]
        rotate_quat(quat, p, omg[p, 0], omg[p, 1], omg[p, 2], dt)
        quat_to_rot(quat, rot, p)


@njit(cache=True, error_model="numpy")
def advance(nsteps, resume, step0, P, B, C, G, prm, sinks):
    """Run up to ``nsteps`` velocity-Verlet steps starting at global step ``step0``.

    Returns (steps_done, status, broken_in_block, last_break_step).  status
    STATUS_OVERFLOW means the pair list outgrew its capacity after the drift of
    step ``step0 + steps_done``: the caller enlarges the list and calls again with
    ``resume = True``, which finishes that step without repeating the drift.
    With fragment-frame damping on (prm.relax_factor < 1, G from
    :func:`fragment_groups`), each step ends with :func:`damp_fragment_frame`; a step
    that breaks a beam returns STATUS_RELABEL before damping, so that the caller
    recomputes the fragments first.
    """
    h = 0.5 * prm.dt
    broken = 0
    last_break = -1
    for s in range(nsteps):
        step = step0 + s
        if not (resume and s == 0):
            _kick_drift(P, h, prm.dt)
            if max_displacement_sq(P.pos, C.pos_ref) > prm.half_skin_sq:
                cnt = build_pairs(
                    P.pos, prm.cutoff, C.nb_ptr, C.nb_other, C.nb_beam, C.pair_i, C.pair_j, C.pair_beam, C.pos_ref
                )
                if cnt > C.pair_i.size:
                    return s, STATUS_OVERFLOW, broken, last_break
                C.meta[0] = cnt
                C.meta[1] += 1
        nb = compute_forces(P, B, C, prm, sinks, step + 1)
        if nb > 0:
            broken += nb
            last_break = step + 1
        _kick(P, h)
        if prm.relax_factor < 1.0:
            if nb > 0:
                return s + 1, STATUS_RELABEL, broken, last_break
            damp_fragment_frame(P.pos, P.vel, P.omg, P.mass, P.inertia, G.ptr, G.idx, prm.relax_factor, G.loss)
            for g in range(G.loss.size):
                sinks[SINK_RELAX] += G.loss[g]
    return nsteps, STATUS_DONE, broken, last_break


@njit(cache=True, error_model="numpy")
def energies(P, B, C, prm):
    """(E_kin, E_el, max f_b over intact beams); E_el = beam + Hertz energies (docs/model.md 9.5)."""
    vel = P.vel
    omg = P.omg
    mass = P.mass
    inertia = P.inertia
    ek = 0.0
    for p in range(vel.shape[0]):
        ek += 0.5 * mass[p] * (vel[p, 0] ** 2 + vel[p, 1] ** 2 + vel[p, 2] ** 2)
        ek += 0.5 * inertia[p] * (omg[p, 0] ** 2 + omg[p, 1] ** 2 + omg[p, 2] ** 2)
    eb, fbmax = beam_energy(P, B, prm)
    return ek, eb + contact_energy(P, B, C, prm), fbmax


class Simulation:
    """Host side of the step kernel: owns the state arrays and the pair list.

    Parameters
    ----------
    particles, beams : the struct-of-arrays state (modified in place).
    material : MaterialSpec (Hertz constants, breaking thresholds).
    dt : time step [t0]; zeta_b : beam damping ratio; skin : Verlet skin [<d>].
    breaking : evaluate the breaking rule (False for wave-speed and conservation tests).
    """

    def __init__(
        self,
        particles: Particles,
        beams: BeamArrays,
        material,
        dt=ControlSpec.dt,
        zeta_b=ControlSpec.zeta_b,
        skin=ControlSpec.skin,
        breaking=True,
    ):
        self.p = particles
        self.b = beams
        n = particles.n
        self.rot = np.empty((n, 9))
        for q in range(n):
            quat_to_rot(particles.quat, self.rot, q)
        self.force = np.zeros((n, 3))
        self.torque = np.zeros((n, 3))
        nb = beams.n
        inc_ptr, inc_beam = incidence(n, beams.i, beams.j)
        self.break_step = np.full(nb, -1, np.int64)
        self.break_mode = np.full(nb, -1, np.int8)
        self.P = ParticleState(
            pos=particles.pos,
            vel=particles.vel,
            quat=particles.quat,
            omg=particles.omega,
            rot=self.rot,
            radius=particles.radius,
            mass=particles.mass,
            inertia=particles.inertia,
            force=self.force,
            torque=self.torque,
        )
        self.B = BeamState(
            i=beams.i,
            j=beams.j,
            intact=beams.intact,
            blocked=blocked_constants(beams),
            ft=np.zeros((nb, N_FORCE)),
            inc_ptr=inc_ptr,
            inc_beam=inc_beam,
            break_step=self.break_step,
            break_mode=self.break_mode,
            w_damp=np.zeros(nb),
            e_break=np.zeros(nb),
        )
        cutoff = 2.0 * float(particles.radius.max()) + skin
        self.pairs = PairList(n, beams.i, beams.j, cutoff, skin)
        self.pairs.build(particles.pos)
        self._meta = np.array([self.pairs.n_pairs, 1], np.int64)
        self.sinks = np.zeros(3)
        self.prm = StepParams(
            dt=float(dt),
            zeta_b=float(zeta_b),
            eps_th=material.eps_th,
            theta_th=material.theta_th,
            e_star=material.E_star,
            zeta_n=material.zeta_n,
            gamma_t=material.gamma_t,
            mu=material.mu,
            cutoff=cutoff,
            half_skin_sq=(0.5 * skin) ** 2,
            relax_factor=1.0,
            tension_only=bool(material.tension_only),
            breaking=bool(breaking),
            rest_contact=bool(material.rest_contact),
        )
        self.groups = no_groups()
        self.step = 0
        self.n_broken = int(nb - beams.intact.sum())
        self.last_break = -1
        nb0 = compute_forces(self.P, self.B, self._pair_state(), self.prm, self.sinks, 0)
        self._count_breaks(nb0, 0)

    @property
    def dt(self) -> float:
        return self.prm.dt

    @property
    def t(self) -> float:
        return self.step * self.dt

    @property
    def n_pairs(self) -> int:
        return int(self._meta[0])

    @property
    def pair_rebuilds(self) -> int:
        return int(self._meta[1])

    def set_damping(self, zeta_b: float) -> None:
        self.prm = self.prm._replace(zeta_b=float(zeta_b))

    def set_fragment_damping(self, gamma: float) -> None:
        """Damp deformation velocities in each fragment's rigid frame at rate ``gamma`` [1/t0]
        (0: off); see :mod:`fraglab.engine.relaxation`."""
        factor = math.exp(-float(gamma) * self.dt) if gamma > 0 else 1.0
        self.prm = self.prm._replace(relax_factor=factor)
        self._regroup()

    def _regroup(self):
        if self.prm.relax_factor < 1.0:
            self.groups = fragment_groups(self.p.n, self.b.i, self.b.j, self.b.intact)

    def _pair_state(self) -> PairState:
        pl = self.pairs
        return PairState(
            pair_i=pl.pair_i,
            pair_j=pl.pair_j,
            pair_beam=pl.pair_beam,
            meta=self._meta,
            pos_ref=pl.pos_ref,
            nb_ptr=pl.nb_ptr,
            nb_other=pl.nb_other,
            nb_beam=pl.nb_beam,
        )

    def _count_breaks(self, nb, last):
        if nb:
            self.n_broken += int(nb)
            self.last_break = max(self.last_break, int(last))

    def run(self, nsteps: int) -> int:
        """Advance ``nsteps`` steps; returns the number of beams broken meanwhile."""
        broken0 = self.n_broken
        left = int(nsteps)
        while left > 0:
            done, status, nb, last = advance(
                left, False, self.step, self.P, self.B, self._pair_state(), self.groups, self.prm, self.sinks
            )
            self.step += done
            left -= done
            self._count_breaks(nb, last)
            if status == STATUS_RELABEL:
                self._regroup()
            elif status == STATUS_OVERFLOW:
                self.pairs.build(self.p.pos)  # reallocates, keeps pos_ref consistent
                self._meta[0] = self.pairs.n_pairs
                self._meta[1] += 1
                self.step += 1  # the resumed call finishes this step
                left -= 1
                _, status, nb, last = advance(
                    1, True, self.step - 1, self.P, self.B, self._pair_state(), self.groups, self.prm, self.sinks
                )
                self._count_breaks(nb, last)
                if status == STATUS_RELABEL:
                    self._regroup()
        return self.n_broken - broken0

    def energies(self):
        """(E_kin, E_el, max f_b) of the current state."""
        return energies(self.P, self.B, self._pair_state(), self.prm)

    def ledger(self):
        """Energy dissipated or released so far (docs/model.md 9.7, energy budget):
        (beam dashpots, contact normal damping, contact friction, fragment-frame damping,
        elastic energy of broken beams)."""
        return (
            float(self.B.w_damp.sum()),
            float(self.sinks[SINK_NORMAL]),
            float(self.sinks[SINK_FRICTION]),
            float(self.sinks[SINK_RELAX]),
            float(self.B.e_break.sum()),
        )

    def momentum(self):
        """Total linear momentum and angular momentum about the origin."""
        p = self.p
        lin = (p.mass[:, None] * p.vel).sum(axis=0)
        ang = (np.cross(p.pos, p.mass[:, None] * p.vel) + p.inertia[:, None] * p.omega).sum(axis=0)
        return lin, ang
