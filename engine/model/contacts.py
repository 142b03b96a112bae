"""Hertz contacts of unbonded pairs over the Verlet pair list (docs/model.md 5).

The force law is :func:`fraglab.engine.model.hertz.pair_contact`; here it is summed over the pair
list, serially and in list order (deterministic), for the dynamics and for the deposition
(:func:`fraglab.engine.model.forces.force_pass`), with the contacts' elastic energy in the same
pass.  A pair joined by an intact beam interacts through its beam only (5.1).
"""

from __future__ import annotations

import math

from numba import njit

from .beam_block import rest_length
from .hertz import pair_contact, pair_contact_spring
from .neighbours import SHEAR_U
from .state import SINK_FRICTION, SINK_NORMAL, TALLY_FRICTION, TALLY_NORMAL, TALLY_SLIDING, TALLY_TOUCHING


@njit(cache=True, error_model="numpy", inline="always")
def touch_distance(r_sum, l0_b, rest_contact):
    """Distance below which an unbonded pair is a Hertz contact (docs/model.md 5.1, 5.5):
    R_i + R_j (``r_sum``), or with ``rest_contact`` min(R_i + R_j, l_0) for a pair whose beam
    broke (``l0_b``: its rest length, inf for a pair that never had a beam).  A pair joined by
    an intact beam is no contact at all (it interacts through its beam only): callers skip it
    first.  Scalar arguments only: an array argument of a helper called per pair costs a
    reference-count update per call where its branches keep Numba from pruning them."""
    if rest_contact and l0_b < r_sum:
        return l0_b
    return r_sum


@njit(cache=True, error_model="numpy")
def _tally_pair(tally, i, j, prm, p_n, p_t, fn, ftx, fty, ftz):
    """Book one touching pair in the per-sphere contact ledger (half of its dissipation to each
    sphere; sliding when the friction is at the Coulomb limit |F_t| = mu F_n)."""
    h = 0.5 * prm.dt
    sliding = 1.0 if fn > 0.0 and ftx * ftx + fty * fty + ftz * ftz >= (1.0 - 1e-9) * (prm.mu * fn) ** 2 else 0.0
    for p in (i, j):
        tally[p, TALLY_NORMAL] += h * p_n
        tally[p, TALLY_FRICTION] += h * p_t
        tally[p, TALLY_TOUCHING] += 1.0
        tally[p, TALLY_SLIDING] += sliding


@njit(cache=True, error_model="numpy", inline="always")
def _apply_pair(force, torque, i, j, Ri, Rj, n, f, ft):
    """Add the contact force ``f`` on j (and -f on i) and the torques -R n x F_t on both."""
    nx, ny, nz = n
    fx, fy, fz = f
    ftx, fty, ftz = ft
    force[j, 0] += fx
    force[j, 1] += fy
    force[j, 2] += fz
    force[i, 0] -= fx
    force[i, 1] -= fy
    force[i, 2] -= fz
    cx = ny * ftz - nz * fty
    cy = nz * ftx - nx * ftz
    cz = nx * fty - ny * ftx
    torque[i, 0] -= Ri * cx
    torque[i, 1] -= Ri * cy
    torque[i, 2] -= Ri * cz
    torque[j, 0] -= Rj * cx
    torque[j, 1] -= Rj * cy
    torque[j, 2] -= Rj * cz


@njit(cache=True, error_model="numpy")
def contact_pass(P, B, C, prm, sinks, moved=True):
    """Add Hertz contact forces of the touching pairs of the list C with no intact beam to
    P.force and P.torque (serial, in list order); add the energy their damping and friction
    dissipate in this step to ``sinks``; return their elastic energy, sum of
    (8/15) E* sqrt(R_eff) xi^(5/2) in list order (docs/model.md 5, 9.5), with the tangential
    springs' where the pairs carry one (``C.shear`` has rows: friction ``"spring"``; a pair
    that stops touching drops its spring, whose energy is booked as friction; ``moved`` False,
    the forces of the initial state: the springs do not grow).

    With ``rest_contact`` a pair whose beam broke touches at min(R_i + R_j, l_0): the
    overlap it had in the stress-free reference state is not a contact (see
    MaterialSpec.rest_contact)."""
    pos = P.pos
    vel = P.vel
    omg = P.omg
    radius = P.radius
    mass = P.mass
    force = P.force
    torque = P.torque
    pair_i = C.pair_i
    pair_j = C.pair_j
    pair_beam = C.pair_beam
    intact = B.intact
    blocked = B.blocked
    rest_contact = prm.rest_contact
    shear = C.shear
    spring = shear.shape[0] > 0
    tally = P.contact_tally
    if tally.shape[0]:
        for p in range(tally.shape[0]):
            tally[p, TALLY_TOUCHING] = 0.0
            tally[p, TALLY_SLIDING] = 0.0
    w_n = 0.0
    w_t = 0.0
    e_el = 0.0
    for k in range(C.meta[0]):
        b = pair_beam[k]
        if b >= 0 and intact[b] != 0:
            continue  # bonded: the beam carries the interaction (docs/model.md 5.1)
        i = pair_i[k]
        j = pair_j[k]
        rs = touch_distance(radius[i] + radius[j], rest_length(blocked, b) if b >= 0 else math.inf, rest_contact)
        dx = pos[j, 0] - pos[i, 0]
        dy = pos[j, 1] - pos[i, 1]
        dz = pos[j, 2] - pos[i, 2]
        d2 = dx * dx + dy * dy + dz * dz
        if d2 >= rs * rs:
            if spring and shear[k, SHEAR_U] != 0.0:  # the contact opened: its spring lets go
                w_t += shear[k, SHEAR_U] / prm.dt
                if tally.shape[0]:
                    tally[i, TALLY_FRICTION] += 0.5 * shear[k, SHEAR_U]
                    tally[j, TALLY_FRICTION] += 0.5 * shear[k, SHEAR_U]
                shear[k, :] = 0.0
            continue
        dist = math.sqrt(d2)
        nx = dx / dist
        ny = dy / dist
        nz = dz / dist
        Ri = radius[i]
        Rj = radius[j]
        # v_c = v_j - v_i - (R_i w_i + R_j w_j) x n
        wx = Ri * omg[i, 0] + Rj * omg[j, 0]
        wy = Ri * omg[i, 1] + Rj * omg[j, 1]
        wz = Ri * omg[i, 2] + Rj * omg[j, 2]
        vcx = vel[j, 0] - vel[i, 0] - (wy * nz - wz * ny)
        vcy = vel[j, 1] - vel[i, 1] - (wz * nx - wx * nz)
        vcz = vel[j, 2] - vel[i, 2] - (wx * ny - wy * nx)
        r_eff = Ri * Rj / (Ri + Rj)
        m_eff = mass[i] * mass[j] / (mass[i] + mass[j])
        if spring:
            fx, fy, fz, ftx, fty, ftz, p_n, p_t, u = pair_contact_spring(
                rs - dist, (nx, ny, nz), (vcx, vcy, vcz), r_eff, m_eff, prm, shear, k, moved
            )
        else:
            fx, fy, fz, ftx, fty, ftz, p_n, p_t, u = pair_contact(
                rs - dist, (nx, ny, nz), (vcx, vcy, vcz), r_eff, m_eff, prm
            )
        w_n += p_n
        w_t += p_t
        e_el += u
        if tally.shape[0]:
            _tally_pair(tally, i, j, prm, p_n, p_t, (fx - ftx) * nx + (fy - fty) * ny + (fz - ftz) * nz, ftx, fty, ftz)
        _apply_pair(force, torque, i, j, Ri, Rj, (nx, ny, nz), (fx, fy, fz), (ftx, fty, ftz))
    sinks[SINK_NORMAL] += prm.dt * w_n
    sinks[SINK_FRICTION] += prm.dt * w_t
    return e_el
