"""Verlet pair list built from a sorted cell list (docs/model.md 5.6, contact detection).

Cells have side ``cutoff = 2 R_max + skin``.  While the particles' cells fit a dense
grid of a few cells per particle, the grid is filled by a counting sort (O(N) per
rebuild).  Once fragments fly apart the dense grid would explode, so the particles are
then sorted by a 64-bit cell key instead and the 27 neighbouring cells of each particle
are found by binary search in the sorted keys: O(N log N) per rebuild, for any extent
of the system, never O(N^2).  Both give the same pairs in the same order.

The list holds every pair closer than ``cutoff``, bonded or not, with the index of
the beam joining them (or -1).  The contact kernel skips pairs whose beam is still
intact, so a broken beam's pair becomes a contact pair without a rebuild.
The list is rebuilt when some particle has moved more than skin/2 since the
last build.  Arrays have a fixed capacity; when it is exceeded the builder
reports the needed size and the caller reallocates (no allocation per step).

With a tangential spring (MaterialSpec.friction "spring") each pair also carries its
contact's history (``shear``: the tangential elastic displacement xi_t and the spring's
energy), moved to the pair's new place at every rebuild (:func:`carry_shear`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_OFFSET = 1 << 20  # cell coordinates are shifted to be positive (range +-1e6 cells)
#: columns of a pair's history: xi_t (x, y, z) [<d>], the spring's energy U_t and the last
#: tangential force F_t (x, y, z) (:func:`fraglab.engine.model.hertz.spring_friction`)
SHEAR_U, SHEAR_COLUMNS = 3, 7


@njit(cache=True, error_model="numpy")
def _cell_key(cx, cy, cz):
    return ((cx + _OFFSET) << 42) | ((cy + _OFFSET) << 21) | (cz + _OFFSET)


@njit(cache=True, error_model="numpy")
def _find_beam(nb_ptr, nb_other, nb_beam, i, j):
    """Beam index joining i and j (nb_other sorted per particle), or -1."""
    lo = nb_ptr[i]
    hi = nb_ptr[i + 1]
    while lo < hi:
        mid = (lo + hi) >> 1
        o = nb_other[mid]
        if o < j:
            lo = mid + 1
        elif o > j:
            hi = mid
        else:
            return nb_beam[mid]
    return -1


#: a dense cell grid is used while it has at most this many cells per particle
DENSE_CELLS_PER_PARTICLE = 8


@njit(cache=True, error_model="numpy")
def _cells(pos, inv, pos_ref):
    """Cell coordinates floor(r / cutoff) of every particle; copies ``pos`` into ``pos_ref``."""
    n = pos.shape[0]
    cx = np.empty(n, np.int64)
    cy = np.empty(n, np.int64)
    cz = np.empty(n, np.int64)
    for p in range(n):
        cx[p] = np.int64(np.floor(pos[p, 0] * inv))
        cy[p] = np.int64(np.floor(pos[p, 1] * inv))
        cz[p] = np.int64(np.floor(pos[p, 2] * inv))
        pos_ref[p, 0] = pos[p, 0]
        pos_ref[p, 1] = pos[p, 1]
        pos_ref[p, 2] = pos[p, 2]
    return cx, cy, cz


@njit(cache=True, error_model="numpy")
def _dense_order(cx, cy, cz, grid):
    """Counting sort by cell of the dense grid ``grid`` = (x0, y0, z0, nx, ny, nz):
    order[start[c]:start[c + 1]] are the particles of cell c, by index."""
    x0, y0, z0, nx, ny, nz = grid
    n = cx.size
    ncell = nx * ny * nz
    start = np.zeros(ncell + 1, np.int64)
    cell = np.empty(n, np.int64)
    for p in range(n):
        c = ((cx[p] - x0) * ny + (cy[p] - y0)) * nz + (cz[p] - z0)
        cell[p] = c
        start[c + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for p in range(n):
        order[fill[cell[p]]] = p
        fill[cell[p]] += 1
    return start, order


@njit(cache=True, error_model="numpy")
def _sorted_order(cx, cy, cz):
    """The particles sorted by their 64-bit cell key (stable): (order, sorted keys)."""
    keys = np.empty(cx.size, np.int64)
    for p in range(cx.size):
        keys[p] = _cell_key(cx[p], cy[p], cz[p])
    order = np.argsort(keys, kind="mergesort")
    return order, keys[order]


@njit(cache=True, error_model="numpy", inline="always")
def _first_at_least(a, v):
    """First index of the sorted array ``a`` whose value is >= v (binary search)."""
    lo = 0
    hi = a.size
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, error_model="numpy")
def build_pairs(pos, cutoff, nb_ptr, nb_other, nb_beam, pair_i, pair_j, pair_beam, pos_ref):
    """Fill the pair arrays with all pairs i < j closer than ``cutoff``.

    Returns the number of pairs found.  If it exceeds the capacity
    ``pair_i.size``, only the first ``capacity`` are stored and the caller must
    reallocate and call again.  ``pos_ref`` receives the positions at build time.

    Order: for each i, the columns (dx, dy) = (-1..1, -1..1) of cells around it, and in
    each column the particles of cells cz-1..cz+1 sorted by (cell, index).  While the
    bounding box of the cells holds at most DENSE_CELLS_PER_PARTICLE cells per particle,
    the cells are a dense grid filled by a counting sort (O(N)); otherwise (fragments
    flown apart) the particles are sorted by a 64-bit cell key and each column is found
    by binary search (O(N log N)).  Both give the same list in the same order.
    """
    n = pos.shape[0]
    cap = pair_i.size
    cx, cy, cz = _cells(pos, 1.0 / cutoff, pos_ref)
    x0 = cx.min() if n else 0
    y0 = cy.min() if n else 0
    z0 = cz.min() if n else 0
    nx = (cx.max() - x0 + 1) if n else 1
    ny = (cy.max() - y0 + 1) if n else 1
    nz = (cz.max() - z0 + 1) if n else 1
    dense = nx * ny * nz <= DENSE_CELLS_PER_PARTICLE * n + 64
    if dense:
        start, order = _dense_order(cx, cy, cz, (x0, y0, z0, nx, ny, nz))
        skeys = np.empty(0, np.int64)
    else:
        order, skeys = _sorted_order(cx, cy, cz)
        start = np.empty(0, np.int64)
    c2 = cutoff * cutoff
    count = 0
    for i in range(n):
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                if dense:
                    ux = cx[i] + dx - x0
                    uy = cy[i] + dy - y0
                    if ux < 0 or ux >= nx or uy < 0 or uy >= ny:
                        continue
                    base = (ux * ny + uy) * nz
                    s = start[base + max(cz[i] - 1 - z0, 0)]
                    s_end = start[base + min(cz[i] + 1 - z0, nz - 1) + 1]
                else:
                    # the z cells cz-1..cz+1 of one (x, y) column are consecutive keys
                    k_lo = _cell_key(cx[i] + dx, cy[i] + dy, cz[i] - 1)
                    s = _first_at_least(skeys, k_lo)
                    s_end = s
                    while s_end < n and skeys[s_end] <= k_lo + 2:
                        s_end += 1
                for t in range(s, s_end):
                    j = order[t]
                    if j <= i:
                        continue
                    ddx = pos[j, 0] - pos[i, 0]
                    ddy = pos[j, 1] - pos[i, 1]
                    ddz = pos[j, 2] - pos[i, 2]
                    if ddx * ddx + ddy * ddy + ddz * ddz < c2:
                        if count < cap:
                            pair_i[count] = i
                            pair_j[count] = j
                            pair_beam[count] = _find_beam(nb_ptr, nb_other, nb_beam, i, j)
                        count += 1
    return count


@njit(cache=True, error_model="numpy")
def carry_shear(old_i, old_j, old_shear, new_i, new_j, new_shear, n_new):
    """Give each of the first ``n_new`` pairs of the new list the history it had in the old
    one (zero for a pair that is new).  Both lists hold pairs i < j grouped by i in increasing
    order (:func:`build_pairs`), so a pair is looked up in the short run of its i."""
    n_old = old_i.size
    run_start = 0
    for k in range(n_new):
        i = new_i[k]
        j = new_j[k]
        while run_start < n_old and old_i[run_start] < i:
            run_start += 1
        for c in range(SHEAR_COLUMNS):
            new_shear[k, c] = 0.0
        t = run_start
        while t < n_old and old_i[t] == i:
            if old_j[t] == j:
                for c in range(SHEAR_COLUMNS):
                    new_shear[k, c] = old_shear[t, c]
                break
            t += 1


@njit(cache=True, error_model="numpy")
def max_displacement_sq(pos, pos_ref):
    """Largest squared displacement of any particle since the last list build."""
    m = 0.0
    for p in range(pos.shape[0]):
        dx = pos[p, 0] - pos_ref[p, 0]
        dy = pos[p, 1] - pos_ref[p, 1]
        dz = pos[p, 2] - pos_ref[p, 2]
        d = dx * dx + dy * dy + dz * dz
        if d > m:
            m = d
    return m


def neighbour_table(n, beam_i, beam_j):
    """Per-particle sorted list of bonded partners: (ptr, other, beam) in CSR form."""
    other = np.concatenate([beam_j, beam_i]).astype(np.int64)
    owner = np.concatenate([beam_i, beam_j]).astype(np.int64)
    beam = np.concatenate([np.arange(beam_i.size), np.arange(beam_i.size)]).astype(np.int64)
    order = np.lexsort((other, owner))
    ptr = np.zeros(n + 1, np.int64)
    np.add.at(ptr, owner + 1, 1)
    return np.cumsum(ptr), other[order], beam[order]


class PairList:
    """Capacity-managed Verlet pair list (host side of :func:`build_pairs`)."""

    def __init__(self, n, beam_i, beam_j, cutoff, skin, capacity=None, shear=False):
        self.cutoff = float(cutoff)
        self.half_skin_sq = (0.5 * skin) ** 2
        self.nb_ptr, self.nb_other, self.nb_beam = neighbour_table(n, beam_i, beam_j)
        self.with_shear = bool(shear)
        cap = capacity or max(64, 8 * n)
        self._alloc(cap, n)

    def _alloc(self, cap, n):
        self.pair_i = np.zeros(cap, np.int64)
        self.pair_j = np.zeros(cap, np.int64)
        self.pair_beam = np.full(cap, -1, np.int64)
        self.pos_ref = np.zeros((n, 3))
        self.shear = np.zeros((cap if self.with_shear else 0, SHEAR_COLUMNS))
        self.n_pairs = 0

    def build(self, pos, n_now=None):
        """Build the list for ``pos`` (reallocating until it fits), the pairs' histories carried
        from the ``n_now`` pairs it holds (default: those of its last build here; the kernels
        count their own rebuilds, :func:`fraglab.engine.model.integrator.advance`)."""
        if self.with_shear and n_now is None and self.n_pairs:
            raise ValueError("PairList.build: with histories, give n_now (the kernels rebuild the list too)")
        n = self.n_pairs if n_now is None else int(n_now)
        old = (self.pair_i[:n].copy(), self.pair_j[:n].copy(), self.shear[:n].copy()) if self.with_shear else None
        cnt = self._build(pos)
        if old is not None:
            carry_shear(*old, self.pair_i, self.pair_j, self.shear, cnt)
        return cnt

    def _build(self, pos):
        while True:
            cnt = build_pairs(
                pos,
                self.cutoff,
                self.nb_ptr,
                self.nb_other,
                self.nb_beam,
                self.pair_i,
                self.pair_j,
                self.pair_beam,
                self.pos_ref,
            )
            if cnt <= self.pair_i.size:
                self.n_pairs = cnt
                return cnt
            self._alloc(int(cnt * 1.5) + 64, pos.shape[0])
