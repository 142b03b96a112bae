"""Synthetic sweeps with a known structure, for tests, benchmarks and demos (no engine).

``synthetic_point(H, v0, R)`` makes R realisations of a plate of N = phi L^2 H / (pi/6)
particles: fragments of size s drawn from P(s) ~ s^-tau exp(-s/s*) until a damaged
fraction f(v0) = 1 - exp(-(v0/v_c)^3) of the particles is used; the rest is one
residual fragment.  s* = 0.3 N (v_c/v0)^2 and v_c(H) = v_c3 (H/3)^alpha, so <M2/M1>
has a maximum near v_c.  Masses are s m_p with a relative scatter 0.043/sqrt(s) (the
+-2.5 % diameter spread).  Classes are random with fixed probabilities.  This is a toy
for exercising the code, not a physical model.
"""

from __future__ import annotations

import hashlib

import numpy as np

from .point import PointData


def _sizes(rng, N, f_damage, tau, s_star):
    target = int(round(f_damage * N))
    support = np.arange(1, N + 1, dtype=np.float64)
    w = support ** (-tau) * np.exp(-support / max(s_star, 1.0))
    cdf = np.cumsum(w)
    cdf /= cdf[-1]
    out, used = [], 0
    while used < target:
        batch = np.searchsorted(cdf, rng.random(64)) + 1
        for s in batch:
            s = int(min(s, target - used))
            out.append(s)
            used += s
            if used >= target:
                break
    rest = N - used
    if rest > 0:
        out.append(rest)
    return np.sort(np.array(out, dtype=np.int64))[::-1]


def synthetic_point(
    H: float,
    v0: float,
    realisations: int,
    *,
    L: float = 30.0,
    tau: float = 1.8,
    v_c3: float = 0.2,
    alpha: float = 0.3,
    seed: int = 0,
    class_p=(0.5, 0.4, 0.1),
) -> PointData:
    """One synthetic point (see module docstring); deterministic for a given seed."""
    rng = np.random.default_rng([int(seed), int(round(1000 * H)), int(round(1e6 * v0))])
    N = int(round(0.6 * L * L * H / (np.pi / 6)))
    v_c = v_c3 * (H / 3.0) ** alpha
    f = 1.0 - np.exp(-((v0 / v_c) ** 3))
    s_star = 0.3 * N * (v_c / v0) ** 2
    masses, sizes, classes = [], [], []
    mp = np.pi / 6
    for _ in range(realisations):
        s = _sizes(rng, N, f, tau, s_star)
        m = s * mp * (1.0 + 0.043 / np.sqrt(s) * rng.standard_normal(s.size))
        o = np.argsort(-m, kind="stable")
        s, m = s[o], m[o]
        c = rng.choice(3, size=s.size, p=class_p).astype(np.int8)
        c[0] = 2  # the residue spans the sample
        masses.append(m)
        sizes.append(s)
        classes.append(c)
    p = PointData.from_arrays(
        H, v0, masses, sizes=sizes, classes=classes, total_mass=[m.sum() for m in masses], mean_particle_mass=mp
    )
    p.realisations["total_mass"] = np.array([m.sum() for m in masses])
    p.realisations["mean_particle_mass"] = p.realisations["total_mass"] / N
    p.realisations["n_particles"][:] = N
    p.realisations["n_beams"][:] = 6 * N
    p.realisations["n_broken"][:] = np.array([int(6 * N * f * 0.5)] * realisations)
    p.realisations["seed"] = np.arange(realisations, dtype=np.int64) + 1000 * int(seed)
    p.realisations["spec_hash"] = np.array(
        [hashlib.sha256(f"{seed}/{H}/{v0}/{r}".encode()).hexdigest() for r in range(realisations)], dtype=object
    )
    p.realisations["model_version"] = np.array(["synthetic"] * realisations, dtype=object)
    p.realisations["stop_reason"] = np.array(["relaxed"] * realisations, dtype=object)
    return p


def synthetic_sweep(
    Hs=(3.0, 5.0), v0s=(0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5), realisations: int = 20, **kw
) -> list[PointData]:
    return [synthetic_point(H, v, realisations, **kw) for H in Hs for v in v0s]


# ----------------------------------------------------------------------------------------
# samples with a known exponent (tests of the estimators in .tau, .gof, .compare)


def discrete_power_law(rng, n: int, tau: float, s_max: int = 10000, s_star: float | None = None) -> np.ndarray:
    """n exact samples of P(s) ~ s^-tau (times exp(-s/s_star)) on s = 1 .. s_max."""
    s = np.arange(1, int(s_max) + 1, dtype=np.float64)
    w = s ** (-float(tau)) * (np.exp(-s / s_star) if s_star else 1.0)
    cdf = np.cumsum(w)
    cdf /= cdf[-1]
    return (np.searchsorted(cdf, rng.random(int(n)), side="right") + 1).astype(np.int64)


def with_debris(rng, s: np.ndarray, singles_fraction: float = 0.8) -> np.ndarray:
    """Add single spheres (s = 1) until they are ``singles_fraction`` of all fragments (a
    debris peak on top of whatever s = 1 count ``s`` already has), shuffled."""
    s = np.asarray(s, dtype=np.int64)
    rest = s[s > 1]
    n1 = int(round(singles_fraction / (1 - singles_fraction) * rest.size))
    out = np.concatenate([rest, np.ones(n1, dtype=np.int64)])
    rng.shuffle(out)
    return out


def discrete_lognormal(rng, n: int, mu: float, sigma: float, s_max: int = 10000) -> np.ndarray:
    """n samples of round(exp(N(mu, sigma))) kept in 1 .. s_max."""
    out = np.zeros(0, dtype=np.int64)
    while out.size < n:
        x = np.rint(np.exp(rng.normal(mu, sigma, 2 * int(n)))).astype(np.int64)
        out = np.concatenate([out, x[(x >= 1) & (x <= s_max)]])
    return out[: int(n)]


def sizes_point(sizes_per_realisation, N: int, H: float = 3.0, v0: float = 0.3) -> PointData:
    """A PointData of given fragment sizes (one array per realisation), m = s m_p with
    m_p = 1 and M_tot = N particles, so the analysis window s_hi = 0.1 N."""
    sizes = [np.asarray(s, dtype=np.int64) for s in sizes_per_realisation]
    return PointData.from_arrays(
        H, v0, [s * 1.0 for s in sizes], sizes=sizes, total_mass=float(N), mean_particle_mass=1.0
    )


def discrete_from_weights(rng, n: int, w) -> np.ndarray:
    """n samples of s = 1 .. len(w) with P(s) ~ w[s - 1]."""
    cdf = np.cumsum(np.asarray(w, dtype=np.float64))
    cdf /= cdf[-1]
    return (np.searchsorted(cdf, rng.random(int(n)), side="right") + 1).astype(np.int64)


def with_excess(rng, s: np.ndarray, factors: dict) -> np.ndarray:
    """Multiply the count at each size k of ``factors`` by ``factors[k]`` (a debris excess
    at s = 1, 2, ..., or a deficit below 1), shuffled."""
    s = np.asarray(s, dtype=np.int64)
    keep = np.ones(s.size, bool)
    extra = []
    for k, f in factors.items():
        idx = np.flatnonzero(s == k)
        if f >= 1.0:
            extra.append(np.full(int(round((f - 1.0) * idx.size)), k, dtype=np.int64))
        else:
            keep[idx[: int(round((1.0 - f) * idx.size))]] = False
    out = np.concatenate([s[keep], *extra])
    rng.shuffle(out)
    return out


def _realisations(rng, R, n, draw):
    return [draw(rng, n) for _ in range(R)]


#: Samples with a known answer for the verdict (docs/analysis.md, "Verdict"): name ->
#: (description, expected verdict kind, true tau or None, builder(rng) -> PointData).  Each
#: has 20 realisations; N sets the window's upper end 0.1 N.
_S5000 = np.arange(1, 5001, dtype=np.float64)


def _case(N, n, draw, R=20):
    return lambda rng: sizes_point(_realisations(rng, R, n, draw), N)


def _residue(rng, n):
    """tau = 2 fragments plus one large residue per realisation inside the window (s in [80, 200])."""
    return np.concatenate([discrete_power_law(rng, n, 2.0, s_max=2000), rng.integers(80, 201, size=1)])


VERDICT_CASES = {
    "power law 1.5": (
        "P(s) ~ s^-1.5, N = 5000",
        "power_law",
        1.5,
        _case(5000, 1000, lambda r, n: discrete_power_law(r, n, 1.5, s_max=5000)),
    ),
    "power law 2.0": (
        "P(s) ~ s^-2, N = 5000",
        "power_law",
        2.0,
        _case(5000, 1000, lambda r, n: discrete_power_law(r, n, 2.0, s_max=5000)),
    ),
    "power law 2.6": (
        "P(s) ~ s^-2.6, N = 5000",
        "power_law",
        2.6,
        _case(5000, 1000, lambda r, n: discrete_power_law(r, n, 2.6, s_max=5000)),
    ),
    "cut-off": (
        "P(s) ~ s^-1.7 exp(-s/60), N = 5000 (s* = 60 inside [2, 500])",
        "cutoff",
        1.7,
        _case(5000, 1000, lambda r, n: discrete_power_law(r, n, 1.7, s_max=5000, s_star=60.0)),
    ),
    "residue": (
        "s^-2 (300 per realisation) plus one residue in s = 80..200, N = 2000",
        "power_law",
        2.0,
        _case(2000, 300, _residue),
    ),
    "debris at s = 1, 2": (
        "s^-2 with 3x the single spheres and 2x the pairs, N = 5000",
        "power_law",
        2.0,
        _case(5000, 1000, lambda r, n: with_excess(r, discrete_power_law(r, n, 2.0, s_max=5000), {1: 3.0, 2: 2.0})),
    ),
    "log-normal": (
        "round(exp(N(1.5, 1))), N = 5000",
        "curved",
        None,
        _case(5000, 1000, lambda r, n: discrete_lognormal(r, n, 1.5, 1.0, s_max=5000)),
    ),
    "upward mixture": (
        "s^-3 + 10^-1.5 s^-1.5 (steeper at small s, equal at s = 10), N = 2000",
        "curved",
        None,
        _case(
            2000,
            1000,
            lambda r, n: discrete_from_weights(r, n, _S5000[:2000] ** -3.0 + 10**-1.5 * _S5000[:2000] ** -1.5),
        ),
    ),
    "downward bend": (
        "s^-1.3 (1 + (s/15)^2)^-0.85: local slope 1.3 -> 3.0, N = 2000",
        "curved",
        None,
        _case(
            2000,
            1000,
            lambda r, n: discrete_from_weights(
                r, n, _S5000[:2000] ** -1.3 * (1 + (_S5000[:2000] / 15.0) ** 2) ** -0.85
            ),
        ),
    ),
    "too steep": (
        "P(s) ~ s^-5, 200 per realisation, N = 5000: s >= 2 spans less than a decade",
        "too_few",
        None,
        _case(5000, 200, lambda r, n: discrete_power_law(r, n, 5.0, s_max=5000)),
    ),
}


def region_point(  # noqa: PLR0913 - the planted parameters of a synthetic sample, each by keyword
    realisations: int = 10,
    *,
    L: float = 30.0,
    H: float = 3.0,
    r_d: float = 8.0,
    n_inner: int = 600,
    n_outer: int = 400,
    tau_inner: float = 3.0,
    tau_outer: float = 1.6,
    N: int = 5000,
    v0: float = 0.3,
    seed: int = 0,
) -> PointData:
    """A point with two planted regions of the plate (docs/analysis.md, "Regions of the plate"):
    per realisation ``n_inner`` fragments with P(s) ~ s^-tau_inner, centres uniform in the
    half-disc of radius ``r_d`` around the impact site (0, L/2, H/2) of the face x0, and
    ``n_outer`` with s^-tau_outer, uniform over the rest of the L x L plate; sizes up to
    0.1 N (m_p = 1, M_tot = N), so the default window ends where the sizes do."""
    rng = np.random.default_rng([int(seed), 25, int(round(1000 * H)), int(round(1e6 * v0))])
    s_max = N // 10
    site = np.array([0.0, L / 2, H / 2])
    masses, coms = [], []
    for _ in range(realisations):
        s = np.concatenate(
            [discrete_power_law(rng, n_inner, tau_inner, s_max), discrete_power_law(rng, n_outer, tau_outer, s_max)]
        )
        rho, phi = r_d * np.sqrt(rng.random(n_inner)), rng.uniform(-np.pi / 2, np.pi / 2, n_inner)
        inner = np.stack([rho * np.cos(phi), L / 2 + rho * np.sin(phi)], axis=1)
        outer = np.zeros((0, 2))
        while outer.shape[0] < n_outer:  # uniform on the plate outside the half-disc
            xy = rng.uniform(0.0, L, size=(2 * n_outer, 2))
            outer = np.concatenate([outer, xy[np.hypot(xy[:, 0], xy[:, 1] - L / 2) >= r_d]])
        xy = np.concatenate([inner, outer[:n_outer]])
        masses.append(s.astype(np.float64))
        coms.append(np.column_stack([xy, np.full(s.size, H / 2)]))
    sizes = [m.astype(np.int64) for m in masses]
    p = PointData.from_arrays(H, v0, masses, sizes=sizes, total_mass=float(N), mean_particle_mass=1.0)
    p.fragment_com = np.concatenate(coms)
    p.fragment_bbox = np.repeat(p.fragment_com, 2, axis=1)
    p.impact_site = np.tile(site, (realisations, 1))
    p.sample_bbox = np.tile([0.0, L, 0.0, L, 0.0, H], (realisations, 1))
    p.realisations["impact_face"] = np.array(["x0"] * realisations, dtype=object)
    p.realisations["spec_hash"] = np.array(
        [hashlib.sha256(f"regions/{seed}/{H}/{v0}/{r}".encode()).hexdigest() for r in range(realisations)], dtype=object
    )
    p.realisations["model_version"] = np.array(["synthetic"] * realisations, dtype=object)
    return p
