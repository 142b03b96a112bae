"""The co-rotational Euler-Bernoulli beam law, written once (docs/model.md 3.3-3.6, 4).

:func:`beam_law` evaluates one beam from gathered inputs (3-tuples: the chord d = r_j - r_i,
the relative velocity and spin, the end axes a = R(q) b^x and y = R(q) b^y in the world
frame) and its constants.  The angle rule is passed in: :func:`series_angle` (branch-free,
what the vectorised block pass uses) or :func:`exact_angle` (atan2 where the series does not
hold).  Every loop over beams calls it, so the loops agree bit for bit by construction.

With the chord e = d/l:
  Theta_i = angle(a_i, e),  theta_i = Theta_i (e x a_i)/|e x a_i|,
  twist phi = atan2((y_i' x y_j').e, y_i'.y_j') with y' the y axes carried onto e by
  the smallest rotation,  eps = (l - l_0)/l_0.
Forces and torques (3.4), F_j on j, F_i = -F_j:
  F_j = -k_ax (l - l_0) e + (6 k_b / l)(theta_i + theta_j) x e
  T_i = -k_b (4 theta_i + 2 theta_j) + k_t phi e
  T_j = -k_b (2 theta_i + 4 theta_j) - k_t phi e
Dashpots (3.5): F_j += -zeta c_ax ((v_j - v_i).e) e;  T_j += -zeta c_rot (w_j - w_i), T_i -= the same.
Energy (3.6): U = 1/2 k_ax (l-l_0)^2 + 2 k_b (|th_i|^2 + th_i.th_j + |th_j|^2) + 1/2 k_t phi^2.
Breaking (4): f_b = (eps+/eps_th)^2 + max(Theta_i, Theta_j)/Theta_th >= 1,
eps+ = max(eps, 0) when tension_only (default), eps otherwise.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from numba import njit

# Fast-math flags that keep IEEE NaN/inf semantics (divergence checks rely on them):
# fused multiply-add, reciprocal approximations and approximate libm functions.
# All kernels use error_model="numpy": a division by zero gives inf/NaN (caught by the
# divergence check) instead of a per-division Python exception branch (~20 % faster).
FASTMATH = {"contract", "arcp", "nsz", "afn"}

#: The small-angle series asin(s) = s + s^3/6 + 3 s^5/40 + 5 s^7/112 holds (remainder below
#: 3e-10 relative) for |s| < SERIES_SIN_MAX with cos > 0; every intact beam is there
#: (Theta < Theta_th = 2 deg).
SERIES_SIN_MAX = 0.1


class BeamConstants(NamedTuple):
    """One beam's constants (docs/model.md 3.2, 3.5): rest length, stiffnesses, dashpots."""

    l0: float
    k_ax: float
    k_b: float
    k_t: float
    c_ax: float  # 2 sqrt(k_ax m_ij), per unit zeta
    c_rot: float  # 2 sqrt(k_b I_ij)


class BeamResponse(NamedTuple):
    """What :func:`beam_law` gives for one beam."""

    f_j: tuple  # force on j (on i it is minus that)
    t_i: tuple  # torque on i
    t_j: tuple  # torque on j
    U: float  # stored elastic energy (3.6)
    p_damp: float  # power dissipated by the dashpots, zeta c_ax v_n^2 + zeta c_rot |w_j - w_i|^2
    eps: float  # axial strain
    theta_i: float  # end bending angles Theta_i, Theta_j
    theta_j: float
    in_series: bool  # every angle within the series' range


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def series_angle(s, c):
    """asin(s) by its series, whatever s and c: exact to 3e-10 relative for |s| < 0.1, c > 0."""
    s2 = s * s
    return s * (1.0 + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * (5.0 / 112.0))))


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def exact_angle(s, c):
    """atan2(s, c) for s = sin(x), c = cos(x) of unit vectors: the series where it holds
    (the same bits as :func:`series_angle` there), atan2 elsewhere."""
    if c > 0.0 and -SERIES_SIN_MAX < s < SERIES_SIN_MAX:
        return series_angle(s, c)
    return math.atan2(s, c)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _end_angle(a, e, angle):
    """Theta and theta vector of one beam end, theta = Theta (e x a)/|e x a|, with
    w = a x e, c = a.e and s = |w| for the twist transport and the series' range."""
    wx = a[1] * e[2] - a[2] * e[1]
    wy = a[2] * e[0] - a[0] * e[2]
    wz = a[0] * e[1] - a[1] * e[0]
    c = a[0] * e[0] + a[1] * e[1] + a[2] * e[2]
    s = math.sqrt(wx * wx + wy * wy + wz * wz)
    th = angle(s, c)
    f = -th / s if s > 1e-14 else 0.0
    return th, (f * wx, f * wy, f * wz), (wx, wy, wz), c, s


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _transport(y, w, c):
    """Carry y by the smallest rotation taking a onto e (w = a x e, c = a.e):
    R y = c y + w x y + w (w.y)/(1 + c)."""
    f = (w[0] * y[0] + w[1] * y[1] + w[2] * y[2]) / (1.0 + c)
    return (
        c * y[0] + (w[1] * y[2] - w[2] * y[1]) + f * w[0],
        c * y[1] + (w[2] * y[0] - w[0] * y[2]) + f * w[1],
        c * y[2] + (w[0] * y[1] - w[1] * y[0]) + f * w[2],
    )


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def beam_law(d, dv, dw, a_i, a_j, y_i, y_j, k, zeta, angle):
    """The beam law of the module docstring for one beam: chord ``d``, relative velocity ``dv``
    and spin ``dw`` (j minus i), world-frame end axes ``a_i``, ``a_j``, ``y_i``, ``y_j``,
    constants ``k`` (:class:`BeamConstants`), dashpot ratio ``zeta`` and angle rule ``angle``
    (:func:`series_angle` or :func:`exact_angle`); returns a :class:`BeamResponse`."""
    ln = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    inv = 1.0 / ln
    e = (d[0] * inv, d[1] * inv, d[2] * inv)
    th_i, ti, wi, ci, si = _end_angle(a_i, e, angle)
    th_j, tj, wj, cj, sj = _end_angle(a_j, e, angle)
    # twist: y axes carried onto the chord, relative rotation about e
    pi = _transport(y_i, wi, ci)
    pj = _transport(y_j, wj, cj)
    crx = pi[1] * pj[2] - pi[2] * pj[1]
    cry = pi[2] * pj[0] - pi[0] * pj[2]
    crz = pi[0] * pj[1] - pi[1] * pj[0]
    sp = crx * e[0] + cry * e[1] + crz * e[2]
    cp = pi[0] * pj[0] + pi[1] * pj[1] + pi[2] * pj[2]
    phi = angle(sp, cp)
    # axial force with dashpot, shear force balancing the end moments
    stretch = ln - k.l0
    vn = dv[0] * e[0] + dv[1] * e[1] + dv[2] * e[2]
    cax = zeta * k.c_ax
    fax = -k.k_ax * stretch - cax * vn
    sx = ti[0] + tj[0]
    sy = ti[1] + tj[1]
    sz = ti[2] + tj[2]
    g = 6.0 * k.k_b * inv
    f_j = (
        fax * e[0] + g * (sy * e[2] - sz * e[1]),
        fax * e[1] + g * (sz * e[0] - sx * e[2]),
        fax * e[2] + g * (sx * e[1] - sy * e[0]),
    )
    cr = zeta * k.c_rot
    rwx = cr * dw[0]
    rwy = cr * dw[1]
    rwz = cr * dw[2]
    kb = k.k_b
    tq = k.k_t * phi
    t_i = (
        -kb * (4.0 * ti[0] + 2.0 * tj[0]) + tq * e[0] + rwx,
        -kb * (4.0 * ti[1] + 2.0 * tj[1]) + tq * e[1] + rwy,
        -kb * (4.0 * ti[2] + 2.0 * tj[2]) + tq * e[2] + rwz,
    )
    t_j = (
        -kb * (2.0 * ti[0] + 4.0 * tj[0]) - tq * e[0] - rwx,
        -kb * (2.0 * ti[1] + 4.0 * tj[1]) - tq * e[1] - rwy,
        -kb * (2.0 * ti[2] + 4.0 * tj[2]) - tq * e[2] - rwz,
    )
    U = (
        0.5 * k.k_ax * stretch * stretch
        + 2.0
        * kb
        * (
            ti[0] * ti[0]
            + ti[1] * ti[1]
            + ti[2] * ti[2]
            + ti[0] * tj[0]
            + ti[1] * tj[1]
            + ti[2] * tj[2]
            + tj[0] * tj[0]
            + tj[1] * tj[1]
            + tj[2] * tj[2]
        )
        + 0.5 * k.k_t * phi * phi
    )
    p_damp = cax * vn * vn + (rwx * dw[0] + rwy * dw[1] + rwz * dw[2])
    ok = (
        (ci > 0.0)
        & (si < SERIES_SIN_MAX)
        & (cj > 0.0)
        & (sj < SERIES_SIN_MAX)
        & (cp > 0.0)
        & (sp < SERIES_SIN_MAX)
        & (sp > -SERIES_SIN_MAX)
    )
    return BeamResponse(f_j, t_i, t_j, U, p_damp, stretch / k.l0, th_i, th_j, ok)


@njit(cache=True, error_model="numpy")
def breaking_index(eps, th_i, th_j, eps_th, theta_th, tension_only):
    """f_b = (eps/eps_th)^2 + max(Theta_i, Theta_j)/Theta_th (docs/model.md 4) and whether the
    stretching term dominates.  With ``tension_only`` eps is replaced by max(eps, 0)."""
    e = eps
    if tension_only and e < 0.0:
        e = 0.0
    st = (e / eps_th) ** 2
    th = th_i if th_i > th_j else th_j
    bd = th / theta_th
    return st + bd, st >= bd
