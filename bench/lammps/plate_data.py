"""fraglab's plate for LAMMPS: a data file of fraglab's own spheres, beams and impact, and
fraglab's material mapped onto the coefficients of LAMMPS's BPM bonds and granular Hertz.

Both codes then step the same spheres (the cut packing of ``fraglab.engine.run.packing``), the
same bonds (the Delaunay edges no longer than l_cut, ``fraglab.engine.model.beams``) and the same
impacted group with the same velocities (``fraglab.engine.run.impact``), all built by
``fraglab.engine.run.realisation.prepare`` as the step cases of bench/engine_throughput.py do.

Units are fraglab's (docs/model.md 1.1: <d> = rho_p = E_b = 1, t0 = <d> sqrt(rho_p/E_b)),
run in LAMMPS's dimensionless ``units lj``.  The mapping (LAMMPS names of
bond_style bpm/rotational with ``normalize yes``, averaged over the plate's beams, since
one LAMMPS bond type carries one set of coefficients):

* radial  K_r = <E_b A>            (f_r = K_r (r - r0)/r0 = k_ax (l - l_0), docs/model.md 3.2)
* shear   K_s = <12 E_b I / l_0^2> (f_s = K_s delta/r0: the clamped Euler-Bernoulli shear
  stiffness 12 E_b I / l_0^3 of docs/model.md 3.4)
* bend    K_b = <E_b I / l_0>, twist K_t = <G_b J / l_0> (docs/model.md 3.2)
* breaking: f_r,c = K_r eps_th (a pure stretch breaks at eps_th), f_s,c = K_s theta_th and
  tau_b,c = K_b theta_th (a shear or a relative rotation breaks at the end angle theta_th,
  docs/model.md 4); twist never breaks a beam in fraglab, so tau_t,c is unreachable
* bond dashpots: gamma_n = zeta_b <2 sqrt(k_ax m_ij)>, gamma_r = gamma_t = zeta_b
  <2 sqrt(k_b I_ij)> (docs/model.md 3.5; zeta_b = 0 in the dynamic phase of the step cases)
* Hertz: ``hertz/material E_p e nu_p`` (the same E* = E_p / (2 (1 - nu_p^2)) as docs/model.md
  5.2) with ``damping tsuji``, whose eta_n = alpha(e) sqrt(m_eff (4/3) E* a) equals fraglab's
  2 zeta_n sqrt(m_eff 2 E* a) (docs/model.md 5.3) when alpha(e) = 2 zeta_n sqrt(3/2);
  ``tangential linear_nohistory x mu`` (viscous-Coulomb, no spring, docs/model.md 5.4), with x
  set so that x eta_n = gamma_t m_eff for two mean spheres at an overlap of XI_REF;
  ``limit_damping`` (a contact never pulls).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

#: Overlap [<d>] at which LAMMPS's tangential viscosity (a multiple of its normal damping,
#: which grows with the overlap) is matched to fraglab's constant gamma_t m_eff.
XI_REF = 0.01
#: A breaking limit no bond reaches (fraglab's rule has no twist term).
UNREACHABLE = 1.0e20
#: Tsuji's alpha(e) of LAMMPS's pair granular ``damping tsuji``, coefficients of e^0 .. e^6.
TSUJI_ALPHA = (1.2728, -4.2783, 11.087, -22.348, 27.467, -18.022, 4.8218)


def tsuji_restitution(alpha: float) -> float:
    """The restitution coefficient e in [0, 1] with alpha(e) = ``alpha`` (LAMMPS's tsuji
    damping takes e and computes alpha from it)."""
    poly = np.polynomial.Polynomial(TSUJI_ALPHA)
    if not poly(1.0) < alpha < poly(0.0):
        raise ValueError(f"alpha = {alpha}: must lie in ({poly(1.0):.4g}, {poly(0.0):.4g})")
    return float(brentq(lambda e: poly(e) - alpha, 0.0, 1.0, xtol=1e-12))


def bond_coeff(beams, material, zeta_b: float) -> list[float]:
    """The 12 coefficients of ``bond_coeff 1`` for bond_style bpm/rotational ``normalize yes``:
    K_r K_s K_t K_b f_r,c f_s,c tau_t,c tau_b,c gamma_n gamma_s gamma_r gamma_t."""
    k_r = float(np.mean(beams.k_ax * beams.l0))
    k_s = float(np.mean(12.0 * beams.k_b / beams.l0))
    k_t = float(np.mean(beams.k_t))
    k_b = float(np.mean(beams.k_b))
    g_n = zeta_b * float(np.mean(beams.c_ax))
    g_rot = zeta_b * float(np.mean(beams.c_rot))
    return [
        k_r,
        k_s,
        k_t,
        k_b,
        k_r * material.eps_th,
        k_s * material.theta_th,
        UNREACHABLE,
        k_b * material.theta_th,
        g_n,
        0.0,
        g_rot,
        g_rot,
    ]


def pair_coeff(material) -> str:
    """The ``pair_coeff * *`` arguments of pair_style granular for fraglab's Hertz contacts."""
    e = tsuji_restitution(2.0 * material.zeta_n * math.sqrt(1.5))
    m_eff = 0.5 * material.rho_p * math.pi / 6.0  # two mean spheres, d = 1
    r_eff = 0.25
    eta_n = 2.0 * material.zeta_n * math.sqrt(m_eff * 2.0 * material.E_star * math.sqrt(r_eff * XI_REF))
    x_t = material.gamma_t * m_eff / eta_n
    return (
        f"hertz/material {material.E_p!r} {e:.10g} {material.nu_p!r} damping tsuji "
        f"tangential linear_nohistory {x_t:.10g} {material.mu!r} limit_damping"
    )


def write_coeffs(path: str, beams, material, zeta_b: float) -> None:
    """The LAMMPS lines that plate.in includes: bond and pair coefficients."""
    bond = " ".join(f"{v:.10g}" for v in bond_coeff(beams, material, zeta_b))
    with open(path, "w") as f:
        f.write(f"bond_coeff 1 {bond}\npair_coeff * * {pair_coeff(material)}\n")


def write_data(path: str, part, beams, rho_p: float, title: str) -> None:
    """A data file for atom_style bpm/sphere: Atoms (id mol type diameter density x y z),
    Velocities (id vx vy vz wx wy wz) and Bonds (id type i j), ids from 1."""
    n, b = part.n, beams.n
    ids = np.arange(1, n + 1)
    lo, hi = part.pos.min(axis=0) - 2.0, part.pos.max(axis=0) + 2.0
    with open(path, "w") as f:
        f.write(f"{title}\n\n{n} atoms\n1 atom types\n{b} bonds\n1 bond types\n\n")
        for k, ax in enumerate("xyz"):
            f.write(f"{lo[k]:.17g} {hi[k]:.17g} {ax}lo {ax}hi\n")
        f.write("\nAtoms # bpm/sphere\n\n")
        atoms = np.column_stack([ids, np.ones(n), np.ones(n), 2.0 * part.radius, np.full(n, rho_p), part.pos])
        np.savetxt(f, atoms, fmt=["%d", "%d", "%d", "%.17g", "%.17g", "%.17g", "%.17g", "%.17g"])
        f.write("\nVelocities\n\n")
        np.savetxt(f, np.column_stack([ids, part.vel, part.omega]), fmt=["%d"] + ["%.17g"] * 6)
        f.write("\nBonds\n\n")
        bonds = np.column_stack([np.arange(1, b + 1), np.ones(b), beams.i + 1, beams.j + 1])
        np.savetxt(f, bonds, fmt="%d")
