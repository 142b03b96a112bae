"""The state of a simulation as its kernels see it (docs/model.md 1, 6).

Host-side struct of arrays (:class:`Particles`) and the named tuples every kernel takes:
:class:`ParticleState`, :class:`BeamState`, :class:`PairState` (the Verlet pair list) and
:class:`StepParams` (the scalars of a step).  They are built here and only here
(:func:`particle_state`, :func:`beam_state`, :func:`pair_state`, :func:`step_params`), for
the dynamics of a realisation and for the deposition alike; both then run the one
integrator of :mod:`fraglab.engine.model.integrator`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .beam_block import N_FORCE, blocked_constants
from .beams import BeamArrays, incidence
from .cpu_target import libm_power
from .rigid import quat_to_rot


@dataclass
class Particles:
    """Struct of arrays for N spheres."""

    pos: np.ndarray  # (N, 3)
    vel: np.ndarray  # (N, 3)
    quat: np.ndarray  # (N, 4) w, x, y, z
    omega: np.ndarray  # (N, 3) world frame
    radius: np.ndarray  # (N,)
    mass: np.ndarray  # (N,)
    inertia: np.ndarray  # (N,) (2/5) m R^2

    @classmethod
    def at_rest(cls, pos, radius, rho=1.0):
        n = pos.shape[0]
        mass = rho * (4.0 / 3.0) * math.pi * libm_power(radius, 3)
        quat = np.zeros((n, 4))
        quat[:, 0] = 1.0
        return cls(
            pos=np.ascontiguousarray(pos, dtype=np.float64),
            vel=np.zeros((n, 3)),
            quat=quat,
            omega=np.zeros((n, 3)),
            radius=np.asarray(radius, np.float64).copy(),
            mass=mass,
            inertia=0.4 * mass * radius**2,
        )

    @property
    def n(self) -> int:
        return int(self.radius.size)


class ParticleState(NamedTuple):
    """Particle arrays as the kernels see them (struct of arrays, N rows)."""

    pos: np.ndarray  # (N, 3)
    vel: np.ndarray  # (N, 3)
    quat: np.ndarray  # (N, 4) body -> world
    omg: np.ndarray  # (N, 3) world frame
    rot: np.ndarray  # (N, 9) R(quat), row-major, refreshed by every drift; (0, 9): orientations not integrated
    radius: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    force: np.ndarray  # (N, 3) total force of the last evaluation
    torque: np.ndarray  # (N, 3)
    contact_tally: np.ndarray  # (N, TALLY_COLUMNS) per-sphere contact ledger (TALLY_*), or (0, TALLY_COLUMNS): off


class BeamState(NamedTuple):
    """Beam arrays as the kernels see them (B rows; built from :class:`~fraglab.engine.model.beams.BeamArrays`).
    The constants (rest lengths, stiffnesses, dashpots, body-frame axes) are held once, in
    block-major order (:func:`~fraglab.engine.model.beam_block.blocked_constants`)."""

    i: np.ndarray
    j: np.ndarray
    intact: np.ndarray  # uint8, 1 while the beam holds
    blocked: np.ndarray  # the constants, block-major (beam_block.K_*)
    ft: np.ndarray  # (B, 9) force on j, torques on i and on j of the last evaluation (beam_block.F_*)
    inc_ptr: np.ndarray  # CSR of the beams incident to each particle, increasing beam order
    inc_beam: np.ndarray
    break_step: np.ndarray  # int64, step at which the beam broke (-1: intact)
    break_mode: np.ndarray  # int8, 0 stretching / 1 bending dominated
    w_damp: np.ndarray  # energy dissipated by the beam's dashpots so far
    e_break: np.ndarray  # elastic energy the beam held when it broke


class PairState(NamedTuple):
    """The Verlet pair list (:mod:`fraglab.engine.model.neighbours`) as the kernels see it."""

    pair_i: np.ndarray
    pair_j: np.ndarray
    pair_beam: np.ndarray  # beam joining the pair, or -1
    meta: np.ndarray  # int64 [number of pairs, rebuilds so far]
    pos_ref: np.ndarray
    nb_ptr: np.ndarray
    nb_other: np.ndarray
    nb_beam: np.ndarray
    energy: np.ndarray  # (1,) elastic energy of the touching unbonded pairs at the last force pass
    shear: np.ndarray  # (capacity, SHEAR_COLUMNS): each pair's tangential spring (neighbours); (0, ...): none


class StepParams(NamedTuple):
    """Scalar parameters of a step (units of docs/model.md 1)."""

    dt: float
    zeta_b: float  # beam dashpot damping ratio of the current phase
    eps_th: float
    theta_th: float
    e_star: float
    zeta_n: float
    gamma_t: float
    mu: float
    cutoff: float  # pair-list cutoff 2 R_max + skin
    half_skin_sq: float  # rebuild when a particle moved more than skin / 2
    relax_factor: float  # e^{-gamma_relax dt} of the fragment-frame damping; 1: off
    tension_only: bool
    breaking: bool
    rest_contact: bool
    spring: bool  # tangential spring with history (MaterialSpec.friction "spring"), else viscous-Coulomb
    kt_ratio: float  # k_t / k_n of the spring, 2 (1 - nu_p) / (2 - nu_p) (Mindlin 1949)


#: Columns of ``ParticleState.contact_tally`` (the diagnosis of docs/calibration.md, off in a
#: plain run): energy dissipated so far by the sphere's contacts' normal damping and friction
#: (half of each pair's), and its touching unbonded contacts and those sliding (|F_t| = mu F_n)
#: at the last force pass.
TALLY_NORMAL, TALLY_FRICTION, TALLY_TOUCHING, TALLY_SLIDING = 0, 1, 2, 3
TALLY_COLUMNS = 4

#: Entries of the ``sinks`` array: energy dissipated by contact normal damping, by
#: contact friction and by the fragment-frame damping of the relaxation phase.
SINK_NORMAL, SINK_FRICTION, SINK_RELAX = 0, 1, 2


def particle_state(part: Particles, tally: bool = False, orientations: bool = True) -> ParticleState:
    """The kernels' view of ``part`` (shared arrays), with R(q) and zeroed force and torque;
    ``tally``: keep the per-sphere contact ledger (``TALLY_*``); ``orientations``: integrate q
    (only beams read it: the deposition leaves it)."""
    n = part.n
    rot = np.empty((n if orientations else 0, 9))
    for q in range(rot.shape[0]):
        quat_to_rot(part.quat, rot, q)
    return ParticleState(
        pos=part.pos,
        vel=part.vel,
        quat=part.quat,
        omg=part.omega,
        rot=rot,
        radius=part.radius,
        mass=part.mass,
        inertia=part.inertia,
        force=np.zeros((n, 3)),
        torque=np.zeros((n, 3)),
        contact_tally=np.zeros((n if tally else 0, TALLY_COLUMNS)),
    )


def beam_state(beams: BeamArrays, n: int) -> BeamState:
    """The kernels' view of ``beams`` (``intact`` shared) for ``n`` particles."""
    nb = beams.n
    inc_ptr, inc_beam = incidence(n, beams.i, beams.j)
    return BeamState(
        i=beams.i,
        j=beams.j,
        intact=beams.intact,
        blocked=blocked_constants(beams),
        ft=np.zeros((nb, N_FORCE)),
        inc_ptr=inc_ptr,
        inc_beam=inc_beam,
        break_step=np.full(nb, -1, np.int64),
        break_mode=np.full(nb, -1, np.int8),
        w_damp=np.zeros(nb),
        e_break=np.zeros(nb),
    )


def pair_state(pairs, meta: np.ndarray, energy: np.ndarray) -> PairState:
    """The kernels' view of the pair list ``pairs`` (:class:`~fraglab.engine.model.neighbours.PairList`),
    with the counters ``meta`` [pairs, rebuilds] and the contact energy cell ``energy`` (1,) kept
    by its owner across reallocations of the list."""
    return PairState(
        pair_i=pairs.pair_i,
        pair_j=pairs.pair_j,
        pair_beam=pairs.pair_beam,
        meta=meta,
        pos_ref=pairs.pos_ref,
        nb_ptr=pairs.nb_ptr,
        nb_other=pairs.nb_other,
        nb_beam=pairs.nb_beam,
        energy=energy,
        shear=pairs.shear,
    )


def step_params(material, *, dt, zeta_b, cutoff, skin, breaking) -> StepParams:
    """The scalars of a step from a MaterialSpec (docs/model.md 3-5), the time step ``dt``, the
    beam damping ratio ``zeta_b``, the pair list's ``cutoff`` and ``skin``; the fragment-frame
    damping off."""
    return StepParams(
        dt=float(dt),
        zeta_b=float(zeta_b),
        eps_th=material.eps_th,
        theta_th=material.theta_th,
        e_star=material.E_star,
        zeta_n=material.zeta_n,
        gamma_t=material.gamma_t,
        mu=material.mu,
        cutoff=float(cutoff),
        half_skin_sq=(0.5 * skin) ** 2,
        relax_factor=1.0,
        tension_only=bool(material.tension_only),
        breaking=bool(breaking),
        rest_contact=bool(material.rest_contact),
        spring=material.friction == "spring",
        kt_ratio=2.0 * (1.0 - material.nu_p) / (2.0 - material.nu_p),
    )
