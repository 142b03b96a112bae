"""Critical velocity v_c(H): the position of the maximum of <M2/M1>(v0) (docs/model.md 10.2).

The grid maximum v_i is refined by a least-squares parabola through the points
around it, centred on it: 5 where the grid has two points on each side, else 3.  The
vertex is kept only inside the maximum's own cell, the half-way points to its
neighbours [(v_{i-1} + v_i)/2, (v_i + v_{i+1})/2]; a 5-point vertex outside it (a coarse
or uneven grid, a skewed peak) falls back to the 3-point parabola, whose vertex always
lies in the cell when y_i is the largest (with divided differences,
x* = (v_{i-1} + v_i)/2 - f[v_{i-1}, v_i] / (2 f[v_{i-1}, v_i, v_{i+1}]) >= (v_{i-1} + v_i)/2,
and symmetrically on the right).  A maximum at either end of the grid is not a peak:
v_c is then the grid maximum and ``interior`` is False.

Uncertainty: ``err_stat`` is the bootstrap over realisations (each v0's realisations
resampled with replacement, independently); ``err_grid`` = w / sqrt(12) is the standard
deviation of a position known only to lie in the cell of width w (the grid's
resolution); ``err`` is their quadrature sum.

A second marker of the transition, robust where <M2/M1> has a plateau instead of a peak
(docs/model.md 10.2): v_split, where the mean largest-fragment fraction <m_max/M_tot>(v0)
first falls through 1/2 (the body no longer survives as one piece holding most of the
mass), by linear interpolation between the two grid points that bracket the crossing,
with the same bootstrap over realisations (:func:`split_velocity`).
"""

from __future__ import annotations

import numpy as np


def _vertex(v: np.ndarray, y: np.ndarray) -> tuple[float, float] | None:
    """Vertex (position, height) of the least-squares parabola through (v, y), None unless concave."""
    c2, c1, c0 = np.polyfit(v, y, 2)
    if not c2 < 0:
        return None
    return float(-c1 / (2 * c2)), float(c0 - c1**2 / (4 * c2))


def parabola_peak(v: np.ndarray, y: np.ndarray, n_fit: int = 5) -> dict:
    """Refined maximum of y(v) on a grid (v ascending): the parabola vertex inside the
    grid maximum's cell (module docstring).  Returns v_c, peak, method, fit_points and
    cell (its two ends; None at the edge of the grid)."""
    v = np.asarray(v, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    ok = np.isfinite(y)
    v, y = v[ok], y[ok]
    if v.size == 0:
        return {"v_c": float("nan"), "peak": float("nan"), "method": "none", "fit_points": [], "cell": None}
    i = int(np.argmax(y))
    if i == 0 or i == v.size - 1:
        return {
            "v_c": float(v[i]),
            "peak": float(y[i]),
            "method": "grid maximum at the edge of the grid: not a peak",
            "fit_points": [float(v[i])],
            "cell": None,
        }
    lo, hi = 0.5 * (v[i - 1] + v[i]), 0.5 * (v[i] + v[i + 1])
    if n_fit >= 5 and 2 <= i <= v.size - 3:
        sl = slice(i - 2, i + 3)
        vert = _vertex(v[sl], y[sl])
        if vert is not None and lo <= vert[0] <= hi:
            return {
                "v_c": vert[0],
                "peak": vert[1],
                "method": "parabola through 5 points",
                "fit_points": [float(x) for x in v[sl]],
                "cell": [float(lo), float(hi)],
            }
    # three points, the middle one the largest (argmax takes the first maximum, so
    # y_{i-1} < y_i >= y_{i+1}): strictly concave, its vertex in the cell (clipped against rounding)
    sl = slice(i - 1, i + 2)
    vert = _vertex(v[sl], y[sl])
    assert vert is not None, "three points with a strict interior maximum make a concave parabola"
    x, peak = vert
    return {
        "v_c": float(np.clip(x, lo, hi)),
        "peak": peak,
        "method": "parabola through 3 points",
        "fit_points": [float(u) for u in v[sl]],
        "cell": [float(lo), float(hi)],
    }


def bootstrap_means(samples: list[np.ndarray], n_boot: int, rng: np.random.Generator) -> np.ndarray:
    """(n_boot, len(samples)) means of ``samples``, each resampled with replacement,
    independently of the others (one v0's realisations per sample)."""
    return np.stack([r[rng.integers(0, r.size, size=(n_boot, r.size))].mean(axis=1) for r in samples], axis=1)


def critical_velocity(v0s, ratios, *, n_fit: int = 5, n_boot: int = 500, seed: int = 0) -> dict:
    """v_c from per-realisation M2/M1 values: ``ratios[i]`` is the array of one v0.

    Returns v_c, its error ``err`` (bootstrap ``err_stat`` and grid ``err_grid`` in
    quadrature), the peak height <M2/M1>_max and its bootstrap error, and ``interior``.
    """
    v0s = np.asarray(v0s, dtype=np.float64)
    order = np.argsort(v0s)
    v0s = v0s[order]
    ratios = [np.asarray(ratios[j], dtype=np.float64) for j in order]
    mean = np.array([r.mean() if r.size else np.nan for r in ratios])
    out = parabola_peak(v0s, mean, n_fit)
    rng = np.random.default_rng(seed)
    vc_list: list[float] = []
    peak_list: list[float] = []
    sizes = [r.size for r in ratios]
    if n_boot > 0 and all(s >= 2 for s in sizes):
        for row in bootstrap_means(ratios, n_boot, rng):
            pk = parabola_peak(v0s, row, n_fit)
            vc_list.append(pk["v_c"])
            peak_list.append(pk["peak"])
    vcs, peaks = np.asarray(vc_list), np.asarray(peak_list)
    out["err_stat"] = float(vcs.std(ddof=1)) if vcs.size > 1 else float("nan")
    cell = out["cell"]
    out["err_grid"] = float((cell[1] - cell[0]) / np.sqrt(12.0)) if cell else float("nan")
    out["err"] = float(np.hypot(out["err_stat"], out["err_grid"])) if cell else out["err_stat"]
    out["peak_err"] = float(peaks.std(ddof=1)) if peaks.size > 1 else float("nan")
    out["n_boot"] = int(vcs.size)
    out["interior"] = cell is not None
    return out


def first_crossing(v: np.ndarray, y: np.ndarray, level: float) -> tuple[float, list[float] | None]:
    """First downward crossing of ``level`` by y(v) (v ascending), linearly interpolated
    between the bracketing grid points y_a >= level > y_b: (v_x, [v_a, v_b]); (NaN, None)
    if y starts below the level or never falls below it."""
    ok = np.isfinite(y)
    v, y = v[ok], y[ok]
    if v.size == 0 or y[0] < level:
        return float("nan"), None
    below = np.nonzero(y < level)[0]
    if below.size == 0:
        return float("nan"), None
    b = int(below[0])
    a = b - 1
    x = v[a] + (y[a] - level) * (v[b] - v[a]) / (y[a] - y[b])
    return float(x), [float(v[a]), float(v[b])]


def split_velocity(v0s, fractions, *, level: float = 0.5, n_boot: int = 500, seed: int = 0) -> dict:
    """v_split (module docstring) from per-realisation largest-fragment fractions:
    ``fractions[i]`` is the array of m_max/M_tot of one v0.

    Returns ``v_split`` (NaN when the grid holds no crossing), its bootstrap error ``err``,
    the bracketing ``cell``, and ``boot_without_crossing``, the share of bootstrap
    replicas whose curve does not cross inside the grid (their v_split is left out of ``err``).
    """
    v0s = np.asarray(v0s, dtype=np.float64)
    order = np.argsort(v0s)
    v0s = v0s[order]
    fr = [np.asarray(fractions[j], dtype=np.float64) for j in order]
    fr = [f[np.isfinite(f)] for f in fr]
    mean = np.array([f.mean() if f.size else np.nan for f in fr])
    x, cell = first_crossing(v0s, mean, level)
    out = {"v_split": x, "cell": cell, "level": level, "err": float("nan"), "boot_without_crossing": float("nan")}
    if n_boot > 0 and cell is not None and all(f.size >= 2 for f in fr):
        boot = bootstrap_means(fr, n_boot, np.random.default_rng(seed))
        xs = np.array([first_crossing(v0s, row, level)[0] for row in boot])
        ok = np.isfinite(xs)
        out["err"] = float(xs[ok].std(ddof=1)) if ok.sum() > 1 else float("nan")
        out["boot_without_crossing"] = float(1.0 - ok.mean())
    return out
