"""Hertz contact between unbonded spheres (docs/model.md 5).

Scalar force laws as small ``@njit`` functions; the loops live in
:mod:`fraglab.engine.model.dynamics`.  With overlap xi = R_i + R_j - |r_j - r_i| > 0,
1/R_eff = 1/R_i + 1/R_j, m_eff = m_i m_j / (m_i + m_j):

* elastic normal force  F_el = (4/3) E* sqrt(R_eff) xi^(3/2)
* normal damping        F_d = -c_n v_n, c_n = 2 zeta_n sqrt(m_eff k_n), k_n = 2 E* sqrt(R_eff xi)
* F_n = max(0, F_el + F_d)  (never attractive)
* friction ``"viscous"`` (default): viscous-Coulomb, no tangential spring:
  F_t = -min(gamma_t m_eff |v_t|, mu F_n) v_t / |v_t|
* friction ``"spring"``: a Hertz-Mindlin tangential spring with the pair's history xi_t
  (Mindlin 1949; Cundall & Strack 1979), :func:`spring_friction`:
  F_t = -k_t xi_t - c_t v_t, k_t = 2 (1 - nu_p)/(2 - nu_p) k_n, c_t = 2 zeta_n sqrt(m_eff k_t),
  |F_t| <= mu F_n (at the cap the spring slips: xi_t = -F_t / k_t)
* elastic energy        U = (8/15) E* sqrt(R_eff) xi^(5/2) = (2/5) F_el xi (and the spring's
  k_t |xi_t|^2 / 2)

E* = E_p / (2 (1 - nu_p^2)) for identical spheres (the standard Hertz value; [C08]
prints E_p/(1 - nu^2), which is only a rescaling of E_p, docs/model.md 5.2).
A sphere against a flat wall uses R_eff = R and m_eff = m.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, error_model="numpy")
def hertz_normal(xi, r_eff, m_eff, vn, e_star, zeta_n):
    """(F_n, F_el, U) for overlap ``xi`` > 0 and normal rate ``vn`` (negative when approaching):
    the normal force magnitude F_n >= 0, its elastic part F_el and the elastic energy
    U = int_0^xi F_el = (2/5) F_el xi = (8/15) E* sqrt(R_eff) xi^(5/2)."""
    sq = math.sqrt(r_eff * xi)
    f_el = (4.0 / 3.0) * e_star * sq * xi
    k_n = 2.0 * e_star * sq
    f = f_el - 2.0 * zeta_n * math.sqrt(m_eff * k_n) * vn
    return (f if f > 0.0 else 0.0), f_el, 0.4 * f_el * xi


@njit(cache=True, error_model="numpy")
def friction_scale(vt_norm, fn, m_eff, gamma_t, mu):
    """Magnitude of the viscous-Coulomb tangential force: min(gamma_t m_eff |v_t|, mu F_n)."""
    a = gamma_t * m_eff * vt_norm
    b = mu * fn
    return a if a < b else b


@njit(cache=True, error_model="numpy")
def pair_contact(xi, n, vc, r_eff, m_eff, prm):
    """Total contact force on j (F_n n + F_t) for overlap ``xi``, unit normal ``n`` (from i to
    j) and contact velocity ``vc`` of j relative to i (3-tuples); ``prm`` carries the
    material's e_star, zeta_n, gamma_t and mu (:class:`~fraglab.engine.model.state.StepParams`).

    Returns (fx, fy, fz, tx, ty, tz, p_n, p_t, u) where (tx, ty, tz) = F_t, the tangential
    part, from which the caller forms the torques -R_i n x F_t and -R_j n x F_t,
    p_n = -(F_n - F_el) v_n >= 0, p_t = -F_t . v_t >= 0 are the powers dissipated by the
    normal damping (including the no-tension clip) and by friction (energy ledger,
    docs/model.md 9.7), and u is the contact's elastic energy (9.5).
    """
    nx, ny, nz = n
    vcx, vcy, vcz = vc
    vn = vcx * nx + vcy * ny + vcz * nz
    fn, f_el, u = hertz_normal(xi, r_eff, m_eff, vn, prm.e_star, prm.zeta_n)
    vtx = vcx - vn * nx
    vty = vcy - vn * ny
    vtz = vcz - vn * nz
    vt = math.sqrt(vtx * vtx + vty * vty + vtz * vtz)
    ftx = 0.0
    fty = 0.0
    ftz = 0.0
    if vt > 1e-300 and fn > 0.0:
        s = friction_scale(vt, fn, m_eff, prm.gamma_t, prm.mu) / vt
        ftx = -s * vtx
        fty = -s * vty
        ftz = -s * vtz
    p_n = -(fn - f_el) * vn
    p_t = -(ftx * vtx + fty * vty + ftz * vtz)
    return fn * nx + ftx, fn * ny + fty, fn * nz + ftz, ftx, fty, ftz, p_n, p_t, u


@njit(cache=True, error_model="numpy")
def _into_plane(sx, sy, sz, nx, ny, nz):
    """(sx, sy, sz) turned into the plane normal to n, its length kept (the contact rotated)."""
    s2 = sx * sx + sy * sy + sz * sz
    if s2 == 0.0:
        return sx, sy, sz
    sn = sx * nx + sy * ny + sz * nz
    sx -= sn * nx
    sy -= sn * ny
    sz -= sn * nz
    t2 = sx * sx + sy * sy + sz * sz
    if t2 == 0.0:
        return 0.0, 0.0, 0.0
    f = math.sqrt(s2 / t2)
    return sx * f, sy * f, sz * f


@njit(cache=True, error_model="numpy")
def spring_friction(shear, k, n, vt, fn, xi, r_eff, m_eff, prm, moved=True):
    """Tangential force of the Hertz-Mindlin spring of pair ``k`` (friction ``"spring"``).

    Its tangential elastic displacement xi_t (``shear[k, 0:3]``) is turned into the current
    tangent plane, length kept, and grows by v_t dt (v_t at the half step: the displacement of
    the step's drift).  F_t = -k_t xi_t - c_t v_t with k_t = kt_ratio k_n, k_n = 2 E*
    sqrt(R_eff xi) the Hertz normal stiffness, c_t = 2 zeta_n sqrt(m_eff k_t).  Where
    |F_t| > mu F_n it is cut to mu F_n and the spring slips to xi_t = -F_t / k_t (Cundall &
    Strack 1979).  The row keeps the spring's energy U_t = k_t |xi_t|^2 / 2 (column 3) and
    F_t (columns 4-6).

    Returns (ftx, fty, ftz, p_t, u_t), p_t dt the energy dissipated in the step: the work the
    tangential force took from the pair, by the trapezoid rule over the step like the
    integrator's, -(F_t,old + F_t) . v_t dt / 2, less what the spring gained, U_t - U_t,old
    (zero while a spring of constant k_t sticks; mu F_n |v_t| dt in steady sliding; the
    change of U_t with k_t, which follows the normal overlap, included: the ledger closes,
    docs/model.md 9.7).  ``moved`` False (the forces of the initial state, before any step):
    the spring does not grow and nothing is booked."""
    nx, ny, nz = n
    vtx, vty, vtz = vt
    dt = prm.dt
    kt = prm.kt_ratio * 2.0 * prm.e_star * math.sqrt(r_eff * xi)
    sx, sy, sz = _into_plane(shear[k, 0], shear[k, 1], shear[k, 2], nx, ny, nz)
    if moved:
        sx += vtx * dt
        sy += vty * dt
        sz += vtz * dt
    ct = 2.0 * prm.zeta_n * math.sqrt(m_eff * kt)
    fx = -kt * sx - ct * vtx
    fy = -kt * sy - ct * vty
    fz = -kt * sz - ct * vtz
    f2 = fx * fx + fy * fy + fz * fz
    cap = prm.mu * fn
    if f2 > cap * cap:
        c = cap / math.sqrt(f2)
        fx *= c
        fy *= c
        fz *= c
        sx = -fx / kt
        sy = -fy / kt
        sz = -fz / kt
    u = 0.5 * kt * (sx * sx + sy * sy + sz * sz)
    work = -0.5 * ((shear[k, 4] + fx) * vtx + (shear[k, 5] + fy) * vty + (shear[k, 6] + fz) * vtz) * dt
    loss = work - (u - shear[k, 3]) if moved else 0.0
    shear[k, 0] = sx
    shear[k, 1] = sy
    shear[k, 2] = sz
    shear[k, 3] = u
    shear[k, 4] = fx
    shear[k, 5] = fy
    shear[k, 6] = fz
    return fx, fy, fz, loss / dt, u


@njit(cache=True, error_model="numpy")
def pair_contact_spring(xi, n, vc, r_eff, m_eff, prm, shear, k, moved=True):
    """:func:`pair_contact` with the tangential spring of pair ``k`` (:func:`spring_friction`)
    in place of the viscous-Coulomb friction (``moved`` as there); the same returns, u including
    the spring's energy."""
    nx, ny, nz = n
    vcx, vcy, vcz = vc
    vn = vcx * nx + vcy * ny + vcz * nz
    fn, f_el, u = hertz_normal(xi, r_eff, m_eff, vn, prm.e_star, prm.zeta_n)
    vt = (vcx - vn * nx, vcy - vn * ny, vcz - vn * nz)
    ftx, fty, ftz, p_t, u_t = spring_friction(shear, k, n, vt, fn, xi, r_eff, m_eff, prm, moved)
    p_n = -(fn - f_el) * vn
    return fn * nx + ftx, fn * ny + fty, fn * nz + ftz, ftx, fty, ftz, p_n, p_t, u + u_t


def hertz_collision_time(m_eff, r_eff, e_star, v_rel):
    """Duration of an undamped head-on Hertz collision at relative speed ``v_rel``.

    With F = k xi^(3/2), k = (4/3) E* sqrt(R_eff), energy conservation gives the
    largest overlap xi_m = (5 m_eff v^2 / (4 k))^(2/5) and the duration
    t_c = 2 (xi_m / v) * I,  I = int_0^1 (1 - x^(5/2))^(-1/2) dx = (2/5) B(2/5, 1/2) = 1.4716
    (Landau & Lifshitz, Theory of Elasticity, section 9; Poeschel & Schwager eq. 3.23).
    """
    from scipy.special import beta

    k = (4.0 / 3.0) * e_star * math.sqrt(r_eff)
    xi_m = (5.0 * m_eff * v_rel**2 / (4.0 * k)) ** 0.4
    return 2.0 * xi_m / v_rel * 0.4 * beta(0.4, 0.5)
