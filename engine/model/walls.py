"""Hertz contacts of spheres with the deposition box (docs/model.md 2.2): the planes x = 0,
x = L, y = 0, y = L and the floor z = 0, with the pair law of :func:`fraglab.engine.model.hertz.pair_contact`
taken with R_eff = R and m_eff = m (a sphere against a rigid flat wall at rest)."""

from __future__ import annotations

from numba import njit

from .hertz import pair_contact


@njit(cache=True, error_model="numpy")
def wall_contacts(P, prm, L):
    """Add the walls' contact forces and friction torques to P.force and P.torque (serial,
    in particle order, then wall order)."""
    pos = P.pos
    vel = P.vel
    omg = P.omg
    force = P.force
    torque = P.torque
    radius = P.radius
    mass = P.mass
    for p in range(pos.shape[0]):
        R = radius[p]
        for w in range(5):
            ax = w // 2 if w < 4 else 2
            if w < 4 and w % 2 == 1:
                gap = L - pos[p, ax]
                sgn = 1.0  # outward normal of the sphere toward the wall: +axis
            else:
                gap = pos[p, ax]
                sgn = -1.0
            xi = R - gap
            if xi <= 0.0:
                continue
            # n points from the sphere to the wall; contact velocity of the wall relative to p
            nx = sgn if ax == 0 else 0.0
            ny = sgn if ax == 1 else 0.0
            nz = sgn if ax == 2 else 0.0
            # v_c = v_wall - v_p - (R w_p) x n  (wall at rest)
            wx = R * omg[p, 0]
            wy = R * omg[p, 1]
            wz = R * omg[p, 2]
            vcx = -vel[p, 0] - (wy * nz - wz * ny)
            vcy = -vel[p, 1] - (wz * nx - wx * nz)
            vcz = -vel[p, 2] - (wx * ny - wy * nx)
            fx, fy, fz, ftx, fty, ftz, _, _, _ = pair_contact(xi, (nx, ny, nz), (vcx, vcy, vcz), R, mass[p], prm)
            force[p, 0] -= fx
            force[p, 1] -= fy
            force[p, 2] -= fz
            torque[p, 0] -= R * (ny * ftz - nz * fty)
            torque[p, 1] -= R * (nz * ftx - nx * ftz)
            torque[p, 2] -= R * (nx * fty - ny * ftx)
