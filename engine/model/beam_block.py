"""The beam law evaluated in blocks of beams, in a form the compiler vectorises (docs/model.md 3-4).

The law itself is :func:`fraglab.engine.model.beam_law.beam_law`, written once; this module feeds
it.  The beams are taken ``BLOCK`` at a time (beam b is lane b % BLOCK of block b // BLOCK):
  1. :func:`gather_block` copies the particle data of the block's beams into one contiguous
     scratch array: the chord d = r_j - r_i, the relative velocities and the rotation
     matrices R(q_i), R(q_j) (row ``k`` of lane ``l`` at ``k * BLOCK + l``);
  2. :func:`block_law` evaluates the law over the lanes with the branch-free series angles
     (``beam_law.series_angle``), so LLVM emits packed (SIMD) instructions.  A lane whose
     angles leave the series' range (|sin| >= 0.1 or cos <= 0) is flagged.  The beam
     constants (body-frame axes, stiffnesses, dashpots) are held only here, block-major
     (:func:`blocked_constants`), at constant distances from the lane, so the vectoriser
     needs one alias check per array and no more;
  3. :func:`settle_lane` evaluates a flagged lane again with the exact angles
     (``beam_law.exact_angle``, atan2), and :func:`book_block` copies the forces and torques
     to one row of 9 per beam (what the per-particle gather reads), books the dashpot work
     and applies the breaking rule (docs/model.md 4); :func:`beam_energy` sums the energy.
A broken beam is a lane with zero force.  Each lane's result depends only on its own beam,
so results are the same whatever the number of threads (tests/test_beam_block.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .beam_law import FASTMATH, BeamConstants, beam_law, breaking_index, exact_angle, series_angle

BLOCK = 64

# rows of the block-major beam constants (docs/model.md 3.2-3.3), lane l of block k at
# (k * N_CONST + row) * BLOCK + l
K_BXI, K_BYI, K_BXJ, K_BYJ, K_L0, K_KAX, K_KB, K_KT, K_CAX, K_CROT, N_CONST = 0, 3, 6, 9, 12, 13, 14, 15, 16, 17, 18
# columns of the per-beam forces (B, N_FORCE): force on j (on i it is minus that), torques on i and on j
F_FJ, F_TI, F_TJ, N_FORCE = 0, 3, 6, 9
# rows of the gathered particle data: chord, relative velocity and spin, R(q_i), R(q_j)
# row-major, and 1 for an intact beam (0: broken, or a lane past the last beam)
IN_DX, IN_DVX, IN_DWX, IN_RI, IN_RJ, IN_ALIVE, N_IN = 0, 3, 6, 9, 18, 27, 28
# rows of the per-lane results: forces and torques (columns F_* of the per-beam forces), dashpot
# power, elastic energy, strain, end angles, and 1 where every angle is in the series' range
OUT_F, OUT_PDAMP, OUT_U, OUT_EPS, OUT_THI, OUT_THJ, OUT_SERIES_OK, N_OUT = 0, 9, 10, 11, 12, 13, 14, 15


@njit(cache=True)
def n_blocks(n_beams):
    """Blocks of BLOCK beams that hold ``n_beams``."""
    return (n_beams + BLOCK - 1) // BLOCK


def blocked_constants(beams) -> np.ndarray:
    """The constant part of :class:`~fraglab.engine.model.beams.BeamArrays` in block-major order
    (rows K_*); lanes past the last beam hold an unloaded straight dummy beam."""
    nb = beams.n
    nblk = n_blocks(nb)
    cols = np.zeros((N_CONST, nblk * BLOCK))
    cols[[K_BXI, K_BXJ, K_BYI + 1, K_BYJ + 1, K_L0], nb:] = 1.0
    for row, v in ((K_BXI, beams.bx_i), (K_BYI, beams.by_i), (K_BXJ, beams.bx_j), (K_BYJ, beams.by_j)):
        cols[row : row + 3, :nb] = v.T
    for row, v in (
        (K_L0, beams.l0),
        (K_KAX, beams.k_ax),
        (K_KB, beams.k_b),
        (K_KT, beams.k_t),
        (K_CAX, beams.c_ax),
        (K_CROT, beams.c_rot),
    ):
        cols[row, :nb] = v
    return np.ascontiguousarray(cols.reshape(N_CONST, nblk, BLOCK).transpose(1, 0, 2)).reshape(-1)


@njit(cache=True)
def block_scratch():
    """Gathered data and per-lane results of one block: (N_IN * BLOCK,), (N_OUT * BLOCK,)."""
    return np.empty(N_IN * BLOCK), np.empty(N_OUT * BLOCK)


@njit(cache=True, error_model="numpy")
def gather_block(S, b0, n, intact, pos, rot, vel, omg, bi, bj):
    """Fill lane l < n of S with the particle data of beam b0 + l.  A broken beam and the lanes
    l >= n get a dummy (unit chord along x, identity rotations, at rest, not alive)."""
    for l in range(BLOCK):
        b = b0 + l
        if l < n and intact[b] != 0:
            i = bi[b]
            j = bj[b]
            for k in range(3):
                S[(IN_DX + k) * BLOCK + l] = pos[j, k] - pos[i, k]
                S[(IN_DVX + k) * BLOCK + l] = vel[j, k] - vel[i, k]
                S[(IN_DWX + k) * BLOCK + l] = omg[j, k] - omg[i, k]
            for k in range(9):
                S[(IN_RI + k) * BLOCK + l] = rot[i, k]
                S[(IN_RJ + k) * BLOCK + l] = rot[j, k]
            S[IN_ALIVE * BLOCK + l] = 1.0
        else:
            for row in range(N_IN):
                S[row * BLOCK + l] = 0.0
            S[IN_DX * BLOCK + l] = 1.0
            for k in (0, 4, 8):
                S[(IN_RI + k) * BLOCK + l] = 1.0
                S[(IN_RJ + k) * BLOCK + l] = 1.0


@njit(cache=True, error_model="numpy", inline="always")
def rest_length(K, b):
    """l_0 of beam b from the block-major constants K."""
    return K[((b // BLOCK) * N_CONST + K_L0) * BLOCK + b % BLOCK]


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _rotated(S, r_row, K, v_row, l):
    """R v for the rotation in rows r_row.. of S and the body-frame vector in rows v_row.. of K."""
    x = K[v_row * BLOCK + l]
    y = K[(v_row + 1) * BLOCK + l]
    z = K[(v_row + 2) * BLOCK + l]
    return (
        S[r_row * BLOCK + l] * x + S[(r_row + 1) * BLOCK + l] * y + S[(r_row + 2) * BLOCK + l] * z,
        S[(r_row + 3) * BLOCK + l] * x + S[(r_row + 4) * BLOCK + l] * y + S[(r_row + 5) * BLOCK + l] * z,
        S[(r_row + 6) * BLOCK + l] * x + S[(r_row + 7) * BLOCK + l] * y + S[(r_row + 8) * BLOCK + l] * z,
    )


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _row3(A, row, l):
    return A[row * BLOCK + l], A[(row + 1) * BLOCK + l], A[(row + 2) * BLOCK + l]


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _eval_lane(S, K, O, l, zeta, angle):
    """:func:`~fraglab.engine.model.beam_law.beam_law` for lane l of the gathered block S with the
    constants K, into the rows OUT_* of O (zero forces where the lane is not alive)."""
    k = BeamConstants(
        K[K_L0 * BLOCK + l],
        K[K_KAX * BLOCK + l],
        K[K_KB * BLOCK + l],
        K[K_KT * BLOCK + l],
        K[K_CAX * BLOCK + l],
        K[K_CROT * BLOCK + l],
    )
    r = beam_law(
        _row3(S, IN_DX, l),
        _row3(S, IN_DVX, l),
        _row3(S, IN_DWX, l),
        _rotated(S, IN_RI, K, K_BXI, l),
        _rotated(S, IN_RJ, K, K_BXJ, l),
        _rotated(S, IN_RI, K, K_BYI, l),
        _rotated(S, IN_RJ, K, K_BYJ, l),
        k,
        zeta,
        angle,
    )
    alive = S[IN_ALIVE * BLOCK + l] != 0.0
    for c in range(3):
        O[(OUT_F + F_FJ + c) * BLOCK + l] = r.f_j[c] if alive else 0.0
        O[(OUT_F + F_TI + c) * BLOCK + l] = r.t_i[c] if alive else 0.0
        O[(OUT_F + F_TJ + c) * BLOCK + l] = r.t_j[c] if alive else 0.0
    O[OUT_U * BLOCK + l] = r.U
    O[OUT_PDAMP * BLOCK + l] = r.p_damp
    O[OUT_EPS * BLOCK + l] = r.eps
    O[OUT_THI * BLOCK + l] = r.theta_i
    O[OUT_THJ * BLOCK + l] = r.theta_j
    O[OUT_SERIES_OK * BLOCK + l] = 1.0 if r.in_series else 0.0


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def block_law(S, K, O, zeta):
    """The beam law for every lane of a gathered block S with the series angles, branch-free
    (module docstring), into the rows OUT_* of O.  K: the block's slice of the block-major
    constants (a slice, so that every index is known non-negative and the loop vectorises)."""
    for l in range(BLOCK):
        _eval_lane(S, K, O, l, zeta, series_angle)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def settle_lane(S, K, O, l, zeta):
    """Lane l of O evaluated again with the exact angles (``beam_law.exact_angle``), for a lane
    whose OUT_SERIES_OK flag is 0.  The callers test the flag themselves: a call in the lane
    loop is what costs (inlined here it made the booking three times slower)."""
    _eval_lane(S, K, O, l, zeta, exact_angle)


@njit(cache=True, error_model="numpy")
def evaluate_block(S, O, blk, P, B, zeta):
    """Gather block ``blk`` of the beams B at the particle state P into S and evaluate the law on
    all its lanes into O (:func:`block_law`); returns (b0, n, K): its first beam, its number of
    lanes and its constants."""
    b0 = blk * BLOCK
    n = min(BLOCK, B.i.size - b0)
    gather_block(S, b0, n, B.intact, P.pos, P.rot, P.vel, P.omg, B.i, B.j)
    k0 = blk * N_CONST * BLOCK
    K = B.blocked[k0 : k0 + N_CONST * BLOCK]
    block_law(S, K, O, zeta)
    return b0, n, K


@njit(cache=True, error_model="numpy")
def lane_breaking_index(O, l, prm):
    """(f_b, stretching dominates) of lane l of an evaluated block, docs/model.md 4."""
    return breaking_index(
        O[OUT_EPS * BLOCK + l],
        O[OUT_THI * BLOCK + l],
        O[OUT_THJ * BLOCK + l],
        prm.eps_th,
        prm.theta_th,
        prm.tension_only,
    )


@njit(cache=True, error_model="numpy")
def book_block(S, K, O, b0, n, step, prm, B):
    """Write the forces of an evaluated block to B.ft[b0:b0+n] (per-beam rows F_*), and book
    its intact beams (dashpot work, breaking rule, docs/model.md 4); returns the beams broken
    now.  S, K, O: the block's gathered data, constants and results (:func:`block_law`)."""
    # every array is taken out of B once: an attribute read inside the loop would cost a
    # reference-count update per lane
    ft = B.ft
    intact = B.intact
    w_damp = B.w_damp
    e_break = B.e_break
    break_step = B.break_step
    break_mode = B.break_mode
    zeta = prm.zeta_b
    dt = prm.dt
    nbroken = 0
    for l in range(n):
        b = b0 + l
        if intact[b] != 0 and O[OUT_SERIES_OK * BLOCK + l] == 0.0:
            settle_lane(S, K, O, l, zeta)
        for k in range(N_FORCE):
            ft[b, k] = O[(OUT_F + k) * BLOCK + l]
        if intact[b] == 0:
            continue
        w_damp[b] += dt * O[OUT_PDAMP * BLOCK + l]
        if prm.breaking:
            fb, stretch_dom = lane_breaking_index(O, l, prm)
            if fb >= 1.0:
                intact[b] = 0
                break_step[b] = step
                break_mode[b] = 0 if stretch_dom else 1
                e_break[b] = O[OUT_U * BLOCK + l]
                nbroken += 1
    return nbroken


@njit(cache=True, error_model="numpy")
def beam_energy(P, B, prm):
    """(sum of U over intact beams, max f_b over intact beams), docs/model.md 3.6 and 4, block by
    block and summed in beam order."""
    S, O = block_scratch()
    intact = B.intact
    eb = 0.0
    fbmax = 0.0
    for blk in range(n_blocks(intact.size)):
        b0, n, K = evaluate_block(S, O, blk, P, B, 0.0)
        for l in range(n):
            if intact[b0 + l] == 0:
                continue
            if O[OUT_SERIES_OK * BLOCK + l] == 0.0:
                settle_lane(S, K, O, l, 0.0)
            eb += O[OUT_U * BLOCK + l]
            fb, _ = lane_breaking_index(O, l, prm)
            if fb > fbmax:
                fbmax = fb
    return eb, fbmax
