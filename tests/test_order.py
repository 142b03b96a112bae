"""Steinhardt q6 (Steinhardt, Nelson & Ronchetti 1983) on lattices with known values."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from fraglab.engine.order import packing_q6, steinhardt_q


def lattice_pairs(pos, r):
    return np.array(sorted(cKDTree(pos).query_pairs(r))).T


def test_fcc_and_simple_cubic_q6():
    """Interior particles of fcc (12 neighbours) have q6 = 0.5745, simple cubic (6) 0.3536."""
    g = np.stack(np.meshgrid(*[np.arange(6)] * 3, indexing="ij"), -1).reshape(-1, 3).astype(float)
    fcc = np.concatenate([g, g + [0.5, 0.5, 0], g + [0.5, 0, 0.5], g + [0, 0.5, 0.5]])
    i, j = lattice_pairs(fcc, 0.75)
    q = steinhardt_q(fcc, i, j)
    inner = np.all((fcc > 1) & (fcc < 4), axis=1)
    assert np.allclose(q[inner], 0.57452, atol=1e-4)
    i, j = lattice_pairs(g, 1.1)
    q = steinhardt_q(g, i, j)
    inner = np.all((g > 0) & (g < 5), axis=1)
    assert np.allclose(q[inner], 0.35355, atol=1e-4)
