"""Beams on Delaunay edges: topology, cross sections, stiffnesses and body frames (docs/model.md 3.1-3.3).

Topology (docs/model.md 3.1): every distinct edge of the 3D Delaunay triangulation of
the centres (scipy.spatial.Delaunay) with rest length l_0 <= l_cut is a beam.
Cross section (docs/model.md 3.2, switchable by ``MaterialSpec.rb_rule``): r_b =
(R_i + R_j)/2 by default; A = pi r_b^2, I = pi r_b^4/4, J = 2 I.

Stiffnesses (docs/model.md 3.2, small-strain, with l_0):
  k_ax = E_b A / l_0,  k_b = E_b I / l_0,  k_t = G_b J / l_0.

Kinematics: body-frame copies of the beam frame (x0, y0) are stored for both ends
(docs/model.md 3.3); the law that turns them into forces, torques, energy and the breaking
index is :mod:`fraglab.engine.model.beam_law`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

from .cpu_target import libm_power


@dataclass
class BeamArrays:
    """Struct of arrays for B beams (all float64 unless noted)."""

    i: np.ndarray  # int64 (B,)
    j: np.ndarray  # int64 (B,)
    l0: np.ndarray
    r_b: np.ndarray
    k_ax: np.ndarray
    k_b: np.ndarray
    k_t: np.ndarray
    c_ax: np.ndarray  # 2 sqrt(k_ax m_ij): dashpot coefficient per unit zeta
    c_rot: np.ndarray  # 2 sqrt(k_b I_ij)
    bx_i: np.ndarray  # (B, 3) body-frame beam axis at end i
    by_i: np.ndarray
    bx_j: np.ndarray
    by_j: np.ndarray
    intact: np.ndarray  # uint8 (B,)

    @property
    def n(self) -> int:
        return int(self.i.size)

    @classmethod
    def empty(cls) -> BeamArrays:
        """No beams (the deposition; unbonded test systems)."""
        z3 = np.zeros((0, 3))
        z = np.zeros(0)
        zi = np.zeros(0, np.int64)
        return cls(
            i=zi,
            j=zi.copy(),
            l0=z,
            r_b=z,
            k_ax=z,
            k_b=z,
            k_t=z,
            c_ax=z,
            c_rot=z,
            bx_i=z3,
            by_i=z3,
            bx_j=z3,
            by_j=z3,
            intact=np.zeros(0, np.uint8),
        )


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
    area = math.pi * r_b**2
    I_b = math.pi * libm_power(r_b, 4) / 4.0  # not r_b**4: numpy's power differs by CPU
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
    return BeamArrays(
        i=i,
        j=j,
        l0=l0,
        r_b=r_b,
        k_ax=k_ax,
        k_b=k_b,
        k_t=k_t,
        c_ax=2.0 * np.sqrt(k_ax * m_ij),
        c_rot=2.0 * np.sqrt(k_b * I_ij),
        bx_i=np.ascontiguousarray(bx_i),
        by_i=np.ascontiguousarray(by_i),
        bx_j=np.ascontiguousarray(bx_j),
        by_j=np.ascontiguousarray(by_j),
        intact=np.ones(i.size, np.uint8),
    )


def incidence(n, beam_i, beam_j):
    """CSR of beams incident to each particle, in increasing beam order: (ptr, beam)."""
    owner = np.concatenate([beam_i, beam_j])
    beam = np.concatenate([np.arange(beam_i.size), np.arange(beam_j.size)]).astype(np.int64)
    order = np.lexsort((beam, owner))
    ptr = np.zeros(n + 1, np.int64)
    np.add.at(ptr, owner + 1, 1)
    return np.cumsum(ptr), beam[order]
