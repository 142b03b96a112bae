"""Beams on Delaunay edges and the co-rotational Euler-Bernoulli beam law (docs/model.md 3, 4).

Topology (docs/model.md 3.1): every distinct edge of the 3D Delaunay triangulation of
the centres (scipy.spatial.Delaunay) with rest length l_0 <= l_cut is a beam.
Cross section (docs/model.md 3.2, switchable by ``MaterialSpec.rb_rule``): r_b =
(R_i + R_j)/2 by default; A = pi r_b^2, I = pi r_b^4/4, J = 2 I.

Stiffnesses (docs/model.md 3.2, small-strain, with l_0):
  k_ax = E_b A / l_0,  k_b = E_b I / l_0,  k_t = G_b J / l_0.

Kinematics (docs/model.md 3.3): body-frame copies of the beam frame (x0, y0) are stored
for both ends; at time t, a_i = R(q_i) b_i^x, y_i = R(q_i) b_i^y.  With the chord
e = (r_j - r_i)/l:
  Theta_i = angle(a_i, e),  theta_i = Theta_i (e x a_i)/|e x a_i|,
  twist phi = atan2((y_i' x y_j').e, y_i'.y_j') with y' the y axes carried onto e by
  the smallest rotation,  eps = (l - l_0)/l_0.
Forces and torques (docs/model.md 3.4), F_j on j, F_i = -F_j:
  F_j = -k_ax (l - l_0) e + (6 k_b / l)(theta_i + theta_j) x e
  T_i = -k_b (4 theta_i + 2 theta_j) + k_t phi e
  T_j = -k_b (2 theta_i + 4 theta_j) - k_t phi e
Dashpots (docs/model.md 3.5): F_j += -zeta c_ax ((v_j - v_i).e) e with c_ax = 2 sqrt(k_ax m_ij);
  T_j += -zeta c_rot (w_j - w_i), T_i -= the same, c_rot = 2 sqrt(k_b I_ij).
Energy (docs/model.md 3.6): U = 1/2 k_ax (l-l_0)^2 + 2 k_b (|th_i|^2 + th_i.th_j + |th_j|^2) + 1/2 k_t phi^2.
Breaking (docs/model.md 4): f_b = (eps+/eps_th)^2 + max(Theta_i, Theta_j)/Theta_th >= 1,
eps+ = max(eps, 0) when tension_only (default), eps otherwise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.spatial import Delaunay

# Fast-math flags that keep IEEE NaN/inf semantics (divergence checks rely on them):
# fused multiply-add, reciprocal approximations and approximate libm functions.
# All kernels use error_model="numpy": a division by zero gives inf/NaN (caught by the
# divergence check) instead of a per-division Python exception branch (~20 % faster).
FASTMATH = {"contract", "arcp", "nsz", "afn"}


@dataclass
class BeamArrays:
    """Struct of arrays for B beams (all float64 unless noted)."""

    i: np.ndarray          # int64 (B,)
    j: np.ndarray          # int64 (B,)
    l0: np.ndarray
    r_b: np.ndarray
    k_ax: np.ndarray
    k_b: np.ndarray
    k_t: np.ndarray
    c_ax: np.ndarray       # 2 sqrt(k_ax m_ij): dashpot coefficient per unit zeta
    c_rot: np.ndarray      # 2 sqrt(k_b I_ij)
    bx_i: np.ndarray       # (B, 3) body-frame beam axis at end i
    by_i: np.ndarray
    bx_j: np.ndarray
    by_j: np.ndarray
    intact: np.ndarray     # uint8 (B,)

    @property
    def n(self) -> int:
        return int(self.i.size)


def delaunay_edges(pos: np.ndarray) -> np.ndarray:
    """Distinct edges (i < j) of the 3D Delaunay triangulation, sorted lexicographically."""
    simp = Delaunay(pos).simplices
    pairs = np.concatenate([simp[:, [a, b]] for a in range(4) for b in range(a + 1, 4)])
    pairs.sort(axis=1)
    return np.unique(pairs, axis=0).astype(np.int64)


def beam_radius(Ri, Rj, rule="mean", scale=1.0):
    """Beam cross-section radius r_b(R_i, R_j) by ``rule`` (docs/model.md 3.2)."""
    if rule == "mean":
        r = 0.5 * (Ri + Rj)
    elif rule == "min":
        r = np.minimum(Ri, Rj)
    elif rule == "harmonic":
        r = 2.0 * Ri * Rj / (Ri + Rj)
    else:
        raise ValueError(f"rb_rule = {rule!r}: must be 'mean', 'min' or 'harmonic'")
    return scale * r


def make_beams(pos, radius, mass, inertia, quat, material, l_cut, edges=None) -> BeamArrays:
    """Beams on the Delaunay edges of ``pos`` no longer than ``l_cut`` (or on ``edges``)."""
    from .rigid import rotations

    if edges is None:
        edges = delaunay_edges(pos)
    i, j = edges[:, 0].copy(), edges[:, 1].copy()
    d = pos[j] - pos[i]
    l0 = np.linalg.norm(d, axis=1)
    keep = l0 <= l_cut
    i, j, d, l0 = i[keep], j[keep], d[keep], l0[keep]
    r_b = beam_radius(radius[i], radius[j], material.rb_rule, material.rb_scale)
    area = math.pi * r_b ** 2
    I_b = math.pi * r_b ** 4 / 4.0
    J_b = 2.0 * I_b
    k_ax = material.E_b * area / l0
    k_b = material.E_b * I_b / l0
    k_t = material.G_b * J_b / l0
    m_ij = mass[i] * mass[j] / (mass[i] + mass[j])
    I_ij = inertia[i] * inertia[j] / (inertia[i] + inertia[j])
    x0 = d / l0[:, None]
    # y0: perpendicular to x0, built from the world axis least aligned with x0
    ref = np.zeros_like(x0)
    ref[np.arange(x0.shape[0]), np.argmin(np.abs(x0), axis=1)] = 1.0
    y0 = np.cross(x0, ref)
    y0 /= np.linalg.norm(y0, axis=1)[:, None]
    R = rotations(quat).reshape(-1, 3, 3)
    # body-frame copies b = R(q)^T B0
    bx_i = np.einsum("bkl,bk->bl", R[i], x0)
    by_i = np.einsum("bkl,bk->bl", R[i], y0)
    bx_j = np.einsum("bkl,bk->bl", R[j], x0)
    by_j = np.einsum("bkl,bk->bl", R[j], y0)
    return BeamArrays(i=i, j=j, l0=l0, r_b=r_b, k_ax=k_ax, k_b=k_b, k_t=k_t,
                      c_ax=2.0 * np.sqrt(k_ax * m_ij), c_rot=2.0 * np.sqrt(k_b * I_ij),
                      bx_i=np.ascontiguousarray(bx_i), by_i=np.ascontiguousarray(by_i),
                      bx_j=np.ascontiguousarray(bx_j), by_j=np.ascontiguousarray(by_j),
                      intact=np.ones(i.size, np.uint8))


def incidence(n, beam_i, beam_j):
    """CSR of beams incident to each particle, in increasing beam order: (ptr, beam)."""
    owner = np.concatenate([beam_i, beam_j])
    beam = np.concatenate([np.arange(beam_i.size), np.arange(beam_j.size)]).astype(np.int64)
    order = np.lexsort((beam, owner))
    ptr = np.zeros(n + 1, np.int64)
    np.add.at(ptr, owner + 1, 1)
    return np.cumsum(ptr), beam[order]


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _rot(R, p, v, b):
    """(R[p] @ v[b]) for row-major R."""
    x = v[b, 0]
    y = v[b, 1]
    z = v[b, 2]
    return (R[p, 0] * x + R[p, 1] * y + R[p, 2] * z,
            R[p, 3] * x + R[p, 4] * y + R[p, 5] * z,
            R[p, 6] * x + R[p, 7] * y + R[p, 8] * z)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _angle(s, c):
    """atan2(s, c) for s = sin(x) >= 0 or signed, c = cos(x) of unit vectors.

    For |s| < 0.1 with c > 0 (every intact beam: Theta < Theta_th = 2 deg) the series
    asin(s) = s + s^3/6 + 3 s^5/40 + 5 s^7/112 is used; its remainder is below 3e-10
    relative there, and it is several times cheaper than atan2."""
    if c > 0.0 and -0.1 < s < 0.1:
        s2 = s * s
        return s * (1.0 + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * (5.0 / 112.0))))
    return math.atan2(s, c)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _end_angle(ax, ay, az, ex, ey, ez):
    """Theta and theta-vector of one beam end: theta = Theta (e x a)/|e x a|.

    Also returns w = a x e and c = a.e for the twist transport."""
    wx = ay * ez - az * ey
    wy = az * ex - ax * ez
    wz = ax * ey - ay * ex
    c = ax * ex + ay * ey + az * ez
    s = math.sqrt(wx * wx + wy * wy + wz * wz)
    th = _angle(s, c)
    if s > 1e-14:
        f = -th / s
        return th, f * wx, f * wy, f * wz, wx, wy, wz, c
    return th, 0.0, 0.0, 0.0, wx, wy, wz, c


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _transport(yx, yy, yz, wx, wy, wz, c):
    """Carry y by the smallest rotation taking a onto e (w = a x e, c = a.e):
    R y = c y + w x y + w (w.y)/(1 + c)."""
    f = (wx * yx + wy * yy + wz * yz) / (1.0 + c)
    return (c * yx + (wy * yz - wz * yy) + f * wx,
            c * yy + (wz * yx - wx * yz) + f * wy,
            c * yz + (wx * yy - wy * yx) + f * wz)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def beam_response(b, i, j, pos, rot, vel, omg, bx_i, by_i, bx_j, by_j, l0, k_ax, k_b, k_t,
                  c_ax, c_rot, zeta, fj, ti, tj):
    """Forces and torques of beam b (written to fj[b], ti[b], tj[b]).

    Returns (eps, Theta_i, Theta_j, U, P): axial strain, end bending angles, the
    stored elastic energy and the power dissipated by the dashpots,
    P = zeta c_ax ((v_j - v_i).e)^2 + zeta c_rot |w_j - w_i|^2 (module docstring).
    """
    dx = pos[j, 0] - pos[i, 0]
    dy = pos[j, 1] - pos[i, 1]
    dz = pos[j, 2] - pos[i, 2]
    ln = math.sqrt(dx * dx + dy * dy + dz * dz)
    inv = 1.0 / ln
    ex = dx * inv
    ey = dy * inv
    ez = dz * inv
    L0 = l0[b]
    kb = k_b[b]
    kt = k_t[b]
    aix, aiy, aiz = _rot(rot, i, bx_i, b)
    ajx, ajy, ajz = _rot(rot, j, bx_j, b)
    th_i, tix, tiy, tiz, wix, wiy, wiz, ci = _end_angle(aix, aiy, aiz, ex, ey, ez)
    th_j, tjx, tjy, tjz, wjx, wjy, wjz, cj = _end_angle(ajx, ajy, ajz, ex, ey, ez)
    # twist: y axes carried onto the chord, relative rotation about e
    yix, yiy, yiz = _rot(rot, i, by_i, b)
    yjx, yjy, yjz = _rot(rot, j, by_j, b)
    pix, piy, piz = _transport(yix, yiy, yiz, wix, wiy, wiz, ci)
    pjx, pjy, pjz = _transport(yjx, yjy, yjz, wjx, wjy, wjz, cj)
    crx = piy * pjz - piz * pjy
    cry = piz * pjx - pix * pjz
    crz = pix * pjy - piy * pjx
    phi = _angle(crx * ex + cry * ey + crz * ez, pix * pjx + piy * pjy + piz * pjz)
    # axial force with dashpot
    stretch = ln - L0
    dvx = vel[j, 0] - vel[i, 0]
    dvy = vel[j, 1] - vel[i, 1]
    dvz = vel[j, 2] - vel[i, 2]
    vn = dvx * ex + dvy * ey + dvz * ez
    fax = -k_ax[b] * stretch - zeta * c_ax[b] * vn
    # shear force balancing the end moments, (6 k_b / l)(theta_i + theta_j) x e
    sx = tix + tjx
    sy = tiy + tjy
    sz = tiz + tjz
    g = 6.0 * kb * inv
    fj[b, 0] = fax * ex + g * (sy * ez - sz * ey)
    fj[b, 1] = fax * ey + g * (sz * ex - sx * ez)
    fj[b, 2] = fax * ez + g * (sx * ey - sy * ex)
    cr = zeta * c_rot[b]
    dwx = omg[j, 0] - omg[i, 0]
    dwy = omg[j, 1] - omg[i, 1]
    dwz = omg[j, 2] - omg[i, 2]
    rwx = cr * dwx
    rwy = cr * dwy
    rwz = cr * dwz
    tq = kt * phi
    ti[b, 0] = -kb * (4.0 * tix + 2.0 * tjx) + tq * ex + rwx
    ti[b, 1] = -kb * (4.0 * tiy + 2.0 * tjy) + tq * ey + rwy
    ti[b, 2] = -kb * (4.0 * tiz + 2.0 * tjz) + tq * ez + rwz
    tj[b, 0] = -kb * (2.0 * tix + 4.0 * tjx) - tq * ex - rwx
    tj[b, 1] = -kb * (2.0 * tiy + 4.0 * tjy) - tq * ey - rwy
    tj[b, 2] = -kb * (2.0 * tiz + 4.0 * tjz) - tq * ez - rwz
    U = (0.5 * k_ax[b] * stretch * stretch
         + 2.0 * kb * (tix * tix + tiy * tiy + tiz * tiz + tix * tjx + tiy * tjy + tiz * tjz
                       + tjx * tjx + tjy * tjy + tjz * tjz)
         + 0.5 * kt * phi * phi)
    p_damp = zeta * c_ax[b] * vn * vn + (rwx * dwx + rwy * dwy + rwz * dwz)
    return stretch / L0, th_i, th_j, U, p_damp


@njit(cache=True, error_model="numpy")
def breaking_index(eps, th_i, th_j, eps_th, theta_th, tension_only):
    """f_b = (eps/eps_th)^2 + max(Theta_i, Theta_j)/Theta_th (docs/model.md 4) and whether the
    stretching term dominates.  With ``tension_only`` eps is replaced by max(eps, 0)."""
    e = eps
    if tension_only and e < 0.0:
        e = 0.0
    st = (e / eps_th) ** 2
    th = th_i if th_i > th_j else th_j
    bd = th / theta_th
    return st + bd, st >= bd
