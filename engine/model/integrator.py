"""The one integrator: velocity Verlet over the states of :mod:`fraglab.engine.model.state`, with the
force pass of :mod:`fraglab.engine.model.forces` (docs/model.md 6.2), for the dynamics of a
realisation and the deposition alike.

One step:
  1. v += dt/2 F/m,  w += dt/2 T/I, then v, w *= e^{-drag dt} (the deposition's drag only)
  2. r += dt v,  q <- exp(dt w/2) (x) q  (exact rotation, renormalised); the pair list is
     rebuilt when a particle has moved more than skin/2 since its last build
  3. forces and torques at the new positions with the half-step v, w (the force pass), then
     the breaking rule on every intact beam; beams that reach f_b >= 1 are marked broken and
     take no part in the next force evaluation (their force of this step is the one just
     computed; docs/model.md 4)
  4. v += dt/2 F/m,  w += dt/2 T/I
  5. with fragment-frame damping on (the relaxation phase), the deformation velocities of
     every fragment decay (:mod:`fraglab.engine.model.relaxation`)
Spheres have an isotropic inertia tensor, so the world-frame rotation equation has no
gyroscopic term.

:func:`advance` runs the steps in one compiled loop; :class:`Stepper` is its host side: it owns
the pair list (reallocated when it outgrows its capacity), the counters and the energy ledger.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .forces import FREE, Environment, force_pass
from .neighbours import PairList, build_pairs, carry_shear, max_displacement_sq
from .relaxation import damp_fragment_frame, fragment_groups, no_groups
from .rigid import quat_to_rot, rotate_quat
from .state import SINK_RELAX, BeamState, PairState, ParticleState, StepParams, pair_state

STATUS_DONE, STATUS_OVERFLOW, STATUS_RELABEL = 0, 1, 2


@njit(cache=True, error_model="numpy")
def _half_kick(p, h, vel, omg, force, torque, mass, inertia):
    """Steps 1 and 4 for particle p: v += h F/m, w += h T/I (h = dt/2)."""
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
def _kick_drift(P, h, dt, decay):
    """Steps 1 and 2 fused in one pass: the half kick (times ``decay``), the drift r += dt v and
    the exact rotation of q (where the state integrates orientations: ``P.rot`` has rows)."""
    pos = P.pos
    vel = P.vel
    quat = P.quat
    omg = P.omg
    rot = P.rot
    force = P.force
    torque = P.torque
    mass = P.mass
    inertia = P.inertia
    orient = rot.shape[0] > 0
    for p in prange(pos.shape[0]):
        _half_kick(p, h, vel, omg, force, torque, mass, inertia)
        for k in range(3):
            vel[p, k] *= decay
            omg[p, k] *= decay
            pos[p, k] += dt * vel[p, k]
        if orient:
            rotate_quat(quat, p, omg[p, 0], omg[p, 1], omg[p, 2], dt)
            quat_to_rot(quat, rot, p)


@njit(cache=True, error_model="numpy")
def _refresh_pairs(P, C, prm):
    """Rebuild the pair list if a particle moved more than skin/2 since its last build, carrying
    the pairs' tangential histories where they have one; False if the list outgrew its capacity
    (then the old list is put back, for the caller to reallocate and rebuild)."""
    if max_displacement_sq(P.pos, C.pos_ref) <= prm.half_skin_sq:
        return True
    shear = C.shear.shape[0] > 0
    k = C.meta[0] if shear else 0  # the old list, kept where the pairs have a history
    old_i = C.pair_i[:k].copy()
    old_j = C.pair_j[:k].copy()
    old_beam = C.pair_beam[:k].copy()
    old_shear = C.shear[:k].copy()
    cnt = build_pairs(P.pos, prm.cutoff, C.nb_ptr, C.nb_other, C.nb_beam, C.pair_i, C.pair_j, C.pair_beam, C.pos_ref)
    if cnt > C.pair_i.size:
        C.pair_i[:k] = old_i
        C.pair_j[:k] = old_j
        C.pair_beam[:k] = old_beam
        C.shear[:k] = old_shear
        return False
    if shear:
        carry_shear(old_i, old_j, old_shear, C.pair_i, C.pair_j, C.shear, cnt)
    C.meta[0] = cnt
    C.meta[1] += 1
    return True


@njit(cache=True, error_model="numpy")
def advance(nsteps, resume, step0, P, B, C, G, prm, env, sinks):
    """Run up to ``nsteps`` steps starting at global step ``step0``.

    Returns (steps_done, status, broken_in_block, last_break_step).  status
    STATUS_OVERFLOW means the pair list outgrew its capacity after the drift of
    step ``step0 + steps_done``: the caller enlarges the list and calls again with
    ``resume = True``, which finishes that step without repeating the drift.
    With fragment-frame damping on (prm.relax_factor < 1, G from
    :func:`~fraglab.engine.model.relaxation.fragment_groups`), each step ends with
    :func:`~fraglab.engine.model.relaxation.damp_fragment_frame`; a step that breaks a beam returns
    STATUS_RELABEL before damping, so that the caller recomputes the fragments first.
    """
    h = 0.5 * prm.dt
    broken = 0
    last_break = -1
    for s in range(nsteps):
        step = step0 + s
        if not (resume and s == 0):
            _kick_drift(P, h, prm.dt, env.decay)
            if not _refresh_pairs(P, C, prm):
                return s, STATUS_OVERFLOW, broken, last_break
        nb = force_pass(P, B, C, prm, env, sinks, step + 1)
        if nb > 0:
            broken += nb
            last_break = step + 1
        _kick(P, h)
        if prm.relax_factor < 1.0:
            if nb > 0:
                return s + 1, STATUS_RELABEL, broken, last_break
            damp_fragment_frame(P, G, prm.relax_factor)
            for g in range(G.loss.size):
                sinks[SINK_RELAX] += G.loss[g]
    return nsteps, STATUS_DONE, broken, last_break


class Stepper:
    """Host side of :func:`advance`: the states P, B and ``prm``, the environment ``env``, the
    pair list (built here with the skin ``skin``), the step counter, the beams broken so far and
    the ledger ``sinks`` (:data:`~fraglab.engine.model.state.SINK_NORMAL` ...).  Evaluates the forces of
    the initial state at step 0."""

    def __init__(self, P: ParticleState, B: BeamState, prm: StepParams, skin: float, env: Environment = FREE):
        self.P, self.B, self.prm, self.env = P, B, prm, env
        self.pairs = PairList(P.pos.shape[0], B.i, B.j, prm.cutoff, skin, shear=prm.spring)
        self.pairs.build(P.pos)
        self._meta = np.array([self.pairs.n_pairs, 1], np.int64)
        self._energy = np.zeros(1)
        self.sinks = np.zeros(3)
        self.groups = no_groups()
        self.step = 0
        self.n_broken = int(B.intact.size - B.intact.sum())
        self.last_break = -1
        self._count_breaks(force_pass(P, B, self.pair_state(), prm, env, self.sinks, 0), 0)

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

    @property
    def contact_energy(self) -> float:
        """Elastic energy of the unbonded contacts at the last force pass (the current positions)."""
        return float(self._energy[0])

    def pair_state(self) -> PairState:
        return pair_state(self.pairs, self._meta, self._energy)

    def set_fragment_damping(self, gamma: float) -> None:
        """Damp deformation velocities in each fragment's rigid frame at rate ``gamma`` [1/t0]
        (0: off); see :mod:`fraglab.engine.model.relaxation`."""
        factor = math.exp(-float(gamma) * self.dt) if gamma > 0 else 1.0
        self.prm = self.prm._replace(relax_factor=factor)
        self._regroup()

    def _regroup(self):
        if self.prm.relax_factor < 1.0:
            self.groups = fragment_groups(self.P.pos.shape[0], self.B.i, self.B.j, self.B.intact)

    def _count_breaks(self, nb, last):
        if nb:
            self.n_broken += int(nb)
            self.last_break = max(self.last_break, int(last))

    def _advance(self, nsteps: int, resume: bool) -> tuple[int, int]:
        done, status, nb, last = advance(
            nsteps, resume, self.step, self.P, self.B, self.pair_state(), self.groups, self.prm, self.env, self.sinks
        )
        self._count_breaks(nb, last)
        if status == STATUS_RELABEL:
            self._regroup()
        return done, status

    def run(self, nsteps: int) -> int:
        """Advance ``nsteps`` steps; returns the number of beams broken meanwhile."""
        broken0 = self.n_broken
        left = int(nsteps)
        while left > 0:
            done, status = self._advance(left, False)
            self.step += done
            left -= done
            if status == STATUS_OVERFLOW:
                self.pairs.build(self.P.pos, self._meta[0])  # reallocates, keeps pos_ref consistent
                self._meta[0] = self.pairs.n_pairs
                self._meta[1] += 1
                self._advance(1, True)  # finishes this step
                self.step += 1
                left -= 1
        return self.n_broken - broken0
