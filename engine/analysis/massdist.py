"""Log-binned fragment-mass distributions p(m), whole and per class (docs/model.md 10.4, 10.6).

The variable is the mass fraction ``mu = m / M_tot`` (each fragment divided by the total
mass of its own realisation), pooled over all realisations of a point.  Bin edges:

* where the mean particle mass m_p is known, integer-size bins with edges
  ``(s +- 1/2) m_p / M_tot`` for s = 1 .. ``s_int`` (default 10), then logarithmic
  bins ``e_{k+1} = b e_k`` with ``b = 10**(1/bins_per_decade)`` (default 10 per decade),
  up to the first edge above the largest mu (at least 1);
* otherwise logarithmic bins from just below the smallest mu.

Densities: ``p(mu_k) = n_k / (N_frag,total * (e_{k+1} - e_k))`` so that
``sum_k p_k (e_{k+1} - e_k) = 1``; the partial densities of the bulk, surface and
spanning classes use the same denominator N_frag,total, so they integrate to the class
fractions and add up to p.  The largest fragment is included (docs/model.md 10.4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..spec import CLASS_NAMES


def bin_edges(
    mu_min: float,
    mu_max: float = 1.0,
    *,
    particle_fraction: float | None = None,
    s_int: int = 10,
    bins_per_decade: int = 10,
) -> np.ndarray:
    """Bin edges in m/M_tot (see module docstring).

    ``particle_fraction`` is m_p / M_tot (None: pure log bins from ``mu_min``).
    """
    if not (1 <= bins_per_decade <= 100):
        raise ValueError(f"bins_per_decade = {bins_per_decade} is out of range: must be in [1, 100]")
    b = 10.0 ** (1.0 / bins_per_decade)
    top = max(float(mu_max), 1.0) * (1 + 1e-12)
    if particle_fraction is not None and np.isfinite(particle_fraction) and particle_fraction > 0:
        pf = float(particle_fraction)
        lin = (np.arange(1, s_int + 2) - 0.5) * pf  # (s - 1/2) m_p, s = 1 .. s_int + 1
        start = lin[-1]
    else:
        lin = np.zeros(0)
        start = float(mu_min) / b**0.5 if mu_min > 0 else 1e-12
    if start >= top:
        log_edges = np.array([start])
    else:
        k = int(np.ceil(np.log(top / start) / np.log(b) - 1e-9))
        log_edges = start * b ** np.arange(k + 1)
    if lin.size:
        return np.concatenate([lin[:-1], log_edges])
    return log_edges


@dataclass
class MassDistribution:
    """Pooled p(m/M_tot) of one point: edges (K+1,), counts and densities (K,) per set."""

    bin_edges: np.ndarray
    counts: dict  # "all", "bulk", "surface", "spanning" -> int64 (K,)
    p: dict  # same keys -> float64 (K,), density per unit m/M_tot
    n_fragments: int
    n_realisations: int
    particle_fraction: float  # mean m_p / M_tot used for the small-size bins (NaN if none)
    counts_per_realisation: np.ndarray | None = None  # int64 (R, K), all classes
    n_integer_bins: int = 0  # leading bins centred on s = 1, 2, ... particles

    @property
    def bin_centres(self) -> np.ndarray:
        """Geometric centres sqrt(e_k e_{k+1}) of the log bins; s m_p/M_tot (the arithmetic
        centre) of the leading integer-size bins."""
        c = np.sqrt(self.bin_edges[:-1] * self.bin_edges[1:])
        k = self.n_integer_bins
        if k:
            c[:k] = 0.5 * (self.bin_edges[:k] + self.bin_edges[1 : k + 1])
        return c

    @property
    def bin_widths(self) -> np.ndarray:
        return np.diff(self.bin_edges)

    def class_fractions(self) -> dict:
        n = max(self.n_fragments, 1)
        return {c: float(self.counts[c].sum() / n) for c in CLASS_NAMES}


def mass_fractions(point) -> np.ndarray:
    """m / M_tot of every fragment of a PointData (each by its own realisation's M_tot)."""
    return point.fragment_mass / point.fragment_total_mass()


def point_particle_fraction(point) -> float:
    """Mean over realisations of m_p / M_tot (NaN when m_p is unknown)."""
    recs = point.realisations
    mp = np.asarray(recs["mean_particle_mass"], dtype=float)
    Mt = np.asarray(recs["total_mass"], dtype=float)
    ok = np.isfinite(mp) & (mp > 0) & (Mt > 0)
    return float(np.mean(mp[ok] / Mt[ok])) if ok.any() else float("nan")


def histogram(mu: np.ndarray, classes: np.ndarray | None, edges: np.ndarray, realisation=None, n_realisations: int = 0):
    """Counts per bin for all fragments and per class (vectorised searchsorted + bincount)."""
    K = edges.size - 1
    k = np.searchsorted(edges, mu, side="right") - 1
    inside = (k >= 0) & (k < K)
    k_in = k[inside]
    counts = {"all": np.bincount(k_in, minlength=K).astype(np.int64)}
    cl = (np.zeros(mu.size, dtype=np.int8) if classes is None else np.asarray(classes))[inside]
    for c, name in enumerate(CLASS_NAMES):
        counts[name] = np.bincount(k_in[cl == c], minlength=K).astype(np.int64)
    per_r = None
    if realisation is not None and n_realisations > 0:
        flat = np.asarray(realisation)[inside] * K + k_in
        per_r = np.bincount(flat, minlength=n_realisations * K).reshape(n_realisations, K).astype(np.int64)
    return counts, per_r, int(inside.sum())


def point_massdist(
    point, *, bins_per_decade: int = 10, s_int: int = 10, edges: np.ndarray | None = None, per_realisation: bool = True
) -> MassDistribution:
    """Pooled log-binned p(m/M_tot) of a PointData, whole and per class (docs/model.md 10.4, 10.6)."""
    mu = mass_fractions(point) if point.n_fragments else np.zeros(0)
    pf = point_particle_fraction(point)
    if edges is None:
        mu_min = float(mu.min()) if mu.size else 1e-6
        mu_max = float(mu.max()) if mu.size else 1.0
        edges = bin_edges(
            mu_min,
            mu_max,
            particle_fraction=pf if np.isfinite(pf) else None,
            s_int=s_int,
            bins_per_decade=bins_per_decade,
        )
    edges = np.asarray(edges, dtype=np.float64)
    n_int = 0
    if np.isfinite(pf) and pf > 0:
        # leading bins of width m_p starting at m_p/2 are the integer-size bins
        w0 = np.diff(edges)
        n_int = int(np.argmax(~np.isclose(w0, pf, rtol=1e-9))) if not np.allclose(w0, pf, rtol=1e-9) else w0.size
        if not np.isclose(edges[0], 0.5 * pf, rtol=1e-9):
            n_int = 0
    counts, per_r, n_in = histogram(
        mu, point.fragment_class, edges, point.realisation_index if per_realisation else None, point.n_realisations
    )
    N = point.n_fragments
    w = np.diff(edges)
    p = {key: (c / (N * w) if N else np.zeros_like(w)) for key, c in counts.items()}
    return MassDistribution(
        bin_edges=edges,
        counts=counts,
        p=p,
        n_fragments=N,
        n_realisations=point.n_realisations,
        particle_fraction=pf,
        counts_per_realisation=per_r,
        n_integer_bins=n_int,
    )


def class_mass_fractions(point) -> dict:
    """Fraction of the total mass held by each class, averaged over realisations (docs/model.md 10.6 item 7)."""
    R = point.n_realisations
    rid = point.realisation_index
    Mt = np.asarray(point.realisations["total_mass"], dtype=float)
    out = {}
    for c, name in enumerate(CLASS_NAMES):
        sel = point.fragment_class == c
        per = np.bincount(rid[sel], weights=point.fragment_mass[sel], minlength=R)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[name] = float(np.nanmean(per / Mt)) if R else float("nan")
    return out


def reclassify(point, delta: float, rule: str = "axis") -> np.ndarray:
    """Classes of every fragment recomputed from the stored boxes with tolerance ``delta``
    [<d>] (docs/model.md 10.6, the engine's :func:`fraglab.engine.model.fragments.classify` applied to
    each realisation's own sample box)."""
    from ..model.fragments import classify

    sb = np.asarray(point.sample_bbox, dtype=float)[point.realisation_index]
    return classify(point.fragment_bbox, tuple(sb[:, k] for k in range(6)), delta=delta, rule=rule)


def class_fractions_vs_delta(point, deltas=(0.2, 0.5)) -> dict | None:
    """Class fractions by number and by mass for several surface tolerances delta_bb
    (docs/model.md 10.6 item 8: the rough top face makes them depend on delta).  None when the
    boxes are not available (synthetic data without sample boxes)."""
    if point.sample_bbox is None or point.n_fragments == 0 or not np.any(point.sample_bbox):
        return None
    out = {}
    M = point.fragment_mass.sum()
    for d in deltas:
        cls = reclassify(point, d)
        out[f"{d:g}"] = {
            "number": {name: float(np.mean(cls == c)) for c, name in enumerate(CLASS_NAMES)},
            "mass": {name: float(point.fragment_mass[cls == c].sum() / M) for c, name in enumerate(CLASS_NAMES)},
        }
    return out
