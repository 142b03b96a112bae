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

Kernel interfaces are named tuples of arrays (:class:`ParticleState`, :class:`BeamState`,
:class:`PairState`, :class:`~fraglab.engine.relaxation.FragmentGroups`) and of scalars
(:class:`StepParams`).  Every dissipated or released energy is booked (``sinks`` and the
per-beam ``w_damp``, ``e_break``) for the energy budget of a realisation.

Determinism: beam forces are computed per beam (in parallel) into per-beam arrays
and gathered per particle in a fixed (beam index) order; contacts are summed
serially.  The result is bit-identical whatever the number of Numba threads.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .beam_block import (BLOCK, F_FJ, F_TI, F_TJ, N_CONST, N_FORCE, beam_energy, block_law, block_scratch,
                          blocked_constants, book_block, gather_block, n_blocks)
from .beams import FASTMATH, BeamArrays, incidence
from .hertz import hertz_energy, pair_contact
from .neighbours import PairList, build_pairs, max_displacement_sq
from .relaxation import damp_fragment_frame, fragment_groups, no_groups
from .rigid import quat_to_rot, rotate_quat
from .spec import ControlSpec

STATUS_DONE, STATUS_OVERFLOW, STATUS_RELABEL = 0, 1, 2


def cubes(x) -> np.ndarray:
    """``x ** 3`` element by element through libm's ``pow``, the same bits on every CPU:
    numpy's vectorised power (SVML on AVX-512 machines) differs in the last bit for a few
    radii, which changed the particle masses, and so the results, from one machine to
    another (the golden digests of tests/test_golden.py were not reproduced there)."""
    return np.fromiter((math.pow(v, 3.0) for v in np.asarray(x, np.float64).ravel()), np.float64,
                       count=np.size(x)).reshape(np.shape(x))


@dataclass
class Particles:
    """Struct of arrays for N spheres."""

    pos: np.ndarray       # (N, 3)
    vel: np.ndarray       # (N, 3)
    quat: np.ndarray      # (N, 4) w, x, y, z
    omega: np.ndarray     # (N, 3) world frame
    radius: np.ndarray    # (N,)
    mass: np.ndarray      # (N,)
    inertia: np.ndarray   # (N,) (2/5) m R^2

    @classmethod
    def at_rest(cls, pos, radius, rho=1.0):
        n = pos.shape[0]
        mass = rho * (4.0 / 3.0) * math.pi * cubes(radius)
        quat = np.zeros((n, 4))
        quat[:, 0] = 1.0
        return cls(pos=np.ascontiguousarray(pos, dtype=np.float64), vel=np.zeros((n, 3)), quat=quat,
                   omega=np.zeros((n, 3)), radius=np.asarray(radius, np.float64).copy(), mass=mass,
                   inertia=0.4 * mass * radius ** 2)

    @property
    def n(self) -> int:
        return int(self.radius.size)


class ParticleState(NamedTuple):
    """Particle arrays as the kernels see them (struct of arrays, N rows)."""

    pos: np.ndarray       # (N, 3)
    vel: np.ndarray       # (N, 3)
    quat: np.ndarray      # (N, 4) body -> world
    omg: np.ndarray       # (N, 3) world frame
    rot: np.ndarray       # (N, 9) R(quat), row-major, refreshed by every drift
    radius: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    force: np.ndarray     # (N, 3) total force of the last evaluation
    torque: np.ndarray    # (N, 3)


class BeamState(NamedTuple):
    """Beam arrays as the kernels see them (B rows; see :class:`BeamArrays`)."""

    i: np.ndarray
    j: np.ndarray
    l0: np.ndarray
    k_ax: np.ndarray
    k_b: np.ndarray
    k_t: np.ndarray
    c_ax: np.ndarray
    c_rot: np.ndarray
    bx_i: np.ndarray
    by_i: np.ndarray
    bx_j: np.ndarray
    by_j: np.ndarray
    intact: np.ndarray
    fj: np.ndarray          # (B, 3) scratch of beam_response: force on j (force on i is -fj)
    ti: np.ndarray          # (B, 3) scratch of beam_response: torque on i
    tj: np.ndarray          # (B, 3) scratch of beam_response: torque on j
    inc_ptr: np.ndarray     # CSR of the beams incident to each particle, increasing beam order
    inc_beam: np.ndarray
    break_step: np.ndarray  # int64, step at which the beam broke (-1: intact)
    break_mode: np.ndarray  # int8, 0 stretching / 1 bending dominated
    w_damp: np.ndarray      # energy dissipated by the beam's dashpots so far
    e_break: np.ndarray     # elastic energy the beam held when it broke
    blocked: np.ndarray     # the constants above in block-major order (beam_block.blocked_constants)
    ft: np.ndarray          # (B, 9) force on j, torques on i and on j of the last evaluation (beam_block.F_*)


class PairState(NamedTuple):
    """The Verlet pair list (:mod:`fraglab.engine.neighbours`) as the kernels see it."""

    pair_i: np.ndarray
    pair_j: np.ndarray
    pair_beam: np.ndarray   # beam joining the pair, or -1
    meta: np.ndarray        # int64 [number of pairs, rebuilds so far]
    pos_ref: np.ndarray
    nb_ptr: np.ndarray
    nb_other: np.ndarray
    nb_beam: np.ndarray


class StepParams(NamedTuple):
    """Scalar parameters of a step (units of docs/model.md 1)."""

    dt: float
    zeta_b: float            # beam dashpot damping ratio of the current phase
    eps_th: float
    theta_th: float
    e_star: float
    zeta_n: float
    gamma_t: float
    mu: float
    cutoff: float            # pair-list cutoff 2 R_max + skin
    half_skin_sq: float      # rebuild when a particle moved more than skin / 2
    relax_factor: float      # e^{-gamma_relax dt} of the fragment-frame damping; 1: off
    tension_only: bool
    breaking: bool
    rest_contact: bool


#: Entries of the ``sinks`` array: energy dissipated by contact normal damping, by
#: contact friction and by the fragment-frame damping of the relaxation phase.
SINK_NORMAL, SINK_FRICTION, SINK_RELAX = 0, 1, 2


@njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def _beam_pass(P, B, prm, step):
    """Per-beam forces (into B.ft), dashpot work and the breaking rule, block by block in parallel
    (:mod:`fraglab.engine.beam_block`); returns the beams broken now."""
    # Arrays are taken out of the named tuples before the prange loop, one per statement:
    # Numba 0.68 loses the writes of a parallel loop to an array reached through a tuple
    # attribute, or bound by a multiple assignment ``a, b = T.a, T.b`` (tests/test_energy_ledger.py fails without it).
    pos = P.pos
    rot = P.rot
    vel = P.vel
    omg = P.omg
    bi = B.i
    bj = B.j
    l0 = B.l0
    k_ax = B.k_ax
    k_b = B.k_b
    k_t = B.k_t
    c_ax = B.c_ax
    c_rot = B.c_rot
    bx_i = B.bx_i
    by_i = B.by_i
    bx_j = B.bx_j
    by_j = B.by_j
    intact = B.intact
    fj = B.fj
    ti = B.ti
    tj = B.tj
    w_damp = B.w_damp
    e_break = B.e_break
    break_step = B.break_step
    break_mode = B.break_mode
    zeta = prm.zeta_b
    dt = prm.dt
    breaking = prm.breaking
    eps_th = prm.eps_th
    theta_th = prm.theta_th
    tension_only = prm.tension_only
    K = B.blocked
    ft = B.ft
    nbroken = 0
    for blk in prange(n_blocks(bi.size)):
        S, O = block_scratch()
        b0 = blk * BLOCK
        n = min(BLOCK, bi.size - b0)
        gather_block(S, b0, n, intact, pos, rot, vel, omg, bi, bj)
        k0 = blk * N_CONST * BLOCK
        block_law(S, K[k0:k0 + N_CONST * BLOCK], O, zeta)
        nbroken += book_block(O, b0, n, step, dt, breaking, eps_th, theta_th, tension_only, pos, rot, vel, omg,
                              bi, bj, bx_i, by_i, bx_j, by_j, l0, k_ax, k_b, k_t, c_ax, c_rot, zeta, fj, ti, tj, ft,
                              w_damp, e_break, intact, break_step, break_mode)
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


@njit(cache=True, error_model="numpy", inline="always")
def touch_distance(r_sum, l0_b, rest_contact):
    """Distance below which an unbonded pair is a Hertz contact (docs/model.md 5.1, 5.5):
    R_i + R_j (``r_sum``), or with ``rest_contact`` min(R_i + R_j, l_0) for a pair whose beam
    broke (``l0_b``: its rest length, inf for a pair that never had a beam).  A pair joined by
    an intact beam is no contact at all (it interacts through its beam only): callers skip it
    first.  Scalar arguments only: an array argument of a helper called per pair costs a
    reference-count update per call where its branches keep Numba from pruning them."""
    if rest_contact and l0_b < r_sum:
        return l0_b
    return r_sum


@njit(cache=True, error_model="numpy")
def _contact_pass(pos, vel, omg, radius, mass, pair_i, pair_j, pair_beam, npairs, intact, l0, rest_contact,
                  e_star, zeta_n, gamma_t, mu, force, torque, sinks, dt):
    """Add Hertz contact forces of touching pairs with no intact beam (serial, fixed order);
    add the energy their damping and friction dissipate in this step to ``sinks``.

    With ``rest_contact`` a pair whose beam broke touches at min(R_i + R_j, l_0): the
    overlap it had in the stress-free reference state is not a contact (see
    MaterialSpec.rest_contact)."""
    w_n = 0.0
    w_t = 0.0
    for k in range(npairs):
        b = pair_beam[k]
        if b >= 0 and intact[b] != 0:
            continue                # bonded: the beam carries the interaction (docs/model.md 5.1)
        i = pair_i[k]
        j = pair_j[k]
        rs = touch_distance(radius[i] + radius[j], l0[b] if b >= 0 else math.inf, rest_contact)
        dx = pos[j, 0] - pos[i, 0]
        dy = pos[j, 1] - pos[i, 1]
        dz = pos[j, 2] - pos[i, 2]
        d2 = dx * dx + dy * dy + dz * dz
        if d2 >= rs * rs:
            continue
        dist = math.sqrt(d2)
        nx = dx / dist
        ny = dy / dist
        nz = dz / dist
        Ri = radius[i]
        Rj = radius[j]
        # v_c = v_j - v_i - (R_i w_i + R_j w_j) x n
        wx = Ri * omg[i, 0] + Rj * omg[j, 0]
        wy = Ri * omg[i, 1] + Rj * omg[j, 1]
        wz = Ri * omg[i, 2] + Rj * omg[j, 2]
        vcx = vel[j, 0] - vel[i, 0] - (wy * nz - wz * ny)
        vcy = vel[j, 1] - vel[i, 1] - (wz * nx - wx * nz)
        vcz = vel[j, 2] - vel[i, 2] - (wx * ny - wy * nx)
        r_eff = Ri * Rj / (Ri + Rj)
        m_eff = mass[i] * mass[j] / (mass[i] + mass[j])
        fx, fy, fz, ftx, fty, ftz, p_n, p_t = pair_contact(rs - dist, nx, ny, nz, vcx, vcy, vcz, r_eff, m_eff,
                                                           e_star, zeta_n, gamma_t, mu)
        w_n += p_n
        w_t += p_t
        force[j, 0] += fx
        force[j, 1] += fy
        force[j, 2] += fz
        force[i, 0] -= fx
        force[i, 1] -= fy
        force[i, 2] -= fz
        # torques -R n x F_t on both
        cx = ny * ftz - nz * fty
        cy = nz * ftx - nx * ftz
        cz = nx * fty - ny * ftx
        torque[i, 0] -= Ri * cx
        torque[i, 1] -= Ri * cy
        torque[i, 2] -= Ri * cz
        torque[j, 0] -= Rj * cx
        torque[j, 1] -= Rj * cy
        torque[j, 2] -= Rj * cz
    sinks[SINK_NORMAL] += dt * w_n
    sinks[SINK_FRICTION] += dt * w_t


@njit(cache=True, error_model="numpy")
def compute_forces(P, B, C, prm, sinks, step):
    """Forces and torques at the current state (beams, then contacts); returns the beams broken
    in this evaluation."""
    nb = _beam_pass(P, B, prm, step)
    _gather(P, B)
    _contact_pass(P.pos, P.vel, P.omg, P.radius, P.mass, C.pair_i, C.pair_j, C.pair_beam, C.meta[0],
                  B.intact, B.l0, prm.rest_contact, prm.e_star, prm.zeta_n, prm.gamma_t, prm.mu,
                  P.force, P.torque, sinks, prm.dt)
    return nb


@njit(cache=True, parallel=True, error_model="numpy")
def _kick(P, h):
    vel = P.vel
    omg = P.omg
    force = P.force
    torque = P.torque
    mass = P.mass
    inertia = P.inertia
    for p in prange(vel.shape[0]):
        a = h / mass[p]
        c = h / inertia[p]
        for k in range(3):
            vel[p, k] += a * force[p, k]
            omg[p, k] += c * torque[p, k]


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
        a = h / mass[p]
        c = h / inertia[p]
        for k in range(3):
            vel[p, k] += a * force[p, k]
            omg[p, k] += c * torque[p, k]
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
                cnt = build_pairs(P.pos, prm.cutoff, C.nb_ptr, C.nb_other, C.nb_beam, C.pair_i, C.pair_j,
                                  C.pair_beam, C.pos_ref)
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
    pos = P.pos
    vel = P.vel
    omg = P.omg
    mass = P.mass
    inertia = P.inertia
    radius = P.radius
    ek = 0.0
    for p in range(pos.shape[0]):
        ek += 0.5 * mass[p] * (vel[p, 0] ** 2 + vel[p, 1] ** 2 + vel[p, 2] ** 2)
        ek += 0.5 * inertia[p] * (omg[p, 0] ** 2 + omg[p, 1] ** 2 + omg[p, 2] ** 2)
    # fj, ti, tj serve as scratch: the forces of the last evaluation are in B.ft
    eb, fbmax = beam_energy(pos, P.rot, vel, omg, B.i, B.j, B.bx_i, B.by_i, B.bx_j, B.by_j, B.l0, B.k_ax, B.k_b,
                            B.k_t, B.c_ax, B.c_rot, B.blocked, B.intact, prm.eps_th, prm.theta_th, prm.tension_only,
                            B.fj, B.ti, B.tj)
    eh = 0.0
    for k in range(C.meta[0]):
        b = C.pair_beam[k]
        if b >= 0 and B.intact[b] != 0:
            continue                # bonded: the beam carries the interaction (docs/model.md 5.1)
        i = C.pair_i[k]
        j = C.pair_j[k]
        rs = touch_distance(radius[i] + radius[j], B.l0[b] if b >= 0 else math.inf, prm.rest_contact)
        d = math.sqrt((pos[j, 0] - pos[i, 0]) ** 2 + (pos[j, 1] - pos[i, 1]) ** 2 + (pos[j, 2] - pos[i, 2]) ** 2)
        xi = rs - d
        if xi > 0.0:
            eh += hertz_energy(xi, radius[i] * radius[j] / (radius[i] + radius[j]), prm.e_star)
    return ek, eb + eh, fbmax


class Simulation:
    """Host side of the step kernel: owns the state arrays and the pair list.

    Parameters
    ----------
    particles, beams : the struct-of-arrays state (modified in place).
    material : MaterialSpec (Hertz constants, breaking thresholds).
    dt : time step [t0]; zeta_b : beam damping ratio; skin : Verlet skin [<d>].
    breaking : evaluate the breaking rule (False for wave-speed and conservation tests).
    """

    def __init__(self, particles: Particles, beams: BeamArrays, material, dt=ControlSpec.dt,
                 zeta_b=ControlSpec.zeta_b, skin=ControlSpec.skin, breaking=True):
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
        self.P = ParticleState(particles.pos, particles.vel, particles.quat, particles.omega, self.rot,
                               particles.radius, particles.mass, particles.inertia, self.force, self.torque)
        self.B = BeamState(beams.i, beams.j, beams.l0, beams.k_ax, beams.k_b, beams.k_t, beams.c_ax, beams.c_rot,
                           beams.bx_i, beams.by_i, beams.bx_j, beams.by_j, beams.intact, np.zeros((nb, 3)),
                           np.zeros((nb, 3)), np.zeros((nb, 3)), inc_ptr, inc_beam, self.break_step,
                           self.break_mode, np.zeros(nb), np.zeros(nb), blocked_constants(beams),
                           np.zeros((nb, N_FORCE)))
        cutoff = 2.0 * float(particles.radius.max()) + skin
        self.pairs = PairList(n, beams.i, beams.j, cutoff, skin)
        self.pairs.build(particles.pos)
        self._meta = np.array([self.pairs.n_pairs, 1], np.int64)
        self.sinks = np.zeros(3)
        self.prm = StepParams(float(dt), float(zeta_b), material.eps_th, material.theta_th, material.E_star,
                              material.zeta_n, material.gamma_t, material.mu, cutoff, (0.5 * skin) ** 2, 1.0,
                              bool(material.tension_only), bool(breaking), bool(material.rest_contact))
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
        return PairState(pl.pair_i, pl.pair_j, pl.pair_beam, self._meta, pl.pos_ref, pl.nb_ptr, pl.nb_other,
                         pl.nb_beam)

    def _count_breaks(self, nb, last):
        if nb:
            self.n_broken += int(nb)
            self.last_break = max(self.last_break, int(last))

    def run(self, nsteps: int) -> int:
        """Advance ``nsteps`` steps; returns the number of beams broken meanwhile."""
        broken0 = self.n_broken
        left = int(nsteps)
        while left > 0:
            done, status, nb, last = advance(left, False, self.step, self.P, self.B, self._pair_state(),
                                             self.groups, self.prm, self.sinks)
            self.step += done
            left -= done
            self._count_breaks(nb, last)
            if status == STATUS_RELABEL:
                self._regroup()
            elif status == STATUS_OVERFLOW:
                self.pairs.build(self.p.pos)         # reallocates, keeps pos_ref consistent
                self._meta[0] = self.pairs.n_pairs
                self._meta[1] += 1
                self.step += 1                       # the resumed call finishes this step
                left -= 1
                _, status, nb, last = advance(1, True, self.step - 1, self.P, self.B, self._pair_state(),
                                              self.groups, self.prm, self.sinks)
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
        return (float(self.B.w_damp.sum()), float(self.sinks[SINK_NORMAL]), float(self.sinks[SINK_FRICTION]),
                float(self.sinks[SINK_RELAX]), float(self.B.e_break.sum()))

    def momentum(self):
        """Total linear momentum and angular momentum about the origin."""
        p = self.p
        lin = (p.mass[:, None] * p.vel).sum(axis=0)
        ang = (np.cross(p.pos, p.mass[:, None] * p.vel) + p.inertia[:, None] * p.omega).sum(axis=0)
        return lin, ang
