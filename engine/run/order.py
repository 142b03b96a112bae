"""Local bond-orientational order of a packing (docs/model.md 2.6: watch for crystallisation).

Steinhardt's q_l of particle i over its neighbours j (Steinhardt, Nelson & Ronchetti,
PRB 28, 784, 1983):

  q_lm(i) = (1/N_i) sum_j Y_lm(r_ij),   q_l(i) = sqrt(4 pi/(2l+1) sum_m |q_lm(i)|^2).

For l = 6 with the 12 nearest neighbours: fcc 0.5745, hcp 0.4848, simple cubic (6
neighbours) 0.3536; random dense packings, with neighbours up to the first minimum of
g(r), give a broad distribution around 0.35-0.40.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.special import sph_harm_y


def steinhardt_q(pos, pair_i, pair_j, l=6):
    """q_l of every particle over the neighbour pairs (i, j) (each pair counted for both ends)."""
    n = pos.shape[0]
    src = np.concatenate([pair_i, pair_j])
    dst = np.concatenate([pair_j, pair_i])
    d = pos[dst] - pos[src]
    r = np.linalg.norm(d, axis=1)
    theta = np.arccos(np.clip(d[:, 2] / r, -1.0, 1.0))
    phi = np.arctan2(d[:, 1], d[:, 0])
    count = np.bincount(src, minlength=n).astype(float)
    total = np.zeros(n)
    for m in range(-l, l + 1):
        y = sph_harm_y(l, m, theta, phi)
        re = np.bincount(src, weights=y.real, minlength=n)
        im = np.bincount(src, weights=y.imag, minlength=n)
        total += re**2 + im**2
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(4.0 * np.pi / (2 * l + 1) * total) / count


def packing_q6(pos, cutoff=1.35):
    """q6 of every particle over the neighbours with centres closer than ``cutoff`` <d>.

    The default 1.35 <d> (near the first minimum of g(r) of a dense packing) gives about
    12 neighbours, the shell for which the fcc value 0.5745 holds; with contact neighbours
    only (about 8) even an amorphous packing has q6 ~ 0.45, which is not diagnostic."""
    pairs = np.array(sorted(cKDTree(pos).query_pairs(cutoff)), dtype=np.int64).reshape(-1, 2)
    return steinhardt_q(pos, pairs[:, 0], pairs[:, 1], 6)
