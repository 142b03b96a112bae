"""The velocity collapse p_X(m) = v0^gamma Psi(m v0^gamma) of one thickness over the v0 above
v_c (docs/model.md 10.7, docs/analysis.md): the one definition that the summary (``fraglab
analyze``, the report, the API) and the collapse figure (:func:`fraglab.engine.figures.plots.collapse`)
both use, so that they quote one gamma with one error.

Per class (and all fragments): gamma by the collapse cost (:func:`.collapse.fit_velocity_collapse`,
bins of at least 10 fragments), its error the bootstrap over realisations (each v0's
realisations resampled ``options.collapse_boot`` times, p_X recomputed on the same bin edges, gamma
refitted) where every v0 has two realisations, else the half-width where the cost rises by
10 % (``err_method`` says which, ``bootstrap_note`` why there is no bootstrap); the master
curve Psi fitted to the collapsed points, each resample at its own gamma.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..spec import CLASS_NAMES
from .collapse import fit_master_curve, fit_velocity_collapse
from .massdist import MassDistribution, point_massdist
from .options import AnalysisOptions

#: a class is fitted where at least two v0 have this many bins of at least MIN_COUNT fragments
MIN_FILLED_BINS, MIN_COUNT = 3, 10


def above_vc(H: float, v0s, v_c: float, v_c_reason: str | None = None) -> tuple[list[int], str | None]:
    """Indices of the v0 above v_c, and why there is no collapse (None when there is one)."""
    if not np.isfinite(v_c):
        return [], f"no v_c is placed ({v_c_reason or 'not determined'}), so no v0 is known to lie above it"
    idx = [j for j, v in enumerate(v0s) if v > v_c]
    if len(idx) < 2:
        return [], f"a velocity collapse needs at least two v0 above v_c = {v_c:.3g} c; H = {H:g} has {len(idx)}"
    return idx, None


def gamma_error_text(g: dict) -> str:
    """How gamma's error was found, in words (the report's table and the figure's titles)."""
    if g.get("n_boot"):
        return f"bootstrap over realisations, {g['n_boot']} resamples"
    note = g.get("bootstrap_note")
    return g.get("err_method", "") + (f"; no bootstrap: {note}" if note else "")


def _class_collapse(cls: str, points, mds, boot_md) -> dict:
    """gamma and the master curve of class ``cls`` over ``points`` (their ``mds``), or
    ``{"gamma": None, "note": why}``."""
    v0s = [p.v0 for p in points]
    xs = [m.bin_centres for m in mds]
    ps = [m.p[cls] for m in mds]
    ns = [m.counts[cls] for m in mds]
    if sum(int((n >= MIN_COUNT).sum()) >= MIN_FILLED_BINS for n in ns) < 2:
        return {
            "gamma": None,
            "note": f"not fitted: fewer than two v0 with {MIN_FILLED_BINS} bins of {MIN_COUNT} fragments",
        }
    boot_p = [[b.p[cls] for b in row] for row in boot_md] or None
    g = fit_velocity_collapse(v0s, xs, ps, counts_list=ns, min_count=MIN_COUNT, boot_lists=boot_p, keep_boot=True)
    g_boot = g.pop("gamma_boot", [])
    if not g["determined"]:
        note = (
            "no collapse minimum inside gamma in [-6, 6]"
            if g["at_bound"] or not np.isfinite(g["cost"])
            else f"at gamma = {g['gamma']:.3g} consecutive rescaled curves share only "
            f"{100 * g['common_range']:.0f} % of their ranges: not a collapse"
        )
        return {"gamma": None, "note": note}
    gam = g["gamma"]
    X = np.concatenate([x * v**gam for x, v in zip(xs, v0s)])
    Y = np.concatenate([p_ * v ** (-gam) for p_, v in zip(ps, v0s)])
    N = np.concatenate(ns)
    # master-curve resamples: each at its own gamma (so the error carries gamma's)
    mboot = [
        (
            np.concatenate([x * v**gb for x, v in zip(xs, v0s)]),
            np.concatenate([b.p[cls] * v ** (-gb) for b, v in zip(row, v0s)]),
            np.concatenate([b.counts[cls] for b in row]),
        )
        for gb, row in zip(g_boot, boot_md)
        if np.isfinite(gb)
    ]
    g["master"] = fit_master_curve(X, Y, N, boot=mboot or None) if np.isfinite(g["cost"]) else None
    return g


def _bootstrap(H: float, points, mds, collapse_boot: int, seed: int) -> tuple[list[list[MassDistribution]], str | None]:
    """p_X of every resample (each v0's realisations resampled on its own, the same bin
    edges), and why there are none (None when there are)."""
    if collapse_boot <= 0:
        return [], "none asked for (collapse_boot = 0)"
    single = [f"{p.v0:.3g}" for p in points if p.n_realisations < 2]
    if single:
        return [], f"v0 = {', '.join(single)} c {'has' if len(single) == 1 else 'have'} one realisation"
    rng = np.random.default_rng([seed, int(round(1000 * H))])
    return [
        [
            point_massdist(
                p.select(rng.integers(0, p.n_realisations, p.n_realisations)), edges=m.bin_edges, per_realisation=False
            )
            for p, m in zip(points, mds)
        ]
        for _ in range(collapse_boot)
    ], None


def velocity_collapse(
    H: float,
    points,
    v_c: float,
    *,
    mds=None,
    v_c_reason: str | None = None,
    options: AnalysisOptions = AnalysisOptions(),
) -> dict[str, Any]:
    """The velocity collapse of thickness ``H`` (its ``points`` by v0, their p(m) ``mds``) over
    the v0 above ``v_c``: ``{"H", "v_c", "v0", "velocity_unit", "classes", "reason", "bootstrap_note"}``,
    ``reason`` saying why there is none (``classes`` then empty)."""
    mds = mds if mds is not None else [point_massdist(p) for p in points]
    idx, reason = above_vc(H, [p.v0 for p in points], v_c, v_c_reason)
    entry: dict[str, Any] = {"H": H, "v_c": v_c, "v0": [points[j].v0 for j in idx], "velocity_unit": "c"}
    entry.update(classes={}, reason=reason)
    if reason is not None:
        entry["bootstrap_note"] = None
        return entry
    sub, sub_md = [points[j] for j in idx], [mds[j] for j in idx]
    boot_md, entry["bootstrap_note"] = _bootstrap(H, sub, sub_md, options.collapse_boot, options.seed)
    for cls in ("all",) + CLASS_NAMES:
        g = _class_collapse(cls, sub, sub_md, boot_md)
        if g["gamma"] is not None:
            g["bootstrap_note"] = entry["bootstrap_note"]
        entry["classes"][cls] = g
    return entry
