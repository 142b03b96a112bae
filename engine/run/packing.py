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

import numpy as np

from ..model.beams import BeamArrays
from ..model.cpu_target import libm_power
from ..model.forces import Environment
from ..model.integrator import Stepper
from ..model.state import Particles, beam_state, particle_state, step_params
from ..version import source_digest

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


def _deposition(part, dt, material, mu_sed, L, g, skin=0.1) -> Stepper:
    """The deposition as the one integrator runs it: the spheres, no beams, the box's walls and
    gravity, the contact law with the protocol's damping ``ZETA_SED``, viscous friction ``GAMMA_SED``
    and mu_sed (whatever the material's friction law); no drag (the settling phase of :func:`sediment` sets ``env.decay``); the spheres'
    orientations are not integrated (no beam reads them)."""
    cutoff = 2.0 * float(part.radius.max()) + skin
    prm = step_params(material, dt=dt, zeta_b=0.0, cutoff=cutoff, skin=skin, breaking=False)
    prm = prm._replace(
        zeta_n=ZETA_SED, gamma_t=GAMMA_SED, mu=float(mu_sed), tension_only=True, rest_contact=False, spring=False
    )
    env = Environment(box=float(L), g=float(g), decay=1.0)
    return Stepper(particle_state(part, orientations=False), beam_state(BeamArrays.empty(), part.n), prm, skin, env)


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
    run = _deposition(part, dt, material, mu_sed, L, g)
    t_fall = math.sqrt(2.0 * height / g)
    fall_steps = int(1.2 * t_fall / dt)
    # drag rate DRAG_FACTOR / t_fall: a time scale of 1/30 of the fall time
    drag = run.env._replace(decay=math.exp(-DRAG_FACTOR / t_fall * dt))
    settled = False
    block = 500
    max_steps = fall_steps + SETTLE_STEPS
    while run.step < max_steps:
        if run.step >= fall_steps:
            run.env = drag
        run.run(block)
        if run.step >= fall_steps and np.abs(part.vel).max() < V_TOL * v_fall:
            settled = True
            break
    steps = run.step
    return part.pos.copy(), radius, steps, settled


def cut(pos, radius, H):
    """Keep spheres wholly below z = H; translate the box of centres to start at 0."""
    keep = pos[:, 2] + radius <= H
    p = pos[keep]
    return p - p.min(axis=0), radius[keep].copy()


def _cache_key(L, H, dd, mu_sed, seed, material) -> str:
    key = {
        "protocol": PROTOCOL_VERSION,
        "engine": source_digest("run.packing"),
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
