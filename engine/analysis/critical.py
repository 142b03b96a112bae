"""Critical velocity v_c(H): the position of the maximum of <M2/M1>(v0) (docs/model.md 10.2).

The grid maximum v_i is refined by a least-squares parabola through the points
around it, centred on it: 5 where the grid has two points on each side, else 3.  The
vertex is kept only inside the maximum's own cell, the half-way points to its
neighbours [(v_{i-1} + v_i)/2, (v_i + v_{i+1})/2]; a 5-point vertex outside it (a coarse
or uneven grid, a skewed peak) falls back to the 3-point parabola, whose vertex always
lies in the cell when y_i is the largest (with divided differences,
x* = (v_{i-1} + v_i)/2 - f[v_{i-1}, v_i] / (2 f[v_{i-1}, v_i, v_{i+1}]) >= (v_{i-1} + v_i)/2,
and symmetrically on the right).

The one rule of every surface (the summary and its JSON, the CLI, the web pages, the
figures, the report): a maximum at either end of the grid, a grid of one v0 or a v0
without a finite <M2/M1> places no v_c.  :func:`critical_velocity` then gives ``v_c`` =
NaN (None in JSON), ``interior`` False and the ``reason`` in words; nothing draws a line.

Uncertainty: ``err_stat`` is the bootstrap over realisations (each v0's realisations
resampled with replacement, independently; it needs two realisations at every v0, else
``err_stat_reason`` says why it is missing); ``err_grid`` = w / sqrt(12) is the standard
deviation of a position known only to lie in the cell of width w (the grid's
resolution); ``err`` is their quadrature sum (NaN where either is missing).

A second marker of the transition, robust where <M2/M1> has a plateau instead of a peak
(docs/model.md 10.2): v_split, where the mean largest-fragment fraction <m_max/M_tot>(v0)
first falls through 1/2 (the body no longer survives as one piece holding most of the
mass), by linear interpolation between the two grid points that bracket the crossing,
with the same bootstrap over realisations (:func:`split_velocity`).

Both take their resamples and seed from an :class:`~.options.AnalysisOptions` and return
TypedDicts (:class:`CriticalVelocity`, :class:`SplitVelocity`): the summary, the screen's
report and the figures read them by key into JSON records, which stay plain dicts.
"""

from __future__ import annotations

from typing import TypedDict

import numpy as np

from .options import STANDALONE, AnalysisOptions


class Peak(TypedDict):
    """The refined maximum of a curve (:func:`parabola_peak`)."""

    v_c: float
    peak: float
    method: str
    fit_points: list[float]
    cell: list[float] | None  # the maximum's cell; None at the edge of the grid
    reason: str | None  # why no v_c is placed; None when one is


class CriticalVelocity(Peak):
    """v_c with its errors (:func:`critical_velocity`; module docstring)."""

    interior: bool
    err_stat: float
    err_stat_reason: str | None
    err_grid: float
    err: float
    peak_err: float
    n_boot: int  # bootstrap replicas made


class SplitVelocity(TypedDict):
    """v_split with its error (:func:`split_velocity`)."""

    v_split: float
    cell: list[float] | None
    level: float
    err: float
    boot_without_crossing: float


def _vertex(v: np.ndarray, y: np.ndarray) -> tuple[float, float] | None:
    """Vertex (position, height) of the least-squares parabola through (v, y), None unless concave."""
    c2, c1, c0 = np.polyfit(v, y, 2)
    if not c2 < 0:
        return None
    return float(-c1 / (2 * c2)), float(c0 - c1**2 / (4 * c2))


def _edge_reason(v: np.ndarray, i: int) -> str:
    """Why the grid maximum ``v[i]`` at an end of the grid ``v`` is no peak."""
    if v.size == 1:
        return f"one v0 ({v[0]:.3g} c): a peak needs a lower and a higher v0"
    end, way = ("lowest", "down") if i == 0 else ("highest", "up")
    return (
        f"the maximum of <M2/M1> is at the {end} v0 of the grid ({v[i]:.3g} c): not a peak (extend the v0 range {way})"
    )


def parabola_peak(v: np.ndarray, y: np.ndarray, n_fit: int = 5) -> Peak:
    """Refined maximum of y(v) on a grid (v ascending): the parabola vertex inside the
    grid maximum's cell (module docstring).  Returns v_c, peak, method, fit_points and
    cell (its two ends); at the edge of the grid ``v_c`` is the grid maximum, ``cell``
    None and ``reason`` says why it is no peak (:func:`critical_velocity` places no v_c there)."""
    v = np.asarray(v, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    ok = np.isfinite(y)
    v, y = v[ok], y[ok]
    if v.size == 0:
        return {
            "v_c": float("nan"),
            "peak": float("nan"),
            "method": "none",
            "fit_points": [],
            "cell": None,
            "reason": "no v0 has a finite <M2/M1>",
        }
    i = int(np.argmax(y))
    if i == 0 or i == v.size - 1:
        return {
            "v_c": float(v[i]),
            "peak": float(y[i]),
            "method": "grid maximum at the edge of the grid: not a peak",
            "fit_points": [float(v[i])],
            "cell": None,
            "reason": _edge_reason(v, i),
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
                "reason": None,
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
        "reason": None,
    }


def bootstrap_means(samples: list[np.ndarray], n_boot: int, rng: np.random.Generator) -> np.ndarray:
    """(n_boot, len(samples)) means of ``samples``, each resampled with replacement,
    independently of the others (one v0's realisations per sample)."""
    return np.stack([r[rng.integers(0, r.size, size=(n_boot, r.size))].mean(axis=1) for r in samples], axis=1)


def _bootstrap_reason(v0s: np.ndarray, sizes: list[int], n_boot: int) -> str | None:
    """Why the bootstrap over realisations cannot be made (None when it can)."""
    if n_boot <= 0:
        return "no bootstrap asked for (n_boot = 0)"
    single = [f"{v:.3g}" for v, s in zip(v0s, sizes) if s < 2]
    if single:
        has = "has" if len(single) == 1 else "have"
        return f"the bootstrap over realisations needs two at every v0: v0 = {', '.join(single)} c {has} one"
    return None


def critical_velocity(v0s, ratios, options: AnalysisOptions = STANDALONE, *, n_fit: int = 5) -> CriticalVelocity:
    """v_c from per-realisation M2/M1 values: ``ratios[i]`` is the array of one v0; the
    bootstrap takes ``options.n_boot`` resamples with ``options.seed``.

    Returns v_c (NaN unless placed: module docstring), ``interior``, ``reason`` (why no v_c
    is placed; None when it is), its error ``err`` (bootstrap ``err_stat`` and grid
    ``err_grid`` in quadrature) with ``err_stat_reason`` (why ``err_stat`` is missing), and
    the grid maximum's height <M2/M1>_max with its bootstrap error.
    """
    v0s = np.asarray(v0s, dtype=np.float64)
    order = np.argsort(v0s)
    v0s = v0s[order]
    ratios = [np.asarray(ratios[j], dtype=np.float64) for j in order]
    sizes = [r.size for r in ratios]
    mean = np.array([r.mean() if r.size else np.nan for r in ratios])
    pk = parabola_peak(v0s, mean, n_fit)
    empty = [f"{v:.3g}" for v, s in zip(v0s, sizes) if s == 0]
    if empty:
        pk["cell"], pk["reason"] = None, f"v0 = {', '.join(empty)} c without a finite <M2/M1>"
    cell = pk["cell"]
    interior = cell is not None
    boot_reason = _bootstrap_reason(v0s, sizes, options.n_boot)
    vc_list: list[float] = []
    peak_list: list[float] = []
    if boot_reason is None:  # every v0 has two realisations or more, so none is empty
        for row in bootstrap_means(ratios, options.n_boot, np.random.default_rng(options.seed)):
            b = parabola_peak(v0s, row, n_fit)
            vc_list.append(b["v_c"])
            peak_list.append(b["peak"])
    vcs, peaks = np.asarray(vc_list), np.asarray(peak_list)
    err_stat = float(vcs.std(ddof=1)) if cell and vcs.size > 1 else float("nan")
    err_grid = float((cell[1] - cell[0]) / np.sqrt(12.0)) if cell else float("nan")
    return CriticalVelocity(
        v_c=pk["v_c"] if interior else float("nan"),
        peak=pk["peak"],
        method=pk["method"],
        fit_points=pk["fit_points"],
        cell=cell,
        reason=pk["reason"],
        interior=interior,
        err_stat=err_stat,
        err_stat_reason=boot_reason if interior else pk["reason"],
        err_grid=err_grid,
        err=float(np.hypot(err_stat, err_grid)),
        peak_err=float(peaks.std(ddof=1)) if peaks.size > 1 else float("nan"),
        n_boot=int(vcs.size),
    )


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


def split_velocity(v0s, fractions, options: AnalysisOptions = STANDALONE, *, level: float = 0.5) -> SplitVelocity:
    """v_split (module docstring) from per-realisation largest-fragment fractions:
    ``fractions[i]`` is the array of m_max/M_tot of one v0; the bootstrap takes
    ``options.n_boot`` resamples with ``options.seed``.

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
    out = SplitVelocity(v_split=x, cell=cell, level=level, err=float("nan"), boot_without_crossing=float("nan"))
    if options.n_boot > 0 and cell is not None and all(f.size >= 2 for f in fr):
        boot = bootstrap_means(fr, options.n_boot, np.random.default_rng(options.seed))
        xs = np.array([first_crossing(v0s, row, level)[0] for row in boot])
        ok = np.isfinite(xs)
        out["err"] = float(xs[ok].std(ddof=1)) if ok.sum() > 1 else float("nan")
        out["boot_without_crossing"] = float(1.0 - ok.mean())
    return out
