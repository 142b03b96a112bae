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

Determinism: beam forces are computed per beam (in parallel) into per-beam arrays
and gathered per particle in a fixed (beam index) order; contacts are summed
serially.  The result is bit-identical whatever the number of Numba threads.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from .beams import FASTMATH, BeamArrays, beam_response, breaking_index, incidence
from .hertz import hertz_energy, pair_contact
from .neighbours import PairList, build_pairs, max_displacement_sq
from .relaxation import damp_fragment_frame, fragment_groups
from .rigid import quat_to_rot, rotate_quat

STATUS_DONE, STATUS_OVERFLOW, STATUS_RELABEL = 0, 1, 2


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
        mass = rho * (4.0 / 3.0) * math.pi * radius ** 3
        quat = np.zeros((n, 4))
        quat[:, 0] = 1.0
        return cls(pos=np.ascontiguousarray(pos, dtype=np.float64), vel=np.zeros((n, 3)), quat=quat,
                   omega=np.zeros((n, 3)), radius=np.asarray(radius, np.float64).copy(), mass=mass,
                   inertia=0.4 * mass * radius ** 2)

    @property
    def n(self) -> int:
        return int(self.radius.size)


@njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def _beam_pass(pos, rot, vel, omg, bi, bj, l0, k_ax, k_b, k_t, c_ax, c_rot, bx_i, by_i, bx_j, by_j,
               intact, fj, ti, tj, zeta, eps_th, theta_th, tension_only, breaking, step,
               break_step, break_mode):
    """Per-beam forces and the breaking rule; returns the number of beams broken now."""
    nbroken = 0
    for b in prange(bi.size):
        if intact[b] == 0:
            for k in range(3):
                fj[b, k] = 0.0
                ti[b, k] = 0.0
                tj[b, k] = 0.0
            continue
        eps, th_i, th_j, _ = beam_response(b, bi[b], bj[b], pos, rot, vel, omg, bx_i, by_i, bx_j, by_j,
                                           l0, k_ax, k_b, k_t, c_ax, c_rot, zeta, fj, ti, tj)
        if breaking:
            fb, stretch_dom = breaking_index(eps, th_i, th_j, eps_th, theta_th, tension_only)
            if fb >= 1.0:
                intact[b] = 0
                break_step[b] = step
                break_mode[b] = 0 if stretch_dom else 1
                nbroken += 1
    return nbroken


@njit(cache=True, parallel=True, error_model="numpy")
def _gather(bi, bj, fj, ti, tj, inc_ptr, inc_beam, force, torque):
    """force[p], torque[p] = sum over incident beams, in increasing beam order."""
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
                fx += fj[b, 0]
                fy += fj[b, 1]
                fz += fj[b, 2]
                tx += tj[b, 0]
                ty += tj[b, 1]
                tz += tj[b, 2]
            else:
                fx -= fj[b, 0]
                fy -= fj[b, 1]
                fz -= fj[b, 2]
                tx += ti[b, 0]
                ty += ti[b, 1]
                tz += ti[b, 2]
        force[p, 0] = fx
        force[p, 1] = fy
        force[p, 2] = fz
        torque[p, 0] = tx
        torque[p, 1] = ty
        torque[p, 2] = tz


@njit(cache=True, error_model="numpy")
def _contact_pass(pos, vel, omg, radius, mass, pair_i, pair_j, pair_beam, npairs, intact, l0, rest_contact,
                  e_star, zeta_n, gamma_t, mu, force, torque):
    """Add Hertz contact forces of touching pairs with no intact beam (serial, fixed order).

    With ``rest_contact`` a pair whose beam broke touches at min(R_i + R_j, l_0): the
    overlap it had in the stress-free reference state is not a contact (see
    MaterialSpec.rest_contact)."""
    for k in range(npairs):
        b = pair_beam[k]
        if b >= 0 and intact[b] != 0:
            continue
        i = pair_i[k]
        j = pair_j[k]
        dx = pos[j, 0] - pos[i, 0]
        dy = pos[j, 1] - pos[i, 1]
        dz = pos[j, 2] - pos[i, 2]
        rs = radius[i] + radius[j]
        if rest_contact and b >= 0 and l0[b] < rs:
            rs = l0[b]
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
        fx, fy, fz, ftx, fty, ftz = pair_contact(rs - dist, nx, ny, nz, vcx, vcy, vcz, r_eff, m_eff,
                                                 e_star, zeta_n, gamma_t, mu)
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


@njit(cache=True, error_model="numpy")
def compute_forces(P, B, C, prm, iprm, step):
    """Forces and torques at the current state; returns beams broken in this evaluation.

    P = (pos, vel, quat, omg, rot, radius, mass, inertia, force, torque)
    B = (bi, bj, l0, k_ax, k_b, k_t, c_ax, c_rot, bx_i, by_i, bx_j, by_j, intact,
         fj, ti, tj, inc_ptr, inc_beam, break_step, break_mode)
    C = (pair_i, pair_j, pair_beam, npairs_box, pos_ref, nb_ptr, nb_other, nb_beam)
    prm = [dt, zeta_b, eps_th, theta_th, e_star, zeta_n, gamma_t, mu, cutoff, half_skin_sq,
           fragment-frame damping factor e^{-gamma dt} (1: off)]
    iprm = [tension_only, breaking, rest_contact]
    """
    pos, vel, quat, omg, rot, radius, mass, inertia, force, torque = P
    bi, bj, l0, k_ax, k_b, k_t, c_ax, c_rot, bx_i, by_i, bx_j, by_j, intact, fj, ti, tj, \
        inc_ptr, inc_beam, break_step, break_mode = B
    pair_i, pair_j, pair_beam, npairs_box, pos_ref, nb_ptr, nb_other, nb_beam = C
    nb = _beam_pass(pos, rot, vel, omg, bi, bj, l0, k_ax, k_b, k_t, c_ax, c_rot, bx_i, by_i, bx_j, by_j,
                    intact, fj, ti, tj, prm[1], prm[2], prm[3], iprm[0] != 0, iprm[1] != 0, step,
                    break_step, break_mode)
    _gather(bi, bj, fj, ti, tj, inc_ptr, inc_beam, force, torque)
    _contact_pass(pos, vel, omg, radius, mass, pair_i, pair_j, pair_beam, npairs_box[0], intact, l0,
                  iprm[2] != 0, prm[4], prm[5], prm[6], prm[7], force, torque)
    return nb


@njit(cache=True, parallel=True, error_model="numpy")
def _kick(vel, omg, force, torque, mass, inertia, h):
    for p in prange(vel.shape[0]):
        a = h / mass[p]
        c = h / inertia[p]
        for k in range(3):
            vel[p, k] += a * force[p, k]
            omg[p, k] += c * torque[p, k]


@njit(cache=True, parallel=True, error_model="numpy")
def _drift(pos, vel, quat, omg, rot, dt):
    for p in prange(pos.shape[0]):
        for k in range(3):
            pos[p, k] += dt * vel[p, k]
        rotate_quat(quat, p, omg[p, 0], omg[p, 1], omg[p, 2], dt)
        quat_to_rot(quat, rot, p)


@njit(cache=True, error_model="numpy")
def advance(nsteps, resume, step0, P, B, C, G, prm, iprm):
    """Run up to ``nsteps`` velocity-Verlet steps starting at global step ``step0``.

    Returns (steps_done, status, broken_in_block, last_break_step).  status
    STATUS_OVERFLOW means the pair list outgrew its capacity after the drift of
    step ``step0 + steps_done``: the caller enlarges the list and calls again with
    ``resume = True``, which finishes that step without repeating the drift.
    With fragment-frame damping on (prm[10] = e^{-gamma dt} < 1, G = (frag_ptr,
    frag_idx) from :func:`fragment_groups`), each step ends with
    :func:`damp_fragment_frame`; a step that breaks a beam returns STATUS_RELABEL
    before damping, so that the caller recomputes the fragments first.
    """
    pos, vel, quat, omg, rot, radius, mass, inertia, force, torque = P
    pair_i, pair_j, pair_beam, npairs_box, pos_ref, nb_ptr, nb_other, nb_beam = C
    dt = prm[0]
    h = 0.5 * dt
    broken = 0
    last_break = -1
    for s in range(nsteps):
        step = step0 + s
        if not (resume and s == 0):
            _kick(vel, omg, force, torque, mass, inertia, h)
            _drift(pos, vel, quat, omg, rot, dt)
            if max_displacement_sq(pos, pos_ref) > prm[9]:
                cnt = build_pairs(pos, prm[8], nb_ptr, nb_other, nb_beam, pair_i, pair_j, pair_beam, pos_ref)
                if cnt > pair_i.size:
                    return s, STATUS_OVERFLOW, broken, last_break
                npairs_box[0] = cnt
        nb = compute_forces(P, B, C, prm, iprm, step + 1)
        if nb > 0:
            broken += nb
            last_break = step + 1
        _kick(vel, omg, force, torque, mass, inertia, h)
        if prm[10] < 1.0:
            if nb > 0:
                return s + 1, STATUS_RELABEL, broken, last_break
            damp_fragment_frame(pos, vel, omg, mass, inertia, G[0], G[1], prm[10])
    return nsteps, STATUS_DONE, broken, last_break


@njit(cache=True, error_model="numpy")
def energies(P, B, C, prm, iprm):
    """(E_kin, E_el, max f_b over intact beams); E_el = beam + Hertz energies (docs/model.md 9.5)."""
    pos, vel, quat, omg, rot, radius, mass, inertia, force, torque = P
    bi, bj, l0, k_ax, k_b, k_t, c_ax, c_rot, bx_i, by_i, bx_j, by_j, intact, fj, ti, tj, \
        inc_ptr, inc_beam, break_step, break_mode = B
    pair_i, pair_j, pair_beam, npairs_box, pos_ref, nb_ptr, nb_other, nb_beam = C
    ek = 0.0
    for p in range(pos.shape[0]):
        ek += 0.5 * mass[p] * (vel[p, 0] ** 2 + vel[p, 1] ** 2 + vel[p, 2] ** 2)
        ek += 0.5 * inertia[p] * (omg[p, 0] ** 2 + omg[p, 1] ** 2 + omg[p, 2] ** 2)
    eb = 0.0
    fbmax = 0.0
    for b in range(bi.size):
        if intact[b] == 0:
            continue
        # fj, ti, tj serve as scratch here: they are already gathered into force/torque
        # and are recomputed at the next force evaluation.
        eps, th_i, th_j, U = beam_response(b, bi[b], bj[b], pos, rot, vel, omg, bx_i, by_i, bx_j, by_j,
                                           l0, k_ax, k_b, k_t, c_ax, c_rot, 0.0, fj, ti, tj)
        eb += U
        fb, _ = breaking_index(eps, th_i, th_j, prm[2], prm[3], iprm[0] != 0)
        if fb > fbmax:
            fbmax = fb
    eh = 0.0
    for k in range(npairs_box[0]):
        b = pair_beam[k]
        if b >= 0 and intact[b] != 0:
            continue
        i = pair_i[k]
        j = pair_j[k]
        d = math.sqrt((pos[j, 0] - pos[i, 0]) ** 2 + (pos[j, 1] - pos[i, 1]) ** 2 + (pos[j, 2] - pos[i, 2]) ** 2)
        rs = radius[i] + radius[j]
        if iprm[2] != 0 and b >= 0 and l0[b] < rs:
            rs = l0[b]
        xi = rs - d
        if xi > 0.0:
            eh += hertz_energy(xi, radius[i] * radius[j] / (radius[i] + radius[j]), prm[4])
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

    def __init__(self, particles: Particles, beams: BeamArrays, material, dt=0.02, zeta_b=0.02,
                 skin=0.15, breaking=True):
        self.p = particles
        self.b = beams
        n = particles.n
        self.rot = np.empty((n, 9))
        for q in range(n):
            quat_to_rot(particles.quat, self.rot, q)
        self.force = np.zeros((n, 3))
        self.torque = np.zeros((n, 3))
        nb = beams.n
        self.fj = np.zeros((nb, 3))
        self.ti = np.zeros((nb, 3))
        self.tj = np.zeros((nb, 3))
        self.inc_ptr, self.inc_beam = incidence(n, beams.i, beams.j)
        self.break_step = np.full(nb, -1, np.int64)
        self.break_mode = np.full(nb, -1, np.int8)
        cutoff = 2.0 * float(particles.radius.max()) + skin
        self.pairs = PairList(n, beams.i, beams.j, cutoff, skin)
        self.pairs.build(particles.pos)
        self._npairs = np.array([self.pairs.n_pairs], np.int64)
        self.prm = np.array([dt, zeta_b, material.eps_th, material.theta_th, material.E_star,
                             material.zeta_n, material.gamma_t, material.mu, cutoff,
                             (0.5 * skin) ** 2, 1.0])
        self.iprm = np.array([int(material.tension_only), int(breaking), int(material.rest_contact)], np.int64)
        self.step = 0
        self.n_broken = int(nb - beams.intact.sum())
        self.last_break = -1
        self._frag_gamma = 0.0
        self._groups = (np.zeros(1, np.int64), np.zeros(0, np.int64))
        self._compute_initial_forces()

    @property
    def dt(self) -> float:
        return float(self.prm[0])

    @property
    def t(self) -> float:
        return self.step * self.dt

    def set_damping(self, zeta_b: float) -> None:
        self.prm[1] = zeta_b

    def set_fragment_damping(self, gamma: float) -> None:
        """Damp deformation velocities in each fragment's rigid frame at rate ``gamma`` [1/t0]
        (0: off); see :mod:`fraglab.engine.relaxation`."""
        self._frag_gamma = float(gamma)
        self.prm[10] = math.exp(-self._frag_gamma * self.dt) if gamma > 0 else 1.0
        self._regroup()

    def _regroup(self):
        if self.prm[10] < 1.0:
            self._groups = fragment_groups(self.p.n, self.b.i, self.b.j, self.b.intact)

    def _tuples(self):
        p, b, pl = self.p, self.b, self.pairs
        P = (p.pos, p.vel, p.quat, p.omega, self.rot, p.radius, p.mass, p.inertia, self.force, self.torque)
        B = (b.i, b.j, b.l0, b.k_ax, b.k_b, b.k_t, b.c_ax, b.c_rot, b.bx_i, b.by_i, b.bx_j, b.by_j,
             b.intact, self.fj, self.ti, self.tj, self.inc_ptr, self.inc_beam, self.break_step,
             self.break_mode)
        C = (pl.pair_i, pl.pair_j, pl.pair_beam, self._npairs, pl.pos_ref, pl.nb_ptr, pl.nb_other, pl.nb_beam)
        return P, B, C

    def _compute_initial_forces(self):
        P, B, C = self._tuples()
        nb = compute_forces(P, B, C, self.prm, self.iprm, 0)
        self._count_breaks(nb, 0)

    def _count_breaks(self, nb, last):
        if nb:
            self.n_broken += int(nb)
            self.last_break = max(self.last_break, int(last))

    def run(self, nsteps: int) -> int:
        """Advance ``nsteps`` steps; returns the number of beams broken meanwhile."""
        broken0 = self.n_broken
        left = int(nsteps)
        while left > 0:
            P, B, C = self._tuples()
            done, status, nb, last = advance(left, False, self.step, P, B, C, self._groups, self.prm,
                                             self.iprm)
            self.step += done
            left -= done
            self._count_breaks(nb, last)
            if status == STATUS_RELABEL:
                self._regroup()
            elif status == STATUS_OVERFLOW:
                self.pairs.build(self.p.pos)         # reallocates, keeps pos_ref consistent
                self._npairs[0] = self.pairs.n_pairs
                self.step += 1                       # the resumed call finishes this step
                left -= 1
                P, B, C = self._tuples()
                _, status, nb, last = advance(1, True, self.step - 1, P, B, C, self._groups, self.prm,
                                              self.iprm)
                self._count_breaks(nb, last)
                if status == STATUS_RELABEL:
                    self._regroup()
        return self.n_broken - broken0

    def energies(self):
        """(E_kin, E_el, max f_b) of the current state."""
        P, B, C = self._tuples()
        return energies(P, B, C, self.prm, self.iprm)

    def momentum(self):
        """Total linear momentum and angular momentum about the origin."""
        p = self.p
        lin = (p.mass[:, None] * p.vel).sum(axis=0)
        ang = (np.cross(p.pos, p.mass[:, None] * p.vel) + p.inertia[:, None] * p.omega).sum(axis=0)
        return lin, ang
