"""Fragments and their classification (docs/model.md 10.1, 10.6).

A fragment is a connected component of the graph of particles joined by intact
beams (scipy.sparse.csgraph); isolated particles are fragments of size 1.
Contacts play no part.  Bounding boxes and centres of mass use the particle
centres of the reassembled (t = 0) sample; the sample box is the box of all
initial centres.

Classes with tolerance delta (default 0.2 <d>):
* ``rule="axis"`` (default, docs/model.md 10.6): spanning if in some axis both
  bounds lie within delta of opposite faces; otherwise surface if any of the 8
  corners of the box lies within delta of the sample surface; otherwise bulk.
* ``rule="corners"``: the literal rule, spanning if all 8 corners are near the
  surface.  The two rules differ only for boxes lying entirely within delta of
  one face (single particles and one-layer wall fragments).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..spec import CLASS_BULK, CLASS_SPANNING, CLASS_SURFACE


@dataclass(frozen=True)
class Fragments:
    """Fragments sorted by decreasing mass (ties: smallest member index first).

    labels: (N,) fragment index of every particle, consistent with the sort.
    com: (n, 3) mass-weighted centre of each fragment in the reassembled t = 0 sample.
    """

    labels: np.ndarray
    mass: np.ndarray
    size: np.ndarray
    bbox: np.ndarray
    cls: np.ndarray
    com: np.ndarray

    @property
    def n(self) -> int:
        return int(self.mass.size)


def components(n, beam_i, beam_j, intact):
    """Connected-component label of each of ``n`` particles over the intact beams."""
    keep = np.asarray(intact, bool)
    i, j = beam_i[keep], beam_j[keep]
    graph = coo_matrix((np.ones(i.size, np.int8), (i, j)), shape=(n, n)).tocsr()
    _, labels = connected_components(graph, directed=False)
    return labels


def centres_of_mass(labels, pos0, mass, n_fragments: int) -> np.ndarray:
    """(n_fragments, 3) mass-weighted centre of each fragment: ``sum m_i r_i / sum m_i`` over
    the particles with that label, at their t = 0 positions ``pos0`` (docs/model.md 10.1)."""
    m = np.bincount(labels, weights=mass, minlength=n_fragments)
    com = np.empty((n_fragments, 3))
    for a in range(3):
        com[:, a] = np.bincount(labels, weights=mass * pos0[:, a], minlength=n_fragments) / m
    return com


def corner_distances(bbox, sample_bbox):
    """(n, 8) distance of every corner of each box to the sample surface (min over 6 faces)."""
    X0, X1, Y0, Y1, Z0, Z1 = sample_bbox
    out = np.empty((bbox.shape[0], 8))
    k = 0
    for x in (bbox[:, 0], bbox[:, 1]):
        for y in (bbox[:, 2], bbox[:, 3]):
            for z in (bbox[:, 4], bbox[:, 5]):
                out[:, k] = np.minimum.reduce([x - X0, X1 - x, y - Y0, Y1 - y, z - Z0, Z1 - z])
                k += 1
    return out


def classify(bbox, sample_bbox, delta=0.2, rule="axis"):
    """Class codes (CLASS_BULK/SURFACE/SPANNING) of boxes (n, 6) in a sample box (6,)."""
    bbox = np.asarray(bbox, float).reshape(-1, 6)
    near = corner_distances(bbox, sample_bbox) <= delta
    cls = np.full(bbox.shape[0], CLASS_BULK, np.int8)
    cls[near.any(axis=1)] = CLASS_SURFACE
    if rule == "axis":
        span = np.zeros(bbox.shape[0], bool)
        for a in range(3):
            lo, hi = sample_bbox[2 * a], sample_bbox[2 * a + 1]
            span |= (bbox[:, 2 * a] <= lo + delta) & (bbox[:, 2 * a + 1] >= hi - delta)
    elif rule == "corners":
        span = near.all(axis=1)
    else:
        raise ValueError(f"rule = {rule!r}: must be 'axis' or 'corners'")
    cls[span] = CLASS_SPANNING
    return cls


def identify(pos0, mass, beam_i, beam_j, intact, delta=0.2, rule="axis") -> Fragments:
    """Fragments of the final beam state, boxed in the reassembled sample ``pos0``."""
    raw = components(pos0.shape[0], beam_i, beam_j, intact)
    return from_components(pos0, mass, raw, delta, rule)


def from_components(pos0, mass, raw, delta=0.2, rule="axis") -> Fragments:
    """Fragments of particles labelled ``raw`` (any integer component label per particle),
    sorted and boxed as by :func:`identify`; labels already sorted come back unchanged."""
    n = pos0.shape[0]
    nf = int(raw.max()) + 1 if n else 0
    fmass = np.bincount(raw, weights=mass, minlength=nf)
    fsize = np.bincount(raw, minlength=nf).astype(np.int64)
    first = np.full(nf, n, np.int64)
    np.minimum.at(first, raw, np.arange(n))
    order = np.lexsort((first, -fmass))  # decreasing mass, then smallest member
    rank = np.empty(nf, np.int64)
    rank[order] = np.arange(nf)
    labels = rank[raw]
    bbox = np.empty((nf, 6))
    for a in range(3):
        lo = np.full(nf, np.inf)
        hi = np.full(nf, -np.inf)
        np.minimum.at(lo, labels, pos0[:, a])
        np.maximum.at(hi, labels, pos0[:, a])
        bbox[:, 2 * a], bbox[:, 2 * a + 1] = lo, hi
    sample_bbox = sample_box(pos0)
    return Fragments(
        labels=labels,
        mass=fmass[order],
        size=fsize[order],
        bbox=bbox,
        cls=classify(bbox, sample_bbox, delta, rule),
        com=centres_of_mass(labels, pos0, mass, nf),
    )


def sample_box(pos0):
    """Axis-aligned box of all initial centres: (X0, X1, Y0, Y1, Z0, Z1)."""
    lo, hi = pos0.min(axis=0), pos0.max(axis=0)
    return np.array([lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]])
