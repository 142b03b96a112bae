"""Fragment-frame damping of the relaxation phase (docs/model.md 9.4).

Why: the beam dashpots (docs/model.md 3.5) resist *relative* motion of
bonded neighbours, so their modal damping ratio grows with the mode's frequency,
zeta_k ~ zeta_b omega_k / omega_beam.  The lowest flexural modes of a large
fragment (period ~ L^2 / (H c), some 10^4 steps for a 30 x 30 x 3 plate) are
then almost undamped and keep E_el above the stopping threshold for the whole run.

Method: in the relaxation phase every particle's velocity *relative to the rigid
motion of its own fragment* decays at the rate ``gamma`` (mass-proportional
damping in the fragment's frame).  For a fragment f with members i, masses m_i,
sphere inertias I_i, centre of mass R, the rigid motion (V, Omega) is the
mass-weighted projection of the particle velocities onto the six rigid modes
v_i = V + Omega x (r_i - R), omega_i = Omega:

    V = P / M,      J Omega = L,
    L = sum_i [ m_i (r_i - R) x v_i + I_i omega_i ]           (about R)
    J = sum_i [ m_i (|r_i - R|^2 1 - (r_i - R)(r_i - R)^T) + I_i 1 ].

After each velocity-Verlet step the deformation part is scaled exactly
(operator splitting of  m dv/dt = -gamma m (v - v_rig)):

    v_i <- v_rig,i + e^{-gamma dt} (v_i - v_rig,i),   omega_i <- Omega + e^{-gamma dt} (omega_i - Omega).

Properties (tests/test_relaxation.py):
* P and L of every fragment are unchanged to round-off (sum_i m_i (v_i - v_rig,i) = 0 and
  the angular momentum of the deformation part vanishes by the choice of Omega), so the
  fragments' translation and rotation -- what the analysis measures -- are untouched;
* the deformation velocities are mass-orthogonal to the rigid modes, so every elastic
  mode k of a free fragment obeys  x_k'' + gamma x_k' + omega_k^2 x_k = 0: an
  under-damped mode's amplitude decays as e^{-gamma t / 2} and its energy as e^{-gamma t},
  whatever its frequency.  Modes with omega_k < gamma/2 are over-damped and creep at
  rate ~ omega_k^2 / gamma, so gamma is chosen near twice the lowest frequency.
Single spheres have no deformation part and are left alone.  Fragment membership
is recomputed (host side) whenever a beam breaks in this phase.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .fragments import components


class FragmentGroups(NamedTuple):
    """Fragments with two or more particles: members of group g are idx[ptr[g]:ptr[g+1]];
    loss[g] is scratch for the energy the damping removed from group g in one step."""

    ptr: np.ndarray
    idx: np.ndarray
    loss: np.ndarray


def no_groups() -> FragmentGroups:
    return FragmentGroups(np.zeros(1, np.int64), np.zeros(0, np.int64), np.zeros(0))


def fragment_groups(n, beam_i, beam_j, intact) -> FragmentGroups:
    """Members of every fragment with two or more particles, as CSR (ptr, idx).

    Members are listed in increasing particle index, fragments in increasing
    order of their smallest member, so the damping kernel is deterministic."""
    labels = components(n, beam_i, beam_j, intact)
    sizes = np.bincount(labels)
    multi = sizes[labels] >= 2
    members = np.flatnonzero(multi)
    lab = labels[members]
    # csgraph numbers components in order of their smallest member
    order = np.argsort(lab, kind="stable")
    idx = members[order].astype(np.int64)
    counts = np.bincount(lab[order])
    counts = counts[counts > 0]
    ptr = np.zeros(counts.size + 1, np.int64)
    np.cumsum(counts, out=ptr[1:])
    return FragmentGroups(ptr, idx, np.zeros(counts.size))


@njit(cache=True, error_model="numpy")
def _solve_sym3(a00, a01, a02, a11, a12, a22, b0, b1, b2):
    """Solve the symmetric 3 x 3 system A x = b by cofactors (A positive definite)."""
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    det = a00 * c00 + a01 * c01 + a02 * c02
    inv = 1.0 / det
    return (
        (c00 * b0 + c01 * b1 + c02 * b2) * inv,
        (c01 * b0 + c11 * b1 + c12 * b2) * inv,
        (c02 * b0 + c12 * b1 + c22 * b2) * inv,
    )


@njit(cache=True, error_model="numpy")
def _centre_and_velocity(P, idx, a, b):
    """Centre of mass R and velocity V = P / M of the fragment idx[a:b]."""
    pos = P.pos
    vel = P.vel
    mass = P.mass
    M = 0.0
    rx = 0.0
    ry = 0.0
    rz = 0.0
    px = 0.0
    py = 0.0
    pz = 0.0
    for k in range(a, b):
        p = idx[k]
        m = mass[p]
        M += m
        rx += m * pos[p, 0]
        ry += m * pos[p, 1]
        rz += m * pos[p, 2]
        px += m * vel[p, 0]
        py += m * vel[p, 1]
        pz += m * vel[p, 2]
    return (rx / M, ry / M, rz / M), (px / M, py / M, pz / M)


@njit(cache=True, error_model="numpy")
def _rigid_spin(P, idx, a, b, r, V):
    """Omega of the fragment idx[a:b] about its centre ``r``: J Omega = L (module doc)."""
    pos = P.pos
    vel = P.vel
    omg = P.omg
    mass = P.mass
    inertia = P.inertia
    rx, ry, rz = r
    Vx, Vy, Vz = V
    Lx = 0.0
    Ly = 0.0
    Lz = 0.0
    j00 = 0.0
    j01 = 0.0
    j02 = 0.0
    j11 = 0.0
    j12 = 0.0
    j22 = 0.0
    for k in range(a, b):
        p = idx[k]
        m = mass[p]
        dx = pos[p, 0] - rx
        dy = pos[p, 1] - ry
        dz = pos[p, 2] - rz
        ux = vel[p, 0] - Vx
        uy = vel[p, 1] - Vy
        uz = vel[p, 2] - Vz
        Ip = inertia[p]
        Lx += m * (dy * uz - dz * uy) + Ip * omg[p, 0]
        Ly += m * (dz * ux - dx * uz) + Ip * omg[p, 1]
        Lz += m * (dx * uy - dy * ux) + Ip * omg[p, 2]
        r2 = dx * dx + dy * dy + dz * dz
        j00 += m * (r2 - dx * dx) + Ip
        j11 += m * (r2 - dy * dy) + Ip
        j22 += m * (r2 - dz * dz) + Ip
        j01 -= m * dx * dy
        j02 -= m * dx * dz
        j12 -= m * dy * dz
    return _solve_sym3(j00, j01, j02, j11, j12, j22, Lx, Ly, Lz)


@njit(cache=True, error_model="numpy")
def _scale_deformation(P, idx, a, b, r, V, W, factor):
    """v_i <- v_rig,i + factor (v_i - v_rig,i), omega_i <- Omega + factor (omega_i - Omega) on the
    fragment idx[a:b]; returns twice its deformation kinetic energy before the scaling."""
    pos = P.pos
    vel = P.vel
    omg = P.omg
    rx, ry, rz = r
    Vx, Vy, Vz = V
    Wx, Wy, Wz = W
    kdef = 0.0
    for k in range(a, b):
        p = idx[k]
        dx = pos[p, 0] - rx
        dy = pos[p, 1] - ry
        dz = pos[p, 2] - rz
        vrx = Vx + (Wy * dz - Wz * dy)
        vry = Vy + (Wz * dx - Wx * dz)
        vrz = Vz + (Wx * dy - Wy * dx)
        ux = vel[p, 0] - vrx
        uy = vel[p, 1] - vry
        uz = vel[p, 2] - vrz
        sx = omg[p, 0] - Wx
        sy = omg[p, 1] - Wy
        sz = omg[p, 2] - Wz
        kdef += P.mass[p] * (ux * ux + uy * uy + uz * uz) + P.inertia[p] * (sx * sx + sy * sy + sz * sz)
        vel[p, 0] = vrx + factor * ux
        vel[p, 1] = vry + factor * uy
        vel[p, 2] = vrz + factor * uz
        omg[p, 0] = Wx + factor * sx
        omg[p, 1] = Wy + factor * sy
        omg[p, 2] = Wz + factor * sz
    return kdef


@njit(cache=True, parallel=True, error_model="numpy")
def damp_fragment_frame(P, G, factor):
    """Scale the deformation velocities of every fragment of G (a :class:`FragmentGroups`) by
    ``factor`` = e^{-gamma dt} (see module doc).

    ``G.loss[g]`` receives the kinetic energy removed from fragment g, (1 - factor^2) K_def with
    K_def = sum_i [m_i |v_i - v_rig,i|^2 + I_i |omega_i - Omega|^2] / 2 (the rigid and the
    deformation parts are mass-orthogonal, so the rigid part keeps its energy)."""
    ptr = G.ptr
    idx = G.idx
    loss = G.loss  # written in the parallel loop: bound outside it (see forces.beam_pass)
    for g in prange(ptr.size - 1):
        a = ptr[g]
        b = ptr[g + 1]
        r, V = _centre_and_velocity(P, idx, a, b)
        W = _rigid_spin(P, idx, a, b, r, V)
        loss[g] = 0.5 * (1.0 - factor * factor) * _scale_deformation(P, idx, a, b, r, V, W, factor)
