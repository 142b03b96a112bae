"""Random sphere packing by gravity deposition, cut to L x L x H (docs/model.md 2).

Protocol (docs/model.md 2.2-2.4; choice 3 of docs/model.md 11):

1. N_gen = 0.64 L^2 (H + 2) / (pi <d^3>/6) spheres with diameters uniform in
   [1 - dd/2, 1 + dd/2] are placed in random order on a jittered cubic lattice of
   spacing 1.15 <d> (solid fraction ~ 0.34, never overlapping) above the floor of a
   box with walls at x = 0, L, y = 0, L, z = 0, with small random velocities.
2. They fall under gravity g along -z with the engine's own Hertz contacts (with
   normal damping ``ZETA_SED`` and viscous-Coulomb friction mu_sed, default 0.1)
   against each other and the walls.  g is set so that the weight of the whole
   column gives overlaps of about ``XI_TARGET`` = 4e-3 <d> at the floor
   (a target of 1e-3 would also do; the overlaps only enter the beams' stress-free
   reference state, so 4e-3 is harmless and twice as fast); the time step
   resolves the Hertz collision of the fastest fall (>= 15 steps per contact).
   The spheres start with a common downward 'pouring' velocity of half the
   free-fall speed plus 10 % random velocities.
3. After the free fall (1.2 fall times) a viscous drag (rate 30 / fall time) is
   switched on and the run stops when every particle is slower than ``V_TOL`` =
   2 % of the free-fall speed sqrt(2 g h), or at a cap of ``SETTLE_STEPS`` more
   steps (the ``settled`` flag records which).  Choice (docs/model.md 2.3): a
   kinetic energy below, say, 1e-10 m g <d> is never reached: with viscous-Coulomb
   friction (no tangential spring, docs/model.md 5.4) a pile never stops creeping: under the drag its
   speeds level off near 1 % of the fall speed, i.e. a few 1e-4 <d> per t0, and
   the geometry no longer changes on any length that matters here.
4. Cut: keep spheres with z + R <= H (the top face is rough, the others flat);
   translate so that the bounding box of the centres starts at the origin.

Packings are cached on disk (``cache_dir()/packings``) by a hash of their
parameters, the protocol version, the digest of the code that builds them
(:func:`fraglab.engine.version.source_digest` of this module and what it imports: a packing
made by other code is never reused, while an edit of the dynamics keeps them) and the seed,
so a sweep does not regenerate them.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .beam_block import N_FORCE
from .contacts import contact_pass
from .cpu_target import libm_power
from .hertz import pair_contact
from .neighbours import PairList, build_pairs, max_displacement_sq
from .state import BeamState, PairState, Particles, ParticleState, StepParams
from .version import source_digest

PROTOCOL_VERSION = "sediment-1"
ZETA_SED = 0.3
#: the deposition's tangential viscous coefficient [1/t0]: a constant of the protocol, not the
#: material's gamma_t, so that a variant of the impact's contact law keeps its packings (and c)
GAMMA_SED = 1.0
XI_TARGET = 4e-3
SPACING = 1.15
V_TOL = 0.02  # settled: every speed below V_TOL times the free-fall speed
SETTLE_STEPS = 30000  # step cap after the free fall
DRAG_FACTOR = 30.0  # drag rate after the fall, in units of 1 / fall time


@dataclass(frozen=True)
class Packing:
    """A cut packing: centres (N, 3) with the box of centres starting at 0, radii (N,)."""

    pos: np.ndarray
    radius: np.ndarray
    L: float
    H: float
    seed: int
    sediment_steps: int
    settled: bool
    build_time: float

    @property
    def n(self) -> int:
        return int(self.radius.size)

    @property
    def packing_fraction(self) -> float:
        """Particle volume over L^2 H (the effective fill of docs/model.md 2.5)."""
        return float((4.0 / 3.0) * math.pi * libm_power(self.radius, 3).sum() / (self.L * self.L * self.H))

    def bulk_packing_fraction(self, margin: float = 2.0) -> float:
        """Solid fraction of the slab more than ``margin`` from every face (centres inside)."""
        lo = self.pos.min(axis=0) + margin
        hi = self.pos.max(axis=0) - margin
        if np.any(hi <= lo):
            return float("nan")
        inside = np.all((self.pos > lo) & (self.pos < hi), axis=1)
        return float((4.0 / 3.0) * math.pi * libm_power(self.radius[inside], 3).sum() / np.prod(hi - lo))


def cache_dir() -> str:
    """Root of fraglab's on-disk caches: $FRAGLAB_CACHE or ~/.cache/fraglab."""
    d = os.environ.get("FRAGLAB_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "fraglab")
    os.makedirs(d, exist_ok=True)
    return d


@njit(cache=True, error_model="numpy")
def _walls(P, prm, L):
    """Hertz contacts with the planes x = 0, x = L, y = 0, y = L, z = 0 (R_eff = R, m_eff = m)."""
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
            fx, fy, fz, ftx, fty, ftz, _, _ = pair_contact(xi, (nx, ny, nz), (vcx, vcy, vcz), R, mass[p], prm)
            force[p, 0] -= fx
            force[p, 1] -= fy
            force[p, 2] -= fz
            torque[p, 0] -= R * (ny * ftz - nz * fty)
            torque[p, 1] -= R * (nz * ftx - nx * ftz)
            torque[p, 2] -= R * (nx * fty - ny * ftx)


@njit(cache=True, parallel=True, error_model="numpy")
def _sed_kick_drift(pos, vel, omg, force, torque, mass, inertia, dt, drag):
    f = math.exp(-drag * dt)
    for p in prange(pos.shape[0]):
        a = 0.5 * dt / mass[p]
        c = 0.5 * dt / inertia[p]
        for k in range(3):
            vel[p, k] = (vel[p, k] + a * force[p, k]) * f
            omg[p, k] = (omg[p, k] + c * torque[p, k]) * f
            pos[p, k] += dt * vel[p, k]


@njit(cache=True, error_model="numpy")
def _sed_forces(P, B, C, prm, wall, sinks):
    """Gravity, sphere-sphere and wall contacts; ``sinks`` (3,) takes the contact pass's
    dissipation ledger, which the deposition does not use."""
    force = P.force
    torque = P.torque
    mass = P.mass
    g = wall.g
    for p in range(force.shape[0]):
        force[p, 0] = 0.0
        force[p, 1] = 0.0
        force[p, 2] = -mass[p] * g
        torque[p, 0] = 0.0
        torque[p, 1] = 0.0
        torque[p, 2] = 0.0
    contact_pass(P, B, C, prm, sinks)
    _walls(P, prm, wall.L)


@njit(cache=True, error_model="numpy")
def _sediment_block(nsteps, P, B, C, prm, wall):
    """Deposition steps (velocity Verlet with the exponential drag ``wall.drag``); returns
    steps done, or -(steps done) - 1 if the pair list overflowed."""
    sinks = np.zeros(3)
    pos = P.pos
    vel = P.vel
    omg = P.omg
    force = P.force
    torque = P.torque
    mass = P.mass
    inertia = P.inertia
    dt = prm.dt
    for s in range(nsteps):
        _sed_kick_drift(pos, vel, omg, force, torque, mass, inertia, dt, wall.drag)
        if max_displacement_sq(pos, C.pos_ref) > prm.half_skin_sq:
            cnt = build_pairs(
                pos, prm.cutoff, C.nb_ptr, C.nb_other, C.nb_beam, C.pair_i, C.pair_j, C.pair_beam, C.pos_ref
            )
            if cnt > C.pair_i.size:
                return -s - 1
            C.meta[0] = cnt
        _sed_forces(P, B, C, prm, wall, sinks)
        a = 0.5 * dt
        for p in range(pos.shape[0]):
            for k in range(3):
                vel[p, k] += a * force[p, k] / mass[p]
                omg[p, k] += a * torque[p, k] / inertia[p]
    return nsteps


class _Deposition(NamedTuple):
    """The deposition's own scalars: the box side L of the walls, gravity g, the drag rate."""

    L: float
    g: float
    drag: float


def _deposition_states(part, pl, dt, material, mu_sed):
    """The named states of :mod:`fraglab.engine.state` for the deposition: the spheres (no
    rotations are integrated), no beams, the pair list and the contact law's parameters."""
    n = part.n
    P = ParticleState(
        pos=part.pos,
        vel=part.vel,
        quat=part.quat,
        omg=part.omega,
        rot=np.zeros((0, 9)),
        radius=part.radius,
        mass=part.mass,
        inertia=part.inertia,
        force=np.zeros((n, 3)),
        torque=np.zeros((n, 3)),
    )
    none_i = np.zeros(0, np.int64)
    B = BeamState(
        i=none_i,
        j=none_i,
        intact=np.zeros(0, np.uint8),
        blocked=np.zeros(0),
        ft=np.zeros((0, N_FORCE)),
        inc_ptr=np.zeros(n + 1, np.int64),
        inc_beam=none_i,
        break_step=none_i,
        break_mode=np.zeros(0, np.int8),
        w_damp=np.zeros(0),
        e_break=np.zeros(0),
    )
    prm = StepParams(
        dt=dt,
        zeta_b=0.0,
        eps_th=material.eps_th,
        theta_th=material.theta_th,
        e_star=material.E_star,
        zeta_n=ZETA_SED,
        gamma_t=GAMMA_SED,
        mu=mu_sed,
        cutoff=pl.cutoff,
        half_skin_sq=pl.half_skin_sq,
        relax_factor=1.0,
        tension_only=True,
        breaking=False,
        rest_contact=False,
    )
    return P, B, _pair_state(pl), prm


def _pair_state(pl):
    """The pair list ``pl`` as a :class:`~fraglab.engine.state.PairState` (no beams)."""
    return PairState(
        pair_i=pl.pair_i,
        pair_j=pl.pair_j,
        pair_beam=pl.pair_beam,
        meta=np.array([pl.n_pairs, 1], np.int64),
        pos_ref=pl.pos_ref,
        nb_ptr=pl.nb_ptr,
        nb_other=pl.nb_other,
        nb_beam=pl.nb_beam,
    )


def _initial_positions(rng, n, L, spacing=SPACING):
    """Random order on a jittered cubic lattice of ``spacing`` (never overlapping for d <= 1.1)."""
    m = int(math.floor((L - 1.1) / spacing)) + 1
    layers = int(math.ceil(n / (m * m)))
    ix, iy, iz = np.meshgrid(np.arange(m), np.arange(m), np.arange(layers), indexing="ij")
    sites = np.stack([ix.ravel(), iy.ravel(), iz.ravel()], axis=1).astype(float)
    sites = sites[np.lexsort((sites[:, 1], sites[:, 0], sites[:, 2]))][:n]  # fill from the bottom
    offset = 0.5 * (L - (m - 1) * spacing)
    jitter = (spacing - 1.1) / 2
    pos = offset + sites * spacing + rng.uniform(-jitter, jitter, sites.shape)
    pos[:, 2] = 0.6 + sites[:, 2] * spacing + rng.uniform(-jitter, jitter, n)
    return pos


def sediment(L, H, dd, mu_sed, seed, material):
    """Run the deposition and return the uncut (pos, radius, steps, settled)."""
    ss = np.random.SeedSequence(seed)
    rng = np.random.default_rng(ss.spawn(1)[0])
    mean_vol = math.pi / 6.0 * (1.0 + dd**2 / 4.0)  # pi <d^3>/6 for a uniform spread
    n = int(math.ceil(0.64 * L * L * (H + 2.0) / mean_vol))
    radius = 0.5 * rng.uniform(1.0 - dd / 2, 1.0 + dd / 2, n)
    pos = _initial_positions(rng, n, L)
    part = Particles.at_rest(pos, radius, material.rho_p)
    mbar = float(part.mass.mean())
    e_star = material.E_star
    height = float(pos[:, 2].max())
    column = 0.64 * (H + 2.0)  # settled column height
    f_target = (4.0 / 3.0) * e_star * math.sqrt(0.25) * XI_TARGET**1.5
    g = f_target / (mbar * column * 1.5)
    v_fall = math.sqrt(2.0 * g * height)
    k = (4.0 / 3.0) * e_star * math.sqrt(0.25)
    m_eff = 0.5 * mbar
    t_c = 3.218 * (m_eff / k) ** 0.4 * max(v_fall, 1e-12) ** -0.2
    dt = t_c / 15.0
    part.vel[:] = rng.normal(0.0, 0.1 * v_fall, (n, 3))
    part.vel[:, 2] -= 0.5 * v_fall
    skin = 0.1
    empty = np.zeros(0, np.int64)
    pl = PairList(n, empty, empty, 2.0 * radius.max() + skin, skin)
    pl.build(part.pos)
    P, B, C, prm = _deposition_states(part, pl, dt, material, mu_sed)
    _sed_forces(P, B, C, prm, _Deposition(L=float(L), g=float(g), drag=0.0), np.zeros(3))
    t_fall = math.sqrt(2.0 * height / g)
    fall_steps = int(1.2 * t_fall / dt)
    # drag rate DRAG_FACTOR / t_fall: a time scale of 1/30 of the fall time
    drag_rate = DRAG_FACTOR / t_fall
    steps = 0
    settled = False
    block = 500
    max_steps = fall_steps + SETTLE_STEPS
    while steps < max_steps:
        wall = _Deposition(L=float(L), g=float(g), drag=0.0 if steps < fall_steps else drag_rate)
        done = _sediment_block(block, P, B, C, prm, wall)
        if done < 0:
            steps += -done - 1
            pl.build(part.pos)
            C = _pair_state(pl)
            continue
        steps += done
        if steps >= fall_steps:
            if np.abs(part.vel).max() < V_TOL * v_fall:
                settled = True
                break
    return part.pos.copy(), radius, steps, settled


def cut(pos, radius, H):
    """Keep spheres wholly below z = H; translate the box of centres to start at 0."""
    keep = pos[:, 2] + radius <= H
    p = pos[keep]
    return p - p.min(axis=0), radius[keep].copy()


def _cache_key(L, H, dd, mu_sed, seed, material) -> str:
    key = {
        "protocol": PROTOCOL_VERSION,
        "engine": source_digest("packing"),
        "L": float(L),
        "H": float(H),
        "dd": float(dd),
        "mu_sed": float(mu_sed),
        "seed": int(seed),
        "E_p": material.E_p,
        "nu_p": material.nu_p,
        "rho_p": material.rho_p,
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:32]


def make_packing(sample, seed, material, use_cache=True) -> Packing:
    """The cut packing for ``sample`` (SampleSpec) and ``seed``, from the disk cache if present."""
    key = _cache_key(sample.L, sample.H, sample.dd, sample.mu_sed, seed, material)
    path = os.path.join(cache_dir(), "packings", key + ".npz")
    if use_cache and os.path.exists(path):
        try:
            with np.load(path) as z:
                return Packing(
                    pos=z["pos"],
                    radius=z["radius"],
                    L=sample.L,
                    H=sample.H,
                    seed=seed,
                    sediment_steps=int(z["steps"]),
                    settled=bool(z["settled"]),
                    build_time=0.0,
                )
        except (OSError, KeyError, ValueError):
            pass  # unreadable cache entry: rebuild and overwrite
    t0 = time.perf_counter()
    pos, radius, steps, settled = sediment(sample.L, sample.H, sample.dd, sample.mu_sed, seed, material)
    pos, radius = cut(pos, radius, sample.H)
    build = time.perf_counter() - t0
    if use_cache:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        tmp = f"{path}.{os.getpid()}.tmp.npz"
        np.savez(tmp, pos=pos, radius=radius, steps=steps, settled=settled)
        os.replace(tmp, path)
    return Packing(
        pos=pos,
        radius=radius,
        L=sample.L,
        H=sample.H,
        seed=seed,
        sediment_steps=steps,
        settled=settled,
        build_time=build,
    )
