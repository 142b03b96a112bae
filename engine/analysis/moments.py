"""Moments of the fragment-mass distribution per realisation (docs/model.md 10.2).

For one realisation ``M_k = sum_f m_f^k - m_max^k`` (the largest fragment removed);
``M2/M1`` is set to 0 when only one fragment exists (M1 = 0).  All routines are
vectorised over the concatenated fragments of many realisations (``offsets``).
"""

from __future__ import annotations

import numpy as np


def _segment_reduce(values: np.ndarray, offsets: np.ndarray, ufunc, empty: float) -> np.ndarray:
    """ufunc.reduceat over the segments ``values[offsets[r]:offsets[r+1]]``; ``empty`` for empty ones."""
    R = offsets.size - 1
    out = np.full(R, empty, dtype=np.float64)
    counts = np.diff(offsets)
    nz = counts > 0
    if values.size and nz.any():
        red = ufunc.reduceat(values, offsets[:-1][nz])
        out[nz] = red
    return out


def realisation_moments(masses: np.ndarray, offsets: np.ndarray) -> dict:
    """Per-realisation M1, M2 (largest removed), m_max, second-largest mass and fragment count.

    Parameters: ``masses`` (n,) fragment masses of all realisations concatenated (any
    unit), ``offsets`` (R+1,) int.  Returns a dict of (R,) arrays ``M1``, ``M2``,
    ``m_max``, ``m_second`` (0 for one fragment), ``n_fragments``, ``ratio`` = M2/M1.
    """
    m = np.asarray(masses, dtype=np.float64)
    off = np.asarray(offsets, dtype=np.int64)
    counts = np.diff(off)
    m_max = _segment_reduce(m, off, np.maximum, 0.0)
    S1 = _segment_reduce(m, off, np.add, 0.0)
    S2 = _segment_reduce(m * m, off, np.add, 0.0)
    M1 = S1 - m_max
    M2 = S2 - m_max**2
    # exact zeros for a single fragment, guard the subtraction round-off
    single = counts <= 1
    M1[single] = 0.0
    M2[single] = 0.0
    M1 = np.maximum(M1, 0.0)
    M2 = np.maximum(M2, 0.0)
    # second largest: max over fragments after masking out one occurrence of the max
    R = counts.size
    rid = np.repeat(np.arange(R), counts)
    if m.size:
        is_max = m == m_max[rid]
        # keep only the first occurrence of the maximum in each realisation
        first = np.zeros(m.size, dtype=bool)
        pos = np.flatnonzero(is_max)
        _, first_idx = np.unique(rid[pos], return_index=True)
        first[pos[first_idx]] = True
        m2nd = _segment_reduce(np.where(first, -np.inf, m), off, np.maximum, 0.0)
        m2nd[~np.isfinite(m2nd)] = 0.0
    else:
        m2nd = np.zeros(R)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(M1 > 0, M2 / np.where(M1 > 0, M1, 1.0), 0.0)
    return {
        "M1": M1,
        "M2": M2,
        "m_max": m_max,
        "m_second": m2nd,
        "n_fragments": counts.astype(np.int64),
        "ratio": ratio,
    }


def mean_stderr(x: np.ndarray) -> tuple[float, float]:
    """Mean and its standard error std(x, ddof=1)/sqrt(n) (NaN error for n < 2)."""
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return float("nan"), float("nan")
    if x.size == 1:
        return float(x[0]), float("nan")
    return float(x.mean()), float(x.std(ddof=1) / np.sqrt(x.size))


def point_moments(point) -> dict:
    """Moment statistics of one :class:`PointData` (docs/model.md 10.2).

    ``M2/M1`` is reported in two mass units (docs/model.md 10.2; docs/model.md 11, choice 35): ``m_p`` (mean
    particle mass of each realisation) and ``M_tot`` (each realisation's total mass).
    Returns per-realisation arrays (``per_realisation``) and the averages with
    standard errors.
    """
    mom = realisation_moments(point.fragment_mass, point.realisation_offsets)
    recs = point.realisations
    Mtot = np.asarray(recs["total_mass"], dtype=np.float64)
    mp = np.asarray(recs["mean_particle_mass"], dtype=np.float64)
    ratio_raw = mom["ratio"]
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio_mp = ratio_raw / mp
        ratio_mtot = ratio_raw / Mtot
        largest = np.where(Mtot > 0, mom["m_max"] / Mtot, np.nan)
        second = np.where(Mtot > 0, mom["m_second"] / Mtot, np.nan)
        nb = np.asarray(recs["n_beams"], dtype=np.float64)
        broken = np.where(nb > 0, np.asarray(recs["n_broken"], dtype=np.float64) / np.where(nb > 0, nb, 1), np.nan)
    out = {
        "realisations": point.n_realisations,
        "per_realisation": {
            "M1": mom["M1"],
            "M2": mom["M2"],
            "m_max": mom["m_max"],
            "ratio": ratio_raw,
            "ratio_mp": ratio_mp,
            "ratio_mtot": ratio_mtot,
            "largest_fraction": largest,
            "n_fragments": mom["n_fragments"],
        },
    }
    for key, arr in (
        ("M2_over_M1", ratio_raw),
        ("M2_over_M1_mp", ratio_mp),
        ("M2_over_M1_Mtot", ratio_mtot),
        ("n_fragments", mom["n_fragments"]),
        ("largest_fraction", largest),
        ("second_largest_fraction", second),
        ("broken_fraction", broken),
    ):
        mean, err = mean_stderr(arr[np.isfinite(arr)] if np.issubdtype(np.asarray(arr).dtype, np.floating) else arr)
        out[key] = mean
        out[key + "_err"] = err
    return out
