"""Impact loading (docs/model.md 7): the particles that receive v0 at t = 0.

1. Impact face: one side face (default x = 0; ``face`` x0, x1, y0, y1).
2. Surface particles of the face: x_i - R_i <= x_min + 0.05 <d> (mirrored for the
   x1/y1 faces).
3. Selected particle s: the surface particle whose centre is closest, in the
   in-face coordinates, to the face centre of the sample's bounding box.
4. Its neighbours: ``"beam"`` (the spec's default) all j bonded to s, ``"contact"``
   all j with gap |r_j - r_s| - R_s - R_j <= 0.05 <d>, or ``"radius"`` all j with
   |r_j - r_s| <= group_radius.
5. Velocity: ``"common"`` (default) all get v0 (R_cm - r_s)/|R_cm - r_s| with R_cm the
   mass-weighted centre; ``"each"`` each particle toward R_cm from its own centre.
"""

from __future__ import annotations

import numpy as np

SURFACE_TOL = 0.05
CONTACT_TOL = 0.05


def select_impacted(pos, radius, face="x0", neighbours="contact", beam_i=None, beam_j=None, group_radius=None):
    """Indices of the impacted group, selected particle first."""
    axis = 0 if face[0] == "x" else 1
    other = 1 - axis
    if face[1] == "0":
        depth = pos[:, axis] - radius
        surface = depth <= depth.min() + SURFACE_TOL
    else:
        depth = pos[:, axis] + radius
        surface = depth >= depth.max() - SURFACE_TOL
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    centre = 0.5 * (lo + hi)
    cand = np.flatnonzero(surface)
    d2 = (pos[cand, other] - centre[other]) ** 2 + (pos[cand, 2] - centre[2]) ** 2
    s = int(cand[np.argmin(d2)])
    if neighbours == "contact":
        gap = np.linalg.norm(pos - pos[s], axis=1) - radius - radius[s]
        group = np.flatnonzero(gap <= CONTACT_TOL)
    elif neighbours == "beam":
        group = np.union1d(beam_j[beam_i == s], beam_i[beam_j == s])
    elif neighbours == "radius":
        if group_radius is None:
            raise ValueError("impact.neighbours = 'radius' needs impact.group_radius")
        group = np.flatnonzero(np.linalg.norm(pos - pos[s], axis=1) <= group_radius)
    else:
        raise ValueError(f"impact.neighbours = {neighbours!r}: must be 'contact', 'beam' or 'radius'")
    group = group[group != s]
    return np.concatenate([[s], np.sort(group)]).astype(np.int64)


def impact_velocities(pos, mass, group, v0, direction="common"):
    """(len(group), 3) initial velocities of the impacted group (docs/model.md 7, step 5)."""
    r_cm = (mass[:, None] * pos).sum(axis=0) / mass.sum()
    if direction == "common":
        d = r_cm - pos[group[0]]
        return np.tile(v0 * d / np.linalg.norm(d), (group.size, 1))
    if direction == "each":
        d = r_cm - pos[group]
        return v0 * d / np.linalg.norm(d, axis=1)[:, None]
    raise ValueError(f"impact.direction = {direction!r}: must be 'common' or 'each'")
