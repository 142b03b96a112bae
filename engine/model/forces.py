"""The one force pass of a step (docs/model.md 3-5, 6.2 step 3), for the dynamics of a
realisation and for the deposition alike:

1. beams: per-beam forces, dashpot work and the breaking rule, block by block in parallel
   (:mod:`fraglab.engine.model.beam_block`), gathered per particle in increasing beam order (this
   sets every force and torque);
2. gravity -m g along z, where the :class:`Environment` has one (the deposition);
3. Hertz contacts of the unbonded touching pairs (:mod:`fraglab.engine.model.contacts`), serial, in
   pair-list order, which also give their elastic energy;
4. the box's walls, where the :class:`Environment` has them (:mod:`fraglab.engine.model.walls`).

Determinism: every sum runs in a fixed order, so a force pass gives the same bits whatever
the number of Numba threads.
"""

from __future__ import annotations

from typing import NamedTuple

from numba import njit, prange

from .beam_block import F_FJ, F_TI, F_TJ, block_scratch, book_block, evaluate_block, n_blocks
from .beam_law import FASTMATH
from .contacts import contact_pass
from .walls import wall_contacts


class Environment(NamedTuple):
    """What acts on the spheres besides beams and contacts."""

    box: float  # side L of the walls x = 0, L and y = 0, L and of the floor z = 0; 0: no walls
    g: float  # gravity along -z [m <d> / t0^2]; 0: none
    decay: float  # factor e^{-drag dt} on v and w at each step's first half kick; 1: no drag


#: the dynamics of a realisation: a free body, no gravity, no drag
FREE = Environment(box=0.0, g=0.0, decay=1.0)


@njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def beam_pass(P, B, prm, step):
    """Per-beam forces (into B.ft), dashpot work and the breaking rule, block by block in parallel
    (:mod:`fraglab.engine.model.beam_block`); returns the beams broken now."""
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
def gather(P, B):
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
def force_pass(P, B, C, prm, env, sinks, step):
    """Forces and torques at the current state (steps 1-4 above) into P.force and P.torque,
    the contacts' elastic energy into C.energy[0] and their dissipation into ``sinks``;
    returns the beams broken in this evaluation (marked at global step ``step``; step 0 is the
    initial state's evaluation, before any motion: the contacts' springs do not grow)."""
    nb = beam_pass(P, B, prm, step)
    gather(P, B)
    if env.g != 0.0:
        force = P.force
        mass = P.mass
        for p in range(force.shape[0]):
            force[p, 2] -= mass[p] * env.g
    C.energy[0] = contact_pass(P, B, C, prm, sinks, step > 0)
    if env.box > 0.0:
        wall_contacts(P, prm, env.box)
    return nb
