"""The state of a simulation as its kernels see it (docs/model.md 1, 6).

Host-side struct of arrays (:class:`Particles`) and the named tuples every kernel takes,
built by keyword: :class:`ParticleState`, :class:`BeamState`, :class:`PairState` (the
Verlet pair list) and :class:`StepParams` (the scalars of a step).  The dynamics
(:mod:`fraglab.engine.dynamics`), the contact pass (:mod:`fraglab.engine.contacts`) and the
deposition (:mod:`fraglab.engine.packing`) share them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .cpu_target import libm_power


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
    rot: np.ndarray  # (N, 9) R(quat), row-major, refreshed by every drift
    radius: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    force: np.ndarray  # (N, 3) total force of the last evaluation
    torque: np.ndarray  # (N, 3)


class BeamState(NamedTuple):
    """Beam arrays as the kernels see them (B rows; built from :class:`~fraglab.engine.beams.BeamArrays`).
    The constants (rest lengths, stiffnesses, dashpots, body-frame axes) are held once, in
    block-major order (:func:`~fraglab.engine.beam_block.blocked_constants`)."""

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
    """The Verlet pair list (:mod:`fraglab.engine.neighbours`) as the kernels see it."""

    pair_i: np.ndarray
    pair_j: np.ndarray
    pair_beam: np.ndarray  # beam joining the pair, or -1
    meta: np.ndarray  # int64 [number of pairs, rebuilds so far]
    pos_ref: np.ndarray
    nb_ptr: np.ndarray
    nb_other: np.ndarray
    nb_beam: np.ndarray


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


#: Entries of the ``sinks`` array: energy dissipated by contact normal damping, by
#: contact friction and by the fragment-frame damping of the relaxation phase.
SINK_NORMAL, SINK_FRICTION, SINK_RELAX = 0, 1, 2
