"""Critical velocity v_c(H): the position of the maximum of <M2/M1>(v0) (docs/model.md 10.2).

The grid maximum is refined by a least-squares parabola through the 3-5 grid points
around it (5 where the grid allows, never past its ends); the vertex is used when the
parabola opens downwards and its vertex lies inside the fitted points, else the grid
maximum.  Uncertainty: bootstrap over realisations (each v0's realisations resampled
with replacement, independently).
"""
from __future__ import annotations

import numpy as np


def parabola_peak(v: np.ndarray, y: np.ndarray, n_fit: int = 5) -> dict:
    """Refined maximum of y(v) on a grid: vertex of the parabola through n_fit points."""
    v = np.asarray(v, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    ok = np.isfinite(y)
    v, y = v[ok], y[ok]
    if v.size == 0:
        return {"v_c": float("nan"), "peak": float("nan"), "method": "none"}
    i = int(np.argmax(y))
    n_fit = int(min(max(n_fit, 3), 5, v.size))
    if v.size < 3 or i == 0 or i == v.size - 1:
        return {"v_c": float(v[i]), "peak": float(y[i]), "method": "grid maximum (at the edge or < 3 points)",
                "fit_points": [float(v[i])]}
    half = n_fit // 2
    a = max(0, min(i - half, v.size - n_fit))
    sl = slice(a, a + n_fit)
    vv, yy = v[sl], y[sl]
    c2, c1, c0 = np.polyfit(vv, yy, 2)
    if c2 < 0:
        vc = -c1 / (2 * c2)
        if vv[0] <= vc <= vv[-1]:
            return {"v_c": float(vc), "peak": float(c0 - c1 ** 2 / (4 * c2)),
                    "method": f"parabola through {n_fit} points", "fit_points": [float(x) for x in vv]}
    return {"v_c": float(v[i]), "peak": float(y[i]), "method": "grid maximum (parabola not concave)",
            "fit_points": [float(x) for x in vv]}


def critical_velocity(v0s, ratios, *, n_fit: int = 5, n_boot: int = 500, seed: int = 0) -> dict:
    """v_c from per-realisation M2/M1 values: ``ratios[i]`` is the array of one v0.

    Returns v_c, its bootstrap error ``err``, the peak height <M2/M1>_max and its error.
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
        # resample every v0 independently, vectorised per v0
        boot_means = np.stack([r[rng.integers(0, r.size, size=(n_boot, r.size))].mean(axis=1) for r in ratios],
                              axis=1)                                # (B, n_v)
        for row in boot_means:
            pk = parabola_peak(v0s, row, n_fit)
            vc_list.append(pk["v_c"])
            peak_list.append(pk["peak"])
    vcs, peaks = np.asarray(vc_list), np.asarray(peak_list)
    out["err"] = float(vcs.std(ddof=1)) if vcs.size > 1 else float("nan")
    out["peak_err"] = float(peaks.std(ddof=1)) if peaks.size > 1 else float("nan")
    out["n_boot"] = int(vcs.size)
    out["interior"] = bool(0 < int(np.nanargmax(mean)) < v0s.size - 1) if np.isfinite(mean).any() else False
    return out
