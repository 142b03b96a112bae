"""The numbers of the report's items 1-6 and 8 (issue 18; docs/analysis.md, "The report"),
taken from the sweep summary (:func:`fraglab.engine.analysis.summary.sweep_summary`) and
the pooled points: one function per item, each returning a JSON-able dict.

Nothing here re-derives a concept: moments and v_c (docs/model.md 10.2), the thickness
collapse (10.3), tau and its verdict (10.5), the classes (10.6) and the velocity collapse
(10.7) come from the summary; this module selects, arranges and compares them.  "At v_c"
means the grid point nearest an interior v_c: a maximum at the edge of the grid is no v_c.  The one quantity
computed here is the mean-mass rescaling of item 3, by the collapse cost of
:func:`fraglab.engine.analysis.collapse.collapse_cost` (docs/model.md 10.7).
"""

from __future__ import annotations

import math

import numpy as np

from ..analysis.collapse import collapse_cost, power_law_fit
from ..analysis.compare import ALTERNATIVES
from ..analysis.massdist import mass_fractions, point_massdist
from ..analysis.velocity import gamma_error_text
from ..spec import CLASS_NAMES

#: Bins with fewer fragments are left out of the mean-mass rescaling, as of the velocity
#: collapse (fit_velocity_collapse's min_count): the log of a small count is biased.
MIN_COUNT = 10
#: The second velocity at which p(m) is reported (item 3), in units of c.
V_HALF = 0.5


def _by_H(rows: list[dict]) -> dict[float, list[dict]]:
    out: dict[float, list[dict]] = {}
    for r in rows:
        out.setdefault(r["H"], []).append(r)
    return {H: sorted(v, key=lambda r: r["v0"]) for H, v in sorted(out.items())}


def nearest(rows: list[dict], v0: float) -> dict:
    """The row of ``rows`` (one thickness) whose v0 is nearest ``v0``."""
    return min(rows, key=lambda r: abs(r["v0"] - v0))


def _vc(t: dict) -> float:
    """v_c of a thickness entry of the summary, NaN where none is placed (None in JSON)."""
    return t["v_c"] if t["v_c"] is not None else float("nan")


def item_critical(summary: dict) -> dict:
    """Item 1: <M2/M1>(v0) per H with its errors, v_c(H) with its errors, and the weighted
    fit v_c ~ H^alpha over the thicknesses with an interior maximum, with chi2/dof and p."""
    pts = [
        {
            "H": r["H"],
            "v0": r["v0"],
            "realisations": r["realisations"],
            "n_fragments": r["n_fragments"],
            "M2_over_M1_mp": r["M2_over_M1_mp"],
            "M2_over_M1_mp_err": r["M2_over_M1_mp_err"],
        }
        for r in summary["points"]
    ]
    keys = (
        "H",
        "n_v0",
        "v_c",
        "v_c_reason",
        "v_c_err",
        "v_c_err_stat",
        "v_c_err_stat_reason",
        "v_c_err_grid",
        "v_c_cell",
        "v_c_method",
        "interior",
        "peak_mp",
        "peak_mp_err",
        "v_split",
        "v_split_err",
        "v_split_cell",
        "v_split_boot_without_crossing",
    )
    vcs = [{k: t.get(k) for k in keys} for t in summary["thickness"]]
    col = summary.get("collapse")
    fit = col["direct"]["alpha"] if col else None
    used = [t["H"] for t in vcs if t["v_c"] is not None]
    split = [t for t in vcs if t["v_split"] is not None and np.isfinite(t["v_split"])]
    fit_split = (
        power_law_fit([t["H"] for t in split], [t["v_split"] for t in split], [t["v_split_err"] for t in split])
        if len(split) >= 2
        else None
    )
    return {
        "points": pts,
        "v_c": vcs,
        "fit": fit,
        "fit_thicknesses": used if fit else [],
        "fit_split": fit_split,
        "fit_split_thicknesses": [t["H"] for t in split] if fit_split else [],
        "errors": "<M2/M1>: standard error of the mean over realisations; v_c: bootstrap over realisations "
        "and the grid cell's w/sqrt(12) in quadrature; v_split: bootstrap over realisations "
        "(engine.analysis.critical)",
    }


def item_collapse(summary: dict, critical: dict) -> dict:
    """Item 2: alpha, beta of <M2/M1> = H^beta phi(v0/H^alpha) from the collapse fit (both
    mass units), its cost as quality (and sqrt(cost), the rms scatter of ln <M2/M1> between
    the collapsed curves), the direct beta, and alpha's agreement with item 1's fit."""
    col = summary.get("collapse")
    if not col:
        return {"fit": None, "reason": "needs at least two thicknesses with an interior maximum of <M2/M1>"}
    fits = {}
    for unit, f in col["fit"].items():
        f = dict(f)
        if f.get("cost") is not None:
            f["rms_scatter_ln"] = math.sqrt(f["cost"])
        fits[unit] = f
    out = {
        "fit": fits,
        "direct_beta": {u: col["direct"][f"beta_{u}"] for u in ("mp", "Mtot")},
        "note": col["note"],
        "thicknesses": critical["fit_thicknesses"],
    }
    a1, a2 = critical["fit"], fits.get("mp", {})
    if a1 and a1.get("err") is not None and a2.get("alpha_err") is not None:
        diff = a2["alpha"] - a1["exponent"]
        comb = math.hypot(a1["err"], a2["alpha_err"])
        out["alpha_agreement"] = {
            "difference": diff,
            "combined_err": comb,
            "z": abs(diff) / comb if comb > 0 else None,
            "agree": bool(comb > 0 and abs(diff) <= 2 * comb),
            "criterion": "|alpha_collapse - alpha_v_c| <= 2 sqrt(err_1^2 + err_2^2)",
        }
    return out


def quotes_tau(v: dict | None) -> bool:
    """Whether a verdict quotes a tau (a power law, or a power law with cut-off)."""
    return v is not None and v.get("kind") in ("power_law", "cutoff") and v.get("tau") is not None


def _tau_row(r: dict) -> dict:
    """One point's tau: the verdict, the MLE window and its diagnostics, LS where quoted."""
    v, mle, ls, ag = r.get("tau_verdict") or {}, r.get("tau_mle") or {}, r.get("tau_ls") or {}, r.get("tau_agreement")
    cmp_ = mle.get("compare") or {}
    favoured = sorted(
        alt for alt in ALTERNATIVES if isinstance(cmp_.get(alt), dict) and cmp_[alt].get("verdict") == alt
    )
    quoted = v.get("kind") == "power_law" and v.get("tau") is not None
    return {
        "H": r["H"],
        "v0": r["v0"],
        "n_fragments": r["n_fragments"],
        "verdict": v,
        "mle_window": [mle.get("s_lo"), mle.get("s_hi")] if mle else None,
        "p_gof": mle.get("p_gof"),
        "alternatives_favoured": favoured,
        "mle_ls_agree": ag.get("agree") if ag else None,
        "mle_ls_z": ag.get("z") if ag else None,
        "ls_tau": ls.get("tau") if quoted else None,
        "ls_err": ls.get("err") if quoted else None,
    }


def mean_rescaling(points: list, v_c: float) -> dict:
    """Does p(m) of different v0 collapse when m is divided by the mean fragment mass <m>
    (of all fragments, m/M_tot)?  The collapse cost (mean variance of ln p between curves,
    docs/analysis.md) of x = m/<m>, y = <m> p(m) against that of the raw p(m), over the v0
    above v_c (all v0 when fewer than two lie above), bins of at least MIN_COUNT fragments."""
    above = [p for p in points if math.isfinite(v_c) and p.v0 > v_c]
    use, label = (above, "v0 > v_c") if len(above) >= 2 else (points, "all v0")
    raw, scaled, means = [], [], []
    for p in use:
        md = point_massdist(p, per_realisation=False)
        mean = float(np.mean(mass_fractions(p))) if p.n_fragments else float("nan")
        keep = md.counts["all"] >= MIN_COUNT
        x, y = md.bin_centres[keep], md.p["all"][keep]
        raw.append((x, y))
        scaled.append((x / mean, y * mean))
        means.append({"v0": p.v0, "mean_mass": mean})
    c_raw = collapse_cost(raw, log_x=True) if len(use) >= 2 else float("inf")
    c_sc = collapse_cost(scaled, log_x=True) if len(use) >= 2 else float("inf")
    ok = math.isfinite(c_raw) and math.isfinite(c_sc)
    return {
        "v0_set": label,
        "v0": [p.v0 for p in use],
        "mean_mass": means,
        "cost_raw": c_raw,
        "cost_rescaled": c_sc,
        "rms_raw": math.sqrt(c_raw) if ok else None,
        "rms_rescaled": math.sqrt(c_sc) if ok else None,
        "ratio": c_sc / c_raw if ok and c_raw > 0 else None,
    }


def item_tau(summary: dict, points: list) -> dict:
    """Item 3: the verdict on p(m) at the grid point nearest v_c and nearest 0.5 c per H
    (the thinnest and thickest plates drawn), tau(v0) for every point with its verdict, and
    the mean-mass rescaling per H."""
    rows = _by_H(summary["points"])
    thick = {t["H"]: t for t in summary["thickness"]}
    at, rescale = [], []
    for H, rs in rows.items():
        vc = _vc(thick[H])
        a = nearest(rs, vc) if math.isfinite(vc) else None
        b = nearest(rs, V_HALF)
        at.append(
            {
                "H": H,
                "v_c": vc,
                "v0_at_v_c": a["v0"] if a else None,
                "verdict_at_v_c": a["tau_verdict"] if a else None,
                "v0_at_half_c": b["v0"],
                "verdict_at_half_c": b["tau_verdict"],
            }
        )
        pts = sorted((p for p in points if p.H == H), key=lambda p: p.v0)
        rescale.append({"H": H, **mean_rescaling(pts, vc)})
    hs = list(rows)
    return {
        "at": at,
        "thin": hs[0],
        "thick": hs[-1],
        "v_half": V_HALF,
        "tau_v0": [_tau_row(r) for rs in rows.values() for r in rs],
        "mean_rescaling": rescale,
    }


def _class_verdicts(r: dict) -> dict:
    return {c: (r.get("tau_classes") or {}).get(c, {}).get("verdict") for c in CLASS_NAMES}


def item_subsets(summary: dict) -> dict:
    """Item 4: each class's share of the fragments and of the mass against v0 per H, and
    its verdict on p_X(m) (tau where quoted) at every point, at v_c and at the highest v0."""
    rows = _by_H(summary["points"])
    thick = {t["H"]: t for t in summary["thickness"]}
    shares = [
        {
            "H": r["H"],
            "v0": r["v0"],
            "number": r["class_fraction"],
            "mass": r["class_mass_fraction"],
            "verdicts": _class_verdicts(r),
        }
        for rs in rows.values()
        for r in rs
    ]
    at = []
    for H, rs in rows.items():
        vc = _vc(thick[H])
        a = nearest(rs, vc) if math.isfinite(vc) else None
        at.append(
            {
                "H": H,
                "v0_at_v_c": a["v0"] if a else None,
                "at_v_c": _class_verdicts(a) if a else None,
                "v0_max": rs[-1]["v0"],
                "at_v0_max": _class_verdicts(rs[-1]),
            }
        )
    return {"shares": shares, "at": at}


def item_velocity_collapse(summary: dict) -> dict:
    """Item 5: gamma of p_X = v0^gamma Psi(m v0^gamma) per H and class (all fragments too) with
    its error and how it was found, and the master-curve fit Psi = A x^-tau exp(-(x/x*)^kappa);
    where a fit is missing, why (:mod:`fraglab.engine.analysis.velocity`)."""
    return {
        "by_H": [
            {"H": e["H"], "reason": e["reason"], "classes": {}}
            if e["reason"]
            else {"H": e["H"], "v0": e["v0"], "classes": e["classes"], "bootstrap_note": e["bootstrap_note"]}
            for e in summary["velocity_collapse"]
        ]
    }


def singles_fraction(p) -> float | None:
    """The fraction of a point's fragments that are single spheres (s = 1)."""
    return float(np.mean(p.fragment_size == 1)) if p.n_fragments else None


def item_below(summary: dict, points: list) -> dict:
    """Item 6: below v_c, per point: the verdict on p(m), the largest and second-largest
    fragments (m/M_tot), the fragment count, the fraction of single spheres and <M2/M1>."""
    thick = {t["H"]: t for t in summary["thickness"]}
    singles = {(p.H, p.v0): singles_fraction(p) for p in points}
    out = []
    for r in summary["points"]:
        vc = _vc(thick[r["H"]])
        if not (math.isfinite(vc) and r["v0"] < vc):
            continue
        out.append(
            {
                "H": r["H"],
                "v0": r["v0"],
                "v0_over_v_c": r["v0"] / vc,
                "realisations": r["realisations"],
                "largest_fraction": r["largest_fraction"],
                "largest_fraction_err": r["largest_fraction_err"],
                "second_largest_fraction": r["second_largest_fraction"],
                "n_fragments": r["n_fragments"],
                "n_fragments_err": r["n_fragments_err"],
                "singles_fraction": singles[(r["H"], r["v0"])],
                "M2_over_M1_mp": r["M2_over_M1_mp"],
                "M2_over_M1_mp_err": r["M2_over_M1_mp_err"],
                "verdict": r["tau_verdict"],
            }
        )
    return {"rows": out}


def item_regions(summary: dict) -> dict:
    """Item 9: per point the region split of the plate (:func:`fraglab.engine.analysis.regions.region_split`):
    the boundaries and how they were chosen (the destroyed zone's r_d with its error), and per
    region its share of the fragments and of the mass, its single spheres and its verdict."""
    rows, how = [], None
    for r in summary["points"]:
        rg = r.get("regions")
        if not rg:
            continue
        how = how or {k: rg[k] for k in ("variable", "unit", "source", "site_source", "rule")}
        dz = rg.get("destroyed_zone") or {}
        rows.append(
            {
                "H": r["H"],
                "v0": r["v0"],
                "boundaries": rg["boundaries"],
                "r_d": dz.get("r_d"),
                "r_d_err": dz.get("err"),
                "regions": [
                    {
                        k: g[k]
                        for k in (
                            "name",
                            "lo",
                            "hi",
                            "n_fragments",
                            "fragment_share",
                            "mass_share",
                            "mass_share_without_largest",
                            "single_fraction",
                            "verdict",
                        )
                    }
                    for g in rg["regions"]
                ],
            }
        )
    return {"how": how, "rows": rows}


def _power_law_row(quantity: str, fit: dict | None) -> dict:
    """An item-8 row for the exponent of a power_law_fit, with its chi2/dof and p where known."""
    return {
        "quantity": quantity,
        "H": None,
        "value": fit["exponent"] if fit else None,
        "err": fit["err"] if fit else None,
        "note": (
            f"chi2/dof = {fit['chi2_red']:.3g}, p = {fit['p_chi2']:.2g}"
            if fit and fit.get("chi2_red") is not None
            else ""
        ),
    }


def item_predictions(items: dict) -> dict:
    """Item 8: the predictions in one list, each with its error, as a reader would quote them."""
    rows = []
    for t in items["1"]["v_c"]:
        rows.append(
            {
                "quantity": "v_c / c",
                "H": t["H"],
                "value": t["v_c"],
                "err": t["v_c_err"],
                "note": t["v_c_reason"] or (f"error: {t['v_c_err_stat_reason']}" if t["v_c_err_stat_reason"] else ""),
            }
        )
        crossed = t["v_split"] is not None and math.isfinite(t["v_split"])
        rows.append(
            {
                "quantity": "v_split / c (m_max/M_tot = 1/2)",
                "H": t["H"],
                "value": t["v_split"] if crossed else None,
                "err": t["v_split_err"] if crossed else None,
                "note": "" if crossed else "no crossing inside the grid",
            }
        )
    rows.append(_power_law_row("alpha from v_c ~ H^alpha", items["1"]["fit"]))
    rows.append(_power_law_row("alpha from v_split ~ H^alpha", items["1"]["fit_split"]))
    col = (items["2"].get("fit") or {}).get("mp") or {}
    for k in ("alpha", "beta"):
        rows.append(
            {
                "quantity": f"{k} from the thickness collapse [m_p]",
                "H": None,
                "value": col.get(k),
                "err": col.get(f"{k}_err"),
                "note": col.get("err_method", ""),
            }
        )
    for a in items["3"]["at"]:
        for key, label in (("at_v_c", "at v_c"), ("at_half_c", f"at {items['3']['v_half']:g} c")):
            v = a[f"verdict_{key}"] or {}
            rows.append(
                {
                    "quantity": f"tau {label}",
                    "H": a["H"],
                    "value": v.get("tau"),
                    "err": v.get("err"),
                    "note": (
                        f"v0 = {a[f'v0_{key}']:.3g} c"
                        + (", power law with cut-off" if v.get("kind") == "cutoff" else "")
                    )
                    if a[f"v0_{key}"] is not None
                    else "",
                    "verdict": v,
                }
            )
    for e in items["5"]["by_H"]:
        if not e["classes"]:
            rows.append({"quantity": "gamma", "H": e["H"], "value": None, "err": None, "note": e["reason"]})
        for cls, g in e["classes"].items():
            rows.append(
                {
                    "quantity": f"gamma ({cls})",
                    "H": e["H"],
                    "value": g.get("gamma"),
                    "err": g.get("gamma_err"),
                    "note": g["note"] if g.get("gamma") is None else gamma_error_text(g),
                }
            )
    return {"rows": rows}
