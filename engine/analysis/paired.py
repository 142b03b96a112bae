"""Paired comparison of two variants of one grid point run on the same seeds (the same
packings): is a changed control (a larger time step, a scaled quiet window) statistically the
same model?  Issue 34's equivalence test for the speed levers; ``bench/dt_equivalence.py``
prints it for the variants of a screen.

Per realisation, matched by seed, four observables (docs/model.md 10.2): <M2/M1> in particle
masses, m_max/M_tot, the fragment count and the share of broken beams.  For each, the mean
paired difference d = y - x with its 95 % and 90 % confidence intervals (Student t on n - 1
degrees of freedom), the Wilcoxon signed-rank test of "the differences are symmetric about 0"
(Wilcoxon 1945; scipy.stats.wilcoxon), and equivalence within ``margin`` (two one-sided tests
at 5 %: the 90 % interval inside +-margin |mean of the reference|; Schuirmann 1987).  For the
fragment masses, the Kolmogorov-Smirnov distance (Smirnov 1939) between the pooled m/M_tot of
the two variants, the largest fragment of each realisation left out (p(m) is the
distribution of the fragments, docs/model.md 10.4); its p-value comes from swapping the two
variants' realisations of each seed at random (a paired permutation test), because the
fragments of one realisation are not independent and the pooled KS p-value would be far too
small.

Verdicts: ``same`` when no test rejects at ``alpha`` with the Bonferroni correction over the
five (alpha / 5 each) -- no difference found, which says little where the data are few; and
``equivalent`` when every observable is equivalent within ``margin`` -- a difference, if any,
is bounded.  Either is None (inconclusive) where an observable has fewer than 2 pairs.
"""

from __future__ import annotations

from typing import TypedDict

import numpy as np
from scipy import stats

from .moments import realisation_moments
from .point import PointData

#: observable -> what it is (per realisation)
OBSERVABLES = {
    "ratio_mp": "<M2/M1> [m_p]",
    "largest_fraction": "m_max/M_tot",
    "n_fragments": "fragments",
    "broken_fraction": "broken beams / beams",
}


class PairedObservable(TypedDict):
    label: str
    n: int  # pairs with a finite value in both
    mean_ref: float
    mean_test: float
    diff: float  # mean of y - x
    ci95: tuple[float, float]  # of the mean difference
    ci90: tuple[float, float]
    p: float  # Wilcoxon signed-rank, two-sided (1 when every difference is 0; NaN: n < 2)
    equivalent: bool | None  # ci90 within +-margin |mean_ref| (None: n < 2)


class PairedComparison(TypedDict):
    n_pairs: int
    observables: dict[str, PairedObservable]
    ks_statistic: float
    ks_p: float  # paired permutation p-value
    alpha: float
    margin: float
    same: bool | None
    equivalent: bool | None
    rejected: list[str]  # the tests that rejected at alpha / 5


def _per_realisation(point: PointData) -> dict[str, np.ndarray]:
    mom = realisation_moments(point.fragment_mass, point.realisation_offsets)
    rec = point.realisations
    mp = np.asarray(rec["mean_particle_mass"], dtype=np.float64)
    mtot = np.asarray(rec["total_mass"], dtype=np.float64)
    nb = np.asarray(rec["n_beams"], dtype=np.float64)
    return {
        "ratio_mp": mom["ratio"] / mp,
        "largest_fraction": mom["m_max"] / mtot,
        "n_fragments": mom["n_fragments"].astype(np.float64),
        "broken_fraction": np.asarray(rec["n_broken"], dtype=np.float64) / np.where(nb > 0, nb, np.nan),
    }


def _fragments_but_largest(point: PointData) -> list[np.ndarray]:
    """Per realisation, m/M_tot of every fragment but the largest."""
    off = point.realisation_offsets
    mtot = np.asarray(point.realisations["total_mass"], dtype=np.float64)
    out = []
    for r in range(point.n_realisations):
        m = point.fragment_mass[off[r] : off[r + 1]] / mtot[r]
        out.append(np.delete(m, np.argmax(m)) if m.size > 1 else m[:0])
    return out


def _ks(a: list[np.ndarray], b: list[np.ndarray]) -> float:
    """KS distance of the pooled fragments (0 when both are empty, 1 when only one is)."""
    x, y = np.concatenate(a), np.concatenate(b)
    if x.size == 0 or y.size == 0:
        return 0.0 if x.size == y.size else 1.0
    return float(stats.ks_2samp(x, y).statistic)


def _ks_permutation(a: list[np.ndarray], b: list[np.ndarray], n_perm: int, rng) -> tuple[float, float]:
    """(D, p): the KS distance and its paired permutation p-value, (1 + #{D* >= D}) / (1 + n_perm)
    over ``n_perm`` random swaps of the two variants within each pair."""
    d = _ks(a, b)
    hits = 0
    for _ in range(n_perm):
        swap = rng.random(len(a)) < 0.5
        pa = [y if s else x for x, y, s in zip(a, b, swap, strict=True)]
        pb = [x if s else y for x, y, s in zip(a, b, swap, strict=True)]
        hits += _ks(pa, pb) >= d - 1e-12
    return d, (1 + hits) / (1 + n_perm)


def _paired(x: np.ndarray, y: np.ndarray, label: str, margin: float) -> PairedObservable:
    d = y - x
    n = d.size
    if n < 2:
        nan = float("nan")
        return {
            "label": label, "n": n, "mean_ref": nan, "mean_test": nan, "diff": nan,
            "ci95": (nan, nan), "ci90": (nan, nan), "p": nan, "equivalent": None,
        }  # fmt: skip
    mean = float(d.mean())
    se = float(d.std(ddof=1) / np.sqrt(n))
    h95, h90 = (float(stats.t.ppf(q, n - 1) * se) for q in (0.975, 0.95))
    p = 1.0 if not np.any(d != 0) else float(stats.wilcoxon(d).pvalue)
    bound = margin * abs(float(x.mean()))
    return {
        "label": label,
        "n": n,
        "mean_ref": float(x.mean()),
        "mean_test": float(y.mean()),
        "diff": mean,
        "ci95": (mean - h95, mean + h95),
        "ci90": (mean - h90, mean + h90),
        "p": p,
        "equivalent": bool(-bound <= mean - h90 and mean + h90 <= bound),
    }


def paired_comparison(
    ref: PointData, test: PointData, alpha: float = 0.05, margin: float = 0.05, n_perm: int = 999, seed: int = 0
) -> PairedComparison:
    """Compare the realisations of ``test`` with those of ``ref`` that share their seed
    (ValueError if fewer than 2 do); ``margin`` is relative to each reference mean, ``n_perm``
    and ``seed`` set the KS permutation test.  See the module's docstring for the tests."""
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha = {alpha!r}: must lie in (0, 1)")
    if not 0.0 < margin < 1.0:
        raise ValueError(f"margin = {margin!r}: must lie in (0, 1)")
    seeds_ref = np.asarray(ref.realisations["seed"], dtype=np.int64)
    seeds_test = np.asarray(test.realisations["seed"], dtype=np.int64)
    common, i_ref, i_test = np.intersect1d(seeds_ref, seeds_test, return_indices=True)
    if common.size < 2:
        raise ValueError(f"{common.size} seed(s) in common: a paired comparison needs at least 2")
    a, b = ref.select(i_ref), test.select(i_test)
    xa, xb = _per_realisation(a), _per_realisation(b)
    observables = {}
    for key, label in OBSERVABLES.items():
        ok = np.isfinite(xa[key]) & np.isfinite(xb[key])
        observables[key] = _paired(xa[key][ok], xb[key][ok], label, margin)
    rng = np.random.default_rng(seed)
    ks_stat, ks_p = _ks_permutation(_fragments_but_largest(a), _fragments_but_largest(b), n_perm, rng)
    level = alpha / (len(OBSERVABLES) + 1)
    rejected = [k for k, o in observables.items() if o["p"] < level] + (["p(m)"] if ks_p < level else [])
    inconclusive = any(o["n"] < 2 for o in observables.values())
    return {
        "n_pairs": int(common.size),
        "observables": observables,
        "ks_statistic": ks_stat,
        "ks_p": ks_p,
        "alpha": alpha,
        "margin": margin,
        "same": None if inconclusive else not rejected,
        "equivalent": None if inconclusive else all(o["equivalent"] for o in observables.values()),
        "rejected": rejected,
    }
