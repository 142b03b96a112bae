"""The beam law evaluated in blocks of beams, in a form the compiler vectorises (docs/model.md 3-4).

:func:`fraglab.engine.beams.beam_response` evaluates one beam with scattered loads and a
branch per angle, so a loop over it stays scalar.  Here the beams are taken ``BLOCK`` at a
time (beam b is lane b % BLOCK of block b // BLOCK):
  1. :func:`gather_block` copies the particle data of the block's beams into one contiguous
     scratch array: the chord d = r_j - r_i, the relative velocities and the rotation
     matrices R(q_i), R(q_j) (row ``k`` of lane ``l`` at ``k * BLOCK + l``);
  2. :func:`block_law` evaluates the beam law of ``beam_response``, the same arithmetic in
     the same order, over the lanes.  Every angle takes the small-angle series of
     ``beams._angle`` and nothing branches, so LLVM emits packed (SIMD) instructions.  A
     lane whose angles leave the series' range (|sin| >= 0.1 or cos <= 0) is flagged.  The
     beam constants (body-frame axes, stiffnesses, dashpots) are read from a block-major
     copy (:func:`blocked_constants`), at constant distances from the lane, so the
     vectoriser needs one alias check per array and no more;
  3. :func:`book_block` copies the forces and torques to one row of 9 per beam (what the
     per-particle gather reads), books the dashpot work, applies the breaking rule
     (docs/model.md 4) and evaluates the flagged lanes again with ``beam_response`` itself
     (the atan2 branch of ``beams._angle``).
A broken beam is a lane with zero force.  Each lane's result depends only on its own beam,
so results are the same whatever the number of threads, and equal to those of
``beam_response`` bit for bit (tests/test_beam_block.py).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .beams import FASTMATH, _transport, beam_response, breaking_index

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
    """The constant part of :class:`~fraglab.engine.beams.BeamArrays` in block-major order
    (rows K_*); lanes past the last beam hold an unloaded straight dummy beam."""
    nb = beams.n
    nblk = n_blocks(nb)
    cols = np.zeros((N_CONST, nblk * BLOCK))
    cols[[K_BXI, K_BXJ, K_BYI + 1, K_BYJ + 1, K_L0], nb:] = 1.0
    for row, v in ((K_BXI, beams.bx_i), (K_BYI, beams.by_i), (K_BXJ, beams.bx_j), (K_BYJ, beams.by_j)):
        cols[row:row + 3, :nb] = v.T
    for row, v in ((K_L0, beams.l0), (K_KAX, beams.k_ax), (K_KB, beams.k_b), (K_KT, beams.k_t),
                   (K_CAX, beams.c_ax), (K_CROT, beams.c_rot)):
        cols[row, :nb] = v
    return np.ascontiguousarray(cols.reshape(N_CONST, nblk, BLOCK).transpose(1, 0, 2)).reshape(-1)


@njit(cache=True)
def block_scratch():
    """Gathered data and per-lane results of one block: (N_IN * BLOCK,), (N_OUT * BLOCK,)."""
    return np.empty(N_IN * BLOCK), np.empty(N_OUT * BLOCK)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _asin_series(s):
    """asin(s) by the series of ``beams._angle`` (valid for |s| < 0.1, cos > 0)."""
    s2 = s * s
    return s * (1.0 + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * (5.0 / 112.0))))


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


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _series_end_angle(ax, ay, az, ex, ey, ez):
    """``beams._end_angle`` with the series for Theta and no branch on the angle's range:
    (Theta, theta vector, w = a x e, c = a.e, s = |w|)."""
    wx = ay * ez - az * ey
    wy = az * ex - ax * ez
    wz = ax * ey - ay * ex
    c = ax * ex + ay * ey + az * ez
    s = math.sqrt(wx * wx + wy * wy + wz * wz)
    th = _asin_series(s)
    f = -th / s if s > 1e-14 else 0.0
    return th, f * wx, f * wy, f * wz, wx, wy, wz, c, s


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _rotated(S, r_row, K, v_at, l):
    """R v for the rotation in rows r_row.. of S and the body-frame vector at K[v_at + k BLOCK]."""
    x = K[v_at + l]
    y = K[v_at + BLOCK + l]
    z = K[v_at + 2 * BLOCK + l]
    return (S[r_row * BLOCK + l] * x + S[(r_row + 1) * BLOCK + l] * y + S[(r_row + 2) * BLOCK + l] * z,
            S[(r_row + 3) * BLOCK + l] * x + S[(r_row + 4) * BLOCK + l] * y + S[(r_row + 5) * BLOCK + l] * z,
            S[(r_row + 6) * BLOCK + l] * x + S[(r_row + 7) * BLOCK + l] * y + S[(r_row + 8) * BLOCK + l] * z)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def block_law(S, K, O, zeta):
    """The beam law of ``beams.beam_response`` for every lane of a gathered block S, branch-free
    (module docstring) into the rows OUT_* of O; forces and torques are zero where the lane
    is not alive.  K: the block's slice of the block-major constants (a slice, so that every
    index is known non-negative and the loop vectorises)."""
    for l in range(BLOCK):
        alive = S[IN_ALIVE * BLOCK + l] != 0.0
        dx = S[IN_DX * BLOCK + l]
        dy = S[(IN_DX + 1) * BLOCK + l]
        dz = S[(IN_DX + 2) * BLOCK + l]
        ln = math.sqrt(dx * dx + dy * dy + dz * dz)
        inv = 1.0 / ln
        ex = dx * inv
        ey = dy * inv
        ez = dz * inv
        L0 = K[K_L0 * BLOCK + l]
        kb = K[K_KB * BLOCK + l]
        kt = K[K_KT * BLOCK + l]
        # end angles: Theta, theta = -Theta (a x e)/|a x e|, w = a x e, c = a.e
        aix, aiy, aiz = _rotated(S, IN_RI, K, K_BXI * BLOCK, l)
        th_i, tix, tiy, tiz, wix, wiy, wiz, ci, si = _series_end_angle(aix, aiy, aiz, ex, ey, ez)
        ajx, ajy, ajz = _rotated(S, IN_RJ, K, K_BXJ * BLOCK, l)
        th_j, tjx, tjy, tjz, wjx, wjy, wjz, cj, sj = _series_end_angle(ajx, ajy, ajz, ex, ey, ez)
        # twist: y axes carried onto the chord by the smallest rotation (beams._transport)
        yx, yy, yz = _rotated(S, IN_RI, K, K_BYI * BLOCK, l)
        pix, piy, piz = _transport(yx, yy, yz, wix, wiy, wiz, ci)
        yx, yy, yz = _rotated(S, IN_RJ, K, K_BYJ * BLOCK, l)
        pjx, pjy, pjz = _transport(yx, yy, yz, wjx, wjy, wjz, cj)
        crx = piy * pjz - piz * pjy
        cry = piz * pjx - pix * pjz
        crz = pix * pjy - piy * pjx
        sp = crx * ex + cry * ey + crz * ez
        cp = pix * pjx + piy * pjy + piz * pjz
        phi = _asin_series(sp)
        # axial force with dashpot, shear force balancing the end moments
        stretch = ln - L0
        dwx = S[IN_DWX * BLOCK + l]
        dwy = S[(IN_DWX + 1) * BLOCK + l]
        dwz = S[(IN_DWX + 2) * BLOCK + l]
        vn = S[IN_DVX * BLOCK + l] * ex + S[(IN_DVX + 1) * BLOCK + l] * ey + S[(IN_DVX + 2) * BLOCK + l] * ez
        kax = K[K_KAX * BLOCK + l]
        cax = zeta * K[K_CAX * BLOCK + l]
        fax = -kax * stretch - cax * vn
        sx = tix + tjx
        sy = tiy + tjy
        sz = tiz + tjz
        g = 6.0 * kb * inv
        O[(OUT_F + F_FJ) * BLOCK + l] = (fax * ex + g * (sy * ez - sz * ey)) if alive else 0.0
        O[(OUT_F + F_FJ + 1) * BLOCK + l] = (fax * ey + g * (sz * ex - sx * ez)) if alive else 0.0
        O[(OUT_F + F_FJ + 2) * BLOCK + l] = (fax * ez + g * (sx * ey - sy * ex)) if alive else 0.0
        cr = zeta * K[K_CROT * BLOCK + l]
        rwx = cr * dwx
        rwy = cr * dwy
        rwz = cr * dwz
        tq = kt * phi
        O[(OUT_F + F_TI) * BLOCK + l] = (-kb * (4.0 * tix + 2.0 * tjx) + tq * ex + rwx) if alive else 0.0
        O[(OUT_F + F_TI + 1) * BLOCK + l] = (-kb * (4.0 * tiy + 2.0 * tjy) + tq * ey + rwy) if alive else 0.0
        O[(OUT_F + F_TI + 2) * BLOCK + l] = (-kb * (4.0 * tiz + 2.0 * tjz) + tq * ez + rwz) if alive else 0.0
        O[(OUT_F + F_TJ) * BLOCK + l] = (-kb * (2.0 * tix + 4.0 * tjx) - tq * ex - rwx) if alive else 0.0
        O[(OUT_F + F_TJ + 1) * BLOCK + l] = (-kb * (2.0 * tiy + 4.0 * tjy) - tq * ey - rwy) if alive else 0.0
        O[(OUT_F + F_TJ + 2) * BLOCK + l] = (-kb * (2.0 * tiz + 4.0 * tjz) - tq * ez - rwz) if alive else 0.0
        O[OUT_U * BLOCK + l] = (0.5 * kax * stretch * stretch
                                + 2.0 * kb * (tix * tix + tiy * tiy + tiz * tiz + tix * tjx + tiy * tjy + tiz * tjz
                                              + tjx * tjx + tjy * tjy + tjz * tjz)
                                + 0.5 * kt * phi * phi)
        O[OUT_PDAMP * BLOCK + l] = cax * vn * vn + (rwx * dwx + rwy * dwy + rwz * dwz)
        O[OUT_EPS * BLOCK + l] = stretch / L0
        O[OUT_THI * BLOCK + l] = th_i
        O[OUT_THJ * BLOCK + l] = th_j
        ok = (ci > 0.0) & (si < 0.1) & (cj > 0.0) & (sj < 0.1) & (cp > 0.0) & (sp < 0.1) & (sp > -0.1)
        O[OUT_SERIES_OK * BLOCK + l] = 1.0 if ok else 0.0


@njit(cache=True, error_model="numpy")
def book_block(O, b0, n, step, dt, breaking, eps_th, theta_th, tension_only, pos, rot, vel, omg, bi, bj,
               bx_i, by_i, bx_j, by_j, l0, k_ax, k_b, k_t, c_ax, c_rot, zeta, fj, ti, tj, ft, w_damp, e_break,
               intact, break_step, break_mode):
    """Write the forces of an evaluated block to ft[b0:b0+n] (per-beam rows F_*), and book its
    intact beams (dashpot work, breaking rule); returns the beams broken now.  A lane outside
    the series' range is evaluated again by ``beam_response`` (into the scratch rows fj[b],
    ti[b], tj[b])."""
    nbroken = 0
    for l in range(n):
        b = b0 + l
        for k in range(N_FORCE):
            ft[b, k] = O[(OUT_F + k) * BLOCK + l]
        if intact[b] == 0:
            continue
        if O[OUT_SERIES_OK * BLOCK + l] != 0.0:
            eps = O[OUT_EPS * BLOCK + l]
            th_i = O[OUT_THI * BLOCK + l]
            th_j = O[OUT_THJ * BLOCK + l]
            U = O[OUT_U * BLOCK + l]
            p_damp = O[OUT_PDAMP * BLOCK + l]
        else:
            eps, th_i, th_j, U, p_damp = beam_response(b, bi[b], bj[b], pos, rot, vel, omg, bx_i, by_i, bx_j, by_j,
                                                       l0, k_ax, k_b, k_t, c_ax, c_rot, zeta, fj, ti, tj)
            for k in range(3):
                ft[b, F_FJ + k] = fj[b, k]
                ft[b, F_TI + k] = ti[b, k]
                ft[b, F_TJ + k] = tj[b, k]
        # inline, not a helper taking the arrays: that would cost reference counts per lane
        w_damp[b] += dt * p_damp
        if breaking:
            fb, stretch_dom = breaking_index(eps, th_i, th_j, eps_th, theta_th, tension_only)
            if fb >= 1.0:
                intact[b] = 0
                break_step[b] = step
                break_mode[b] = 0 if stretch_dom else 1
                e_break[b] = U
                nbroken += 1
    return nbroken


@njit(cache=True, error_model="numpy")
def beam_energy(pos, rot, vel, omg, bi, bj, bx_i, by_i, bx_j, by_j, l0, k_ax, k_b, k_t, c_ax, c_rot, K, intact,
                eps_th, theta_th, tension_only, fj, ti, tj):
    """(sum of U over intact beams, max f_b over intact beams), docs/model.md 3.6 and 4, block by
    block and summed in beam order; fj, ti, tj are scratch for the lanes outside the series'
    range."""
    S, O = block_scratch()
    eb = 0.0
    fbmax = 0.0
    nb = bi.size
    for blk in range(n_blocks(nb)):
        b0 = blk * BLOCK
        n = min(BLOCK, nb - b0)
        gather_block(S, b0, n, intact, pos, rot, vel, omg, bi, bj)
        k0 = blk * N_CONST * BLOCK
        block_law(S, K[k0:k0 + N_CONST * BLOCK], O, 0.0)
        for l in range(n):
            b = b0 + l
            if intact[b] == 0:
                continue
            if O[OUT_SERIES_OK * BLOCK + l] != 0.0:
                eps = O[OUT_EPS * BLOCK + l]
                th_i = O[OUT_THI * BLOCK + l]
                th_j = O[OUT_THJ * BLOCK + l]
                U = O[OUT_U * BLOCK + l]
            else:
                eps, th_i, th_j, U, _ = beam_response(b, bi[b], bj[b], pos, rot, vel, omg, bx_i, by_i, bx_j, by_j,
                                                      l0, k_ax, k_b, k_t, c_ax, c_rot, 0.0, fj, ti, tj)
            eb += U
            fb, _ = breaking_index(eps, th_i, th_j, eps_th, theta_th, tension_only)
            if fb > fbmax:
                fbmax = fb
    return eb, fbmax
