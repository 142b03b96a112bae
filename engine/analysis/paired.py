"""Paired comparison of two variants of one grid point run on the same seeds (the same
packings): is a changed control (a larger time step, a scaled quiet window) statistically the
same model?  Issue 34's equivalence test for the speed levers; ``bench/dt_equivalence.py``
prints it for the variants of a screen.

Per realisation, matched by seed, four observables (docs/model.md 10.2): <M2/M1> in particle
masses, m_max/M_tot, the fragment count and the share of broken beams.  For each, the mean
paired difference d = y - x with its 95 % confidence interval (Student t on n - 1 degrees of
freedom) and the Wilcoxon signed-rank test of "the differences are symmetric about 0"
(Wilcoxon 1945; scipy.stats.wilcoxon).  For the fragment masses, the two-sample
Kolmogorov-Smirnov test (Smirnov 1939; scipy.stats.ks_2samp) on m/M_tot pooled over the
realisations, the largest fragment of each left out (p(m) is the distribution of the
fragments, docs/model.md 10.4).  The fragments of one realisation are not independent, so
that p-value is a lower bound on the true one: a KS failure alone is a warning, a pass
means something.

The verdict ``same`` holds when no test rejects at ``alpha`` with the Bonferroni correction
over the five tests (alpha / 5 each).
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
    mean_ref: float
    mean_test: float
    diff: float  # mean of y - x
    ci95: tuple[float, float]  # of the mean difference
    p: float  # Wilcoxon signed-rank, two-sided (1 when every difference is 0)


class PairedComparison(TypedDict):
    n_pairs: int
    observables: dict[str, PairedObservable]
    ks_statistic: float
    ks_p: float
    alpha: float
    same: bool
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


def _fragments_but_largest(point: PointData) -> np.ndarray:
    """m/M_tot of every fragment but the largest of its realisation, pooled."""
    off = point.realisation_offsets
    mtot = np.asarray(point.realisations["total_mass"], dtype=np.float64)
    out = []
    for r in range(point.n_realisations):
        m = point.fragment_mass[off[r] : off[r + 1]] / mtot[r]
        if m.size > 1:
            out.append(np.delete(m, np.argmax(m)))
    return np.concatenate(out) if out else np.zeros(0)


def _paired(x: np.ndarray, y: np.ndarray, label: str) -> PairedObservable:
    d = y - x
    n = d.size
    mean = float(d.mean())
    half = float(stats.t.ppf(0.975, n - 1) * d.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    p = 1.0 if not np.any(d != 0) else float(stats.wilcoxon(d).pvalue)
    return {
        "label": label,
        "mean_ref": float(x.mean()),
        "mean_test": float(y.mean()),
        "diff": mean,
        "ci95": (mean - half, mean + half),
        "p": p,
    }


def paired_comparison(ref: PointData, test: PointData, alpha: float = 0.05) -> PairedComparison:
    """Compare the realisations of ``test`` with those of ``ref`` that share their seed
    (ValueError if fewer than 2 do).  See the module's docstring for the tests."""
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha = {alpha!r}: must lie in (0, 1)")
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
        observables[key] = _paired(xa[key][ok], xb[key][ok], label)
    ma, mb = _fragments_but_largest(a), _fragments_but_largest(b)
    if ma.size and mb.size:
        ks = stats.ks_2samp(ma, mb)
        ks_stat, ks_p = float(ks.statistic), float(ks.pvalue)
    else:  # nothing broke off in one of them: the same only if nothing did in either
        ks_stat, ks_p = (0.0, 1.0) if ma.size == mb.size else (1.0, 0.0)
    level = alpha / (len(OBSERVABLES) + 1)
    rejected = [k for k, o in observables.items() if o["p"] < level] + (["p(m)"] if ks_p < level else [])
    return {
        "n_pairs": int(common.size),
        "observables": observables,
        "ks_statistic": ks_stat,
        "ks_p": ks_p,
        "alpha": alpha,
        "same": not rejected,
        "rejected": rejected,
    }
