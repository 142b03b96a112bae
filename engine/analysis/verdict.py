"""One verdict per point on p(s): a power law (with its tau and window), a power law with
a cut-off, curved (no single tau), or too few fragments (docs/analysis.md, "Verdict").

:func:`assess_shape` chooses the window and decides the shape; :func:`verdict` turns
that and the fits into the verdict that ``fraglab analyze``, the web page and the figures
show.  The rules, in order:

1. **Too few fragments** when no window qualifies: 0.1 N < 10 s_min (no window from s_min
   spans a decade), fewer than ``n_min`` fragments in [s_min, 0.1 N], or the fragments there
   span less than a decade (a p(s) too steep for a decade).
2. **Upper end** (:func:`upper_end`): the power law fitted on [s_lo, t] is extrapolated to
   (t, 0.1 N] for t on a grid of :data:`HI_STEPS` per decade (:func:`.shape.extrapolated_count`);
   when the largest excess has z > :data:`Z_HUMP` and holds at most
   :data:`HUMP_PER_REALISATION` fragments per realisation (a hump of large fragments, not
   a shallower tail), the window ends at that t, else at 0.1 N.
3. **Shape** on [s_lo, s_hi], with s_lo chosen by the KS distance (Clauset, Shalizi &
   Newman 2009, section 3.3) once for the power law and once (over s >= :data:`FLEX_S_MIN`)
   for the most flexible model (power law x cut-off x quadratic term, :mod:`.shape`), tests on both windows
   (p < :data:`.shape.P_SHAPE`): a significant cut-off -> power law with cut-off (the
   truncated power law is the reported fit, on its own KS window), unless curvature is left
   once the cut-off is fitted in that window -> curved; else a significant quadratic term
   -> curved; else a power law.
4. **Quoting**: a tau is quoted only from a window of at least :data:`N_QUOTE` fragments and
   inside :data:`TAU_RANGE`; otherwise "too few fragments" or "exponent out of range".
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .shape import bootstrap_model, extrapolated_count, select_lower_bound_model, shape_tests
from .tau import select_lower_bound_discrete

#: Fewest fragments in a window whose exponent is quoted as tau.
N_QUOTE = 100
#: Exponents outside this open interval are not quoted as tau.
TAU_RANGE = (1.0, 4.0)
#: An excess of large fragments above t with z above this ends the window at t ...
Z_HUMP = 2.5
#: ... when it is a hump (at most this many excess fragments per realisation: the residue or
#: spanning fragments of each run), not the shallower tail of a bend.
HUMP_PER_REALISATION = 2.0
#: Candidate upper ends per decade below 0.1 N.
HI_STEPS = 10
#: The flexible model's window starts at s >= 3: s = 1 and 2 are tested on their own against
#: the extrapolated power law (the single-sphere diagnostic), so a debris excess there
#: cannot pass for curvature.
FLEX_S_MIN = 3
#: Verdict kinds and their headline.
KINDS = {
    "power_law": "power law",
    "cutoff": "power law with cut-off",
    "curved": "curved: no single τ",
    "too_few": "too few fragments",
    "out_of_range": "exponent out of range",
    "untested": "no verdict",
}


def upper_end(s, s_lo: int, s_hi_max: int, n_realisations: int, *, min_decades: float = 1.0) -> dict:
    """The upper end of the window chosen by the data (rule 2 of the module docstring):
    ``s_hi``, ``rule`` ("0.1 N" or "hump"), the excess ``z_max`` and the ``scan``."""
    scan: list[dict] = []
    k = 1
    while True:
        t = int(math.floor(s_hi_max * 10 ** (-k / HI_STEPS)))
        if t < 10**min_decades * s_lo:
            break
        if not scan or t != scan[-1]["t"]:
            e = extrapolated_count(s, s_lo, t, t + 1, s_hi_max)
            if e is not None:
                scan.append({"t": t, **e})
        k += 1
    out: dict[str, Any] = {
        "s_hi_max": int(s_hi_max),
        "s_hi": int(s_hi_max),
        "rule": "0.1 N",
        "z_max": None,
        "scan": scan,
    }
    if scan:
        best = max(scan, key=lambda e: e["z"])
        out["z_max"] = best["z"]
        if best["z"] > Z_HUMP and best["n_obs"] - best["n_exp"] <= HUMP_PER_REALISATION * n_realisations:
            out.update({"s_hi": best["t"], "rule": "hump", "hump": best})
    return out


def _too_few(reason: str) -> dict:
    return {"kind": "too_few", "reason": reason}


def assess_shape(
    sizes, s_hi_max: int, n_realisations: int, *, s_min: int = 2, n_min: int = 50, s_lo: int | None = None
) -> dict:
    """Window and shape of one point's p(s) (rules 1-3 of the module docstring).

    Returns ``kind`` ("power_law", "cutoff", "curved" or "too_few" with ``reason``), and
    when a window qualifies ``s_lo``/``s_hi`` (the power law's window), ``upper_end``,
    ``windows`` (the KS choices), ``tests`` (:func:`.shape.shape_tests` on each window) and
    ``decided_by``.  ``s_lo`` fixes the lower end of every window."""
    s = np.asarray(sizes).astype(np.int64)
    if s_hi_max < 10 * s_min:
        return _too_few(f"0.1 N = {s_hi_max} < {10 * s_min}: no window from s >= {s_min} spans a decade")
    lo = s_min if s_lo is None else int(s_lo)
    inside = s[(s >= lo) & (s <= s_hi_max)]
    if inside.size < n_min:
        return _too_few(f"{inside.size} fragments with s in [{lo}, {s_hi_max}]: fewer than {n_min} for any fit")
    if inside.max() < 10 * lo:
        return _too_few(
            f"the {inside.size} fragments with s in [{lo}, {s_hi_max}] span less than a decade "
            f"(largest s = {inside.max()} < {10 * lo})"
        )

    def pl_window(s_hi):
        if s_lo is not None:
            return int(s_lo)
        sel = select_lower_bound_discrete(s, s_hi, n_min=n_min, s_min=s_min)
        return None if sel is None else sel["s_lo"]

    a = pl_window(s_hi_max)
    if a is None:
        return _too_few(f"no window [s_lo >= {s_min}, {s_hi_max}] spanning a decade holds {n_min} fragments")
    up = upper_end(s, a, s_hi_max, n_realisations)
    s_hi = up["s_hi"]
    if s_hi != s_hi_max:
        a = pl_window(s_hi)
        if a is None:
            return _too_few(
                f"below the hump at s > {s_hi} no window from s >= {s_min} spanning a decade holds {n_min} fragments"
            )
    flex = (
        a
        if s_lo is not None
        else select_lower_bound_model(s, s_hi, "curved_cutoff", s_min=max(s_min, FLEX_S_MIN), n_min=n_min)
    )
    a_flex = flex if isinstance(flex, int) else (a if flex is None else flex["s_lo"])
    tests = {"power_law_window": shape_tests(s, a, s_hi)}
    if a_flex != a:
        tests["flexible_window"] = shape_tests(s, a_flex, s_hi)
    sig = lambda key: [w for w, t in tests.items() if t[key]["significant"]]
    if sig("cutoff"):
        beyond = [w for w in sig("cutoff") if tests[w]["beyond_cutoff"]["significant"]]
        kind, by = ("curved", ("beyond_cutoff", beyond[0])) if beyond else ("cutoff", ("cutoff", sig("cutoff")[0]))
    elif sig("curvature"):
        kind, by = "curved", ("curvature", sig("curvature")[0])
    else:
        kind, by = "power_law", None
    return {
        "kind": kind,
        "s_lo": int(a),
        "s_hi": int(s_hi),
        "upper_end": up,
        "windows": {"power_law_window": [int(a), int(s_hi)], "flexible_window": [int(a_flex), int(s_hi)]},
        "tests": tests,
        "decided_by": None if by is None else {"test": by[0], "window": by[1]},
    }


def cutoff_fit(
    sizes,
    offsets,
    s_hi: int,
    *,
    s_min: int = 2,
    n_min: int = 50,
    s_lo: int | None = None,
    n_boot: int = 200,
    seed: int = 0,
) -> dict | None:
    """The truncated power law s^-tau exp(-s/s*) reported for a cut-off: its lower end by
    its own KS distance (or ``s_lo``), tau and s* with bootstrap-over-realisations errors
    (window fixed; Fisher errors when there are fewer than two realisations)."""
    from .compare import DiscreteWindow
    from .shape import fit_model

    if s_lo is None:
        sel = select_lower_bound_model(sizes, s_hi, "cutoff", s_min=s_min, n_min=n_min)
        if sel is None:
            return None
        a, f = sel["s_lo"], sel["fit"]
    else:
        a = int(s_lo)
        f = fit_model(DiscreteWindow(sizes, a, s_hi), "cutoff")
    tau, inv = (float(v) for v in f["theta"])
    boot = bootstrap_model(sizes, offsets, a, s_hi, "cutoff", n_boot=n_boot, seed=seed)
    if boot.shape[0] > 1:
        err, method = float(boot[:, 0].std(ddof=1)), "bootstrap over realisations, window fixed"
        inv_err = float(boot[:, 1].std(ddof=1))
    else:
        err, inv_err, method = float(f["err"][0]), float(f["err"][1]), "Fisher"
    n = int(np.sum((np.asarray(sizes) >= a) & (np.asarray(sizes) <= s_hi)))
    return {
        "tau": tau,
        "err": err,
        "s_star": 1.0 / inv if inv > 0 else float("inf"),
        "s_star_err": inv_err / inv**2 if inv > 0 else float("nan"),
        "s_lo": int(a),
        "s_hi": int(s_hi),
        "n_tail": n,
        "err_method": method,
        "method": "discrete truncated power law s^-tau exp(-s/s*), maximum likelihood, s_lo by KS",
    }


def _quotable(tau: float, n: int, window: str) -> dict | None:
    """Rule 4: None when tau may be quoted, else the verdict that replaces it."""
    if n < N_QUOTE:
        return {"kind": "too_few", "reason": f"{n} fragments in the window {window}: a tau needs at least {N_QUOTE}"}
    if not (TAU_RANGE[0] < tau < TAU_RANGE[1]):
        return {
            "kind": "out_of_range",
            "reason": f"the fitted exponent lies outside ({TAU_RANGE[0]:g}, {TAU_RANGE[1]:g}): not quoted as tau",
        }
    return None


def verdict(shape: dict | None, mle: dict | None, cutoff: dict | None, pf: float = float("nan")) -> dict:
    """The verdict of one point from :func:`assess_shape`, the power-law MLE and (for a
    cut-off) :func:`cutoff_fit`: ``kind`` (:data:`KINDS`), ``text`` (the line a reader sees)
    and the numbers behind it; ``tau``/``err`` only where a tau is quoted."""
    if shape is None:
        return {"kind": "untested", "text": "no verdict: the shape tests need fragment sizes (the particle mass)"}
    out: dict[str, Any] = {"kind": shape["kind"], "tau": None, "err": None}
    up = shape.get("upper_end")
    if up is not None:
        out["upper_end"] = {k: up[k] for k in ("s_hi_max", "s_hi", "rule", "z_max")}
    if shape["kind"] == "too_few":
        out["reason"] = shape["reason"]
    elif shape["kind"] == "curved":
        t = shape["tests"][shape["decided_by"]["window"]]
        a, b = t["window"]
        s0, s1 = t["curvature"]["local_slope"]
        out.update(
            {
                "s_lo": a,
                "s_hi": b,
                "local_slope": [s0, s1],
                "n": t["n"],
                "reason": f"local slope {s0:.2f} at s = {a} to {s1:.2f} at s = {b} "
                f"({shape['decided_by']['test'].replace('_', ' ')} test p = "
                f"{t[shape['decided_by']['test']]['p']:.2g})",
            }
        )
    elif shape["kind"] == "cutoff":
        fit = cutoff
        if fit is None:
            out.update({"kind": "curved", "reason": "cut-off significant but no truncated power law could be fitted"})
        else:
            win = f"[{fit['s_lo']}, {fit['s_hi']}]"
            out.update(
                {
                    "s_lo": fit["s_lo"],
                    "s_hi": fit["s_hi"],
                    "n": fit["n_tail"],
                    "s_star": fit["s_star"],
                    "s_star_err": fit["s_star_err"],
                }
            )
            q = _quotable(fit["tau"], fit["n_tail"], win)
            if q:
                out.update(q)
            else:
                out.update({"tau": fit["tau"], "err": fit["err"]})
    elif mle is None:
        out.update({"kind": "too_few", "reason": "no power-law fit in the window"})
    else:
        win = f"[{mle['s_lo']}, {mle['s_hi']}]"
        out.update({"s_lo": mle["s_lo"], "s_hi": mle["s_hi"], "n": mle["n_tail"]})
        q = _quotable(mle["tau"], mle["n_tail"], win)
        if q:
            out.update(q)
        else:
            out.update({"tau": mle["tau"], "err": mle["err"]})
    if math.isfinite(pf) and "s_lo" in out:
        out["mu_lo"], out["mu_hi"] = out["s_lo"] * pf, out["s_hi"] * pf
    out["text"] = verdict_text(out)
    return out


def verdict_text(v: dict) -> str:
    """The one line of a verdict: "power law, τ = 2.01 ± 0.03 over s in [3, 250]", ..."""
    kind = v["kind"]
    if kind == "power_law":
        txt = f"power law, τ = {v['tau']:.3g} ± {v['err']:.2g} over s in [{v['s_lo']}, {v['s_hi']}]"
        up = v.get("upper_end") or {}
        if up.get("rule") == "hump":
            txt += f" (ends below a hump of large fragments; 0.1 N = {up['s_hi_max']})"
        return txt
    if kind == "cutoff":
        return (
            f"power law with cut-off, τ = {v['tau']:.3g} ± {v['err']:.2g}, s* = {v['s_star']:.3g}"
            + (f" ± {v['s_star_err']:.2g}" if math.isfinite(v.get("s_star_err", float("nan"))) else "")
            + f" over s in [{v['s_lo']}, {v['s_hi']}] (truncated power law reported)"
        )
    if kind == "curved":
        where = f" over s in [{v['s_lo']}, {v['s_hi']}]" if "s_lo" in v else ""
        return f"curved: no single τ{where}; {v['reason']}"
    if kind in ("too_few", "out_of_range"):
        return f"{KINDS[kind]}: {v['reason']}"
    return KINDS[kind]
