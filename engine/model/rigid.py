"""Rigid-body helpers: unit quaternions (w, x, y, z) and rotation matrices (docs/model.md 6).

``q`` is the rotation from the body frame to the world frame; R(q) is stored
row-major as 9 numbers per particle.  The orientation update for a world-frame
angular velocity omega over dt is the exact rotation by |omega| dt about omega:
q <- exp(dt omega / 2) (x) q, then renormalised.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def quat_to_rot(q, out, p):
    """Write R(q[p]) row-major into out[p, 0:9]."""
    w = q[p, 0]
    x = q[p, 1]
    y = q[p, 2]
    z = q[p, 3]
    out[p, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[p, 1] = 2.0 * (x * y - w * z)
    out[p, 2] = 2.0 * (x * z + w * y)
    out[p, 3] = 2.0 * (x * y + w * z)
    out[p, 4] = 1.0 - 2.0 * (x * x + z * z)
    out[p, 5] = 2.0 * (y * z - w * x)
    out[p, 6] = 2.0 * (x * z - w * y)
    out[p, 7] = 2.0 * (y * z + w * x)
    out[p, 8] = 1.0 - 2.0 * (x * x + y * y)


@njit(cache=True, error_model="numpy")
def rotate_quat(q, p, wx, wy, wz, dt):
    """q[p] <- exp(dt omega/2) (x) q[p], renormalised (exact rotation by |omega| dt)."""
    wn = math.sqrt(wx * wx + wy * wy + wz * wz)
    ang = wn * dt
    if ang < 1e-300:
        return
    h = 0.5 * ang
    c = math.cos(h)
    s = math.sin(h) / wn
    a1 = c
    b1x = s * wx
    b1y = s * wy
    b1z = s * wz
    a2 = q[p, 0]
    b2x = q[p, 1]
    b2y = q[p, 2]
    b2z = q[p, 3]
    nw = a1 * a2 - (b1x * b2x + b1y * b2y + b1z * b2z)
    nx = a1 * b2x + a2 * b1x + (b1y * b2z - b1z * b2y)
    ny = a1 * b2y + a2 * b1y + (b1z * b2x - b1x * b2z)
    nz = a1 * b2z + a2 * b1z + (b1x * b2y - b1y * b2x)
    inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    q[p, 0] = nw * inv
    q[p, 1] = nx * inv
    q[p, 2] = ny * inv
    q[p, 3] = nz * inv


def rotations(q):
    """R(q) for every particle, shape (N, 9)."""
    out = np.empty((q.shape[0], 9))
    for p in range(q.shape[0]):
        quat_to_rot(q, out, p)
    return out


def quat_from_axis_angle(axis, angle):
    """Unit quaternion of a rotation by ``angle`` about ``axis``."""
    axis = np.asarray(axis, float)
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])
