"""Figures of a sweep, drawn onto matplotlib objects that the caller owns.

One function per figure kind of ``fraglab plot``:

* :func:`massdist` (one Axes): p(m) at up to eight v0 of one thickness, each with its
  MLE (dashed) and least-squares (dotted) power law over its own window;
* :func:`moments` (one Axes, optionally a second for the thickness collapse):
  <M2/M1> against v0 per thickness, v_c dotted;
* :func:`subsets` (a Figure: one panel per chosen v0): p_X(m) of the bulk, surface and
  spanning fragments beside the whole, each class with its own MLE guide;
* :func:`collapse` (a Figure: 2 x 2 panels): the velocity collapse of the partial
  distributions with the master curve Psi;
* :func:`slope` (one Axes): the local slope -d ln p / d ln m against m with its bootstrap
  band and the verdict.

Power-law guides are drawn only where the point's verdict (:mod:`.analysis.verdict`) is a
power law (the truncated power law where it is a cut-off).

``points`` is what :func:`fraglab.engine.io.results_io.read_sweep_h5` returns first (or
anything :func:`fraglab.engine.analysis.as_points` accepts).  Each function returns
what it drew on.  This module never imports ``matplotlib.pyplot`` and never picks a
backend: it works in notebooks and in the whole figures of ``fraglab plot`` and the web pages (:mod:`fraglab.engine.figures.standard`).
"""

from __future__ import annotations

import textwrap

import numpy as np

from ..analysis import (
    AnalysisOptions,
    as_points,
    class_tau_reports,
    critical_velocity,
    point_massdist,
    point_moments,
    sweep_summary,
    tau_report,
)
from ..analysis.collapse import psi_model
from ..analysis.critical import CriticalVelocity
from ..analysis.shape import local_slope
from ..analysis.tau import S_MIN_DEFAULT
from ..analysis.taureport import MU_HI
from ..analysis.velocity import gamma_error_text, velocity_collapse
from ..spec import CLASS_NAMES
from .style import CLASS_COLOURS, CLASS_MARKERS, LEGEND_FS, TITLE_FS, curve_colour, log_axes, pm

KINDS = ("massdist", "moments", "subsets", "collapse", "slope", "regions")  # regions: engine/figures/regions.py


#: the most v0 one slope figure draws (their bands overlap beyond)
SLOPE_MAX_V0 = 4


#: The resamples behind each figure's guides and labels (no Vuong comparisons: no legend quotes
#: them); a caller may pass its own (the report caps n_gof: .report.build).
MASSDIST_OPTIONS = AnalysisOptions(n_boot=100, n_gof=200, compare=False)
SUBSETS_OPTIONS = AnalysisOptions(n_boot=100, n_gof=100, compare=False)
SLOPE_OPTIONS = AnalysisOptions(n_boot=100, n_gof=0, compare=False)
#: bootstrap resamples of the local slope's band (:func:`slope`)
SLOPE_BAND_BOOT = 200
#: v_c of a figure (:func:`critical`): no bootstrap
CRITICAL_OPTIONS = AnalysisOptions(n_boot=0)
#: the thickness-collapse fit of the moments figure (:func:`thickness_collapse_fit`): the moments
#: only (no region split, no model comparison, no class reports: the same fit, 2.5x faster)
MOMENTS_FIT_OPTIONS = AnalysisOptions(
    n_boot=50, collapse_boot=0, velocity_collapse=False, n_gof=0, classes=False, compare=False, regions=None
)


def data_max(md, cls: str = "all") -> float:
    """The largest bin centre (m/M_tot) holding a fragment of ``cls``: guides end there."""
    occupied = md.counts[cls] > 0
    return float(md.bin_centres[occupied].max()) if occupied.any() else float("nan")


def _points(points):
    return as_points(points)


def pick_H(points, H=None):
    """The thickness of ``points`` nearest ``H`` (the smallest when None) and its points by v0."""
    Hs = sorted({p.H for p in points})
    H = Hs[0] if H is None else min(Hs, key=lambda h: abs(h - H))
    return H, sorted([p for p in points if p.H == H], key=lambda p: p.v0)


def _subsample(seq, n):
    if len(seq) <= n:
        return list(seq)
    idx = np.unique(np.linspace(0, len(seq) - 1, n).round().astype(int))
    return [seq[i] for i in idx]


def critical(pts) -> CriticalVelocity:
    """:func:`.analysis.critical_velocity` of the points of one thickness (no bootstrap):
    ``v_c`` NaN and the ``reason`` where none is placed, as in the summary."""
    rat = [point_moments(p)["per_realisation"]["ratio_mp"] for p in pts]
    return critical_velocity([p.v0 for p in pts], [r[np.isfinite(r)] for r in rat], CRITICAL_OPTIONS)


def mle_guide(tau: dict, n_fragments: int, pf: float, n: int = 30, x_max: float = np.inf):
    """The MLE power law as a density in m/M_tot over its own window, at the data's level:
    p(mu) = (n_window / N_frag) P(s) / (m_p/M_tot) at mu = s m_p/M_tot, P(s) = s^-tau / Z on
    [s_lo, s_hi] (continuous fits: the truncated density on [lo, hi]).  Drawn up to the
    window's end or ``x_max`` (the largest fragment), whichever comes first."""
    lo, hi, t = tau["mu_lo"], tau["mu_hi"], tau["tau"]
    xs = np.geomspace(lo, max(lo, min(hi, x_max)), n)
    frac = tau["n_tail"] / max(n_fragments, 1)
    if "s_lo" in tau and np.isfinite(pf):
        s = np.arange(tau["s_lo"], tau["s_hi"] + 1, dtype=float)
        Z = np.sum(s**-t)
        return xs, frac * (xs / pf) ** -t / Z / pf
    norm = (1 - t) / (hi ** (1 - t) - lo ** (1 - t)) if abs(t - 1) > 1e-9 else 1 / np.log(hi / lo)
    return xs, frac * norm * xs**-t


def cutoff_guide(cut: dict, n_fragments: int, pf: float, n: int = 30, x_max: float = np.inf):
    """The truncated power law of a cut-off verdict at the data's level over its window (up
    to ``x_max``): p(mu) = (n_window / N_frag) s^-tau exp(-s/s*) / Z / (m_p/M_tot), Z summed
    over [s_lo, s_hi]."""
    s = np.arange(cut["s_lo"], cut["s_hi"] + 1, dtype=float)
    lw = lambda x: -cut["tau"] * np.log(x) - x / cut["s_star"]
    Z = np.sum(np.exp(lw(s)))
    xs = np.geomspace(cut["mu_lo"], max(cut["mu_lo"], min(cut["mu_hi"], x_max)), n)
    return xs, cut["n_tail"] / max(n_fragments, 1) * np.exp(lw(xs / pf)) / Z / pf


def verdict_label(v: dict) -> str:
    """A verdict in a few words for a legend."""
    return {
        "curved": "curved, no single τ",
        "too_few": "too few fragments",
        "cutoff": "power law with cut-off",
        "out_of_range": "exponent out of (1, 4)",
        "power_law": "power law",
    }.get(v["kind"], v["kind"])


def slope(ax, points, H=None, *, options: AnalysisOptions = SLOPE_OPTIONS):
    """The local slope -d ln p / d ln m against m/M_tot (:func:`.analysis.shape.local_slope`:
    the MLE on sliding half-decade windows from s = 2 to 0.1 N, 16-84 % band over
    SLOPE_BAND_BOOT bootstrap resamples of the realisations) at up to SLOPE_MAX_V0 v0 of one
    thickness (the verdicts' tau reports with ``options``), with the verdict's tau over its
    window where the verdict is a power law, and the fitted truncated power law's slope for a
    cut-off.  The legend names every v0 not drawn and why.  Returns ``ax``."""
    H, every = pick_H(_points(points), H)
    pts = _subsample(every, SLOPE_MAX_V0)
    left_out = [p for p in every if all(p is not q for q in pts)]
    no_profile = []
    for j, p in enumerate(pts):
        md = point_massdist(p)
        pf = md.particle_fraction
        col = curve_colour(j, len(pts))
        rep = tau_report(p, md, options)
        v = rep["verdict"]
        prof = (
            local_slope(
                p.fragment_size, p.realisation_offsets, S_MIN_DEFAULT, int(np.floor(MU_HI / pf)), n_boot=SLOPE_BAND_BOOT
            )
            if np.isfinite(pf)
            else []
        )
        if not prof:
            no_profile.append(p)
            continue
        x = np.array([q["s"] for q in prof]) * pf
        ax.fill_between(x, [q["band"][0] for q in prof], [q["band"][1] for q in prof], color=col, alpha=0.25, lw=0)
        ax.plot(x, [q["tau"] for q in prof], "o-", ms=3, color=col, label=f"v0/c = {p.v0:.3g}: {verdict_label(v)}")
        if v["kind"] == "power_law":
            ax.hlines(
                v["tau"],
                v["mu_lo"],
                min(v["mu_hi"], data_max(md)),
                colors=[col],
                linestyles="--",
                label=f"  τ = {pm(v['tau'], v['err'])} (s in [{v['s_lo']}, {v['s_hi']}])",
            )
        elif v["kind"] == "cutoff" and v["tau"] is not None:
            s = np.geomspace(v["s_lo"], v["s_hi"], 40)
            ax.plot(s * pf, v["tau"] + s / v["s_star"], "-.", color=col, label=f"  cut-off: τ = {v['tau']:.2f} + s/s*")
    vs = lambda ps: ", ".join(f"{p.v0:.3g}" for p in ps)
    if no_profile:
        ax.plot([], [], " ", label=f"v0/c = {vs(no_profile)}: too few fragments for a local slope")
    if left_out:
        ax.plot([], [], " ", label=f"v0/c = {vs(left_out)} not drawn (at most {SLOPE_MAX_V0} v0 per figure)")
    log_axes(ax, y=False)
    ax.set_xlabel(r"fragment mass $m/M_\mathrm{tot}$")
    ax.set_ylabel(r"local slope $-\mathrm{d}\ln p / \mathrm{d}\ln m$")
    ax.set_title(
        f"local slope, H = {H:g} <d>: MLE on half-decade windows,\nband 16-84 % bootstrap over realisations",
        fontsize=TITLE_FS,
    )
    ax.legend(fontsize=LEGEND_FS)
    return ax


def ls_guide(ls: dict, n: int = 30, x_max: float = np.inf):
    """The LS line exp(c) mu^-tau over its own window, up to ``x_max`` (its intercept: already
    at the data's level)."""
    xs = np.geomspace(ls["lo"], max(ls["lo"], min(ls["hi"], x_max)), n)
    return xs, np.exp(ls["intercept"]) * xs ** -ls["tau"]


def massdist(ax, points, H=None, *, options: AnalysisOptions = MASSDIST_OPTIONS):
    """p(m) at one thickness (nearest ``H``; up to eight v0) on ``ax``, with the MLE and LS
    power laws of each point's tau report with ``options`` (its ``n_gof``: the p-values of
    the labels, 0 for none).  Returns ``ax``."""
    H, pts = pick_H(_points(points), H)
    pts = _subsample(pts, 8)
    for j, p in enumerate(pts):
        md = point_massdist(p)
        col = curve_colour(j, len(pts))
        ok = md.p["all"] > 0
        rep = tau_report(p, md, options)
        v = rep["verdict"]
        ax.plot(
            md.bin_centres[ok],
            md.p["all"][ok],
            "o",
            ms=3,
            color=col,
            label=f"v0/c = {p.v0:.3g}" + ("" if v["kind"] == "power_law" else f": {verdict_label(v)}"),
        )
        tau, ls = (rep["mle"], rep["ls"]) if v["kind"] == "power_law" else (None, None)
        cut = rep["cutoff"]
        if v["kind"] == "cutoff" and v["tau"] is not None and cut is not None:
            xs, ys = cutoff_guide(cut, md.n_fragments, md.particle_fraction, x_max=data_max(md))
            ax.plot(
                xs, ys, "-.", color=col, lw=1.2, label=f"  cut-off τ = {pm(v['tau'], v['err'])}, s* = {v['s_star']:.3g}"
            )
        if tau is not None and np.isfinite(tau["tau"]):
            xs, ys = mle_guide(tau, md.n_fragments, md.particle_fraction, x_max=data_max(md))
            pv = tau.get("p_gof")
            win = f"s ≥ {tau['s_lo']}" if "s_lo" in tau else f"m ≥ {tau['mu_lo']:.2g}"
            lab = (
                f"  MLE τ = {pm(tau['tau'], tau.get('err'))}"
                + (f", p = {pv:.2f}" if pv is not None and np.isfinite(pv) else "")
                + f" ({win})"
            )
            ax.plot(xs, ys, "--", color=col, lw=1.2, label=lab)
        if ls is not None and np.isfinite(ls["tau"]):
            xs, ys = ls_guide(ls, x_max=data_max(md))
            flag = "" if (rep["agreement"] is None or rep["agreement"]["agree"]) else ", disagrees with MLE"
            ax.plot(
                xs,
                ys,
                ":",
                color=col,
                lw=1.2,
                label=f"  LS τ = {pm(ls['tau'], ls.get('err'))} (s ≥ {ls.get('s_lo', '?')}){flag}",
            )
    log_axes(ax)
    ax.set_xlabel(r"fragment mass $m/M_\mathrm{tot}$")
    ax.set_ylabel(r"$p(m)$ [per unit $m/M_\mathrm{tot}$]")
    ax.set_title(f"mass distribution, H = {H:g} <d>", fontsize=TITLE_FS)
    ax.legend(
        fontsize=LEGEND_FS,
        title_fontsize=LEGEND_FS,
        loc="upper left",
        bbox_to_anchor=(1.02, 1.0),
        title="guides where the verdict is a power law:\ndashed MLE, dotted LS, dash-dot truncated\n"
        "(p: goodness of fit)",
    )
    return ax


def thickness_collapse_fit(points):
    """The thickness-collapse fit of <M2/M1> in m_p units (dict with alpha, beta and their
    errors), or None when the sweep has fewer than two thicknesses or no collapse."""
    points = _points(points)
    if len({p.H for p in points}) < 2:
        return None
    summ = sweep_summary(points, MOMENTS_FIT_OPTIONS)
    col = summ.get("collapse")
    f = col["fit"].get("mp", {}) if col else {}
    return f if "alpha" in f else None


def moments(ax, points, H=None, *, collapse_ax=None, fit=None):
    """<M2/M1> (m_p units) against v0, one curve per thickness, v_c dotted, on ``ax``.

    With ``collapse_ax``, the thickness collapse v0/H^alpha, <M2/M1>/H^beta is drawn there
    (``fit``: :func:`thickness_collapse_fit`, computed when None; nothing is drawn when
    there is no collapse).  ``H`` is accepted for symmetry with the other kinds and
    unused: every thickness is drawn.  Returns ``ax``."""
    points = _points(points)
    Hs = sorted({p.H for p in points})
    if collapse_ax is not None and fit is None:
        fit = thickness_collapse_fit(points)
    two = collapse_ax is not None and fit is not None
    unplaced = []
    for j, h in enumerate(Hs):
        pts = sorted([p for p in points if p.H == h], key=lambda p: p.v0)
        v = np.array([p.v0 for p in pts])
        mom = [point_moments(p) for p in pts]
        y = np.array([m["M2_over_M1_mp"] for m in mom])
        e = np.array([m["M2_over_M1_mp_err"] for m in mom])
        c = curve_colour(j, len(Hs), "plasma")
        ax.errorbar(v, y, yerr=np.nan_to_num(e), fmt="o-", ms=4, capsize=2, color=c, label=f"H = {h:g} <d>")
        cv = critical(pts)
        if cv["interior"]:
            ax.axvline(cv["v_c"], color=c, ls=":", lw=0.8)
        else:
            unplaced.append(f"no v_c at H = {h:g}: {cv['reason']}")
        if two:
            collapse_ax.plot(v / h ** fit["alpha"], y / h ** fit["beta"], "o-", ms=4, color=c, label=f"H = {h:g} <d>")
    ax.set_xlabel(r"impact velocity $v_0/c$")
    ax.set_ylabel(r"$\langle M_2/M_1\rangle$ [particle masses $m_p$]")
    notes = "".join("\n" + textwrap.fill(u, 70) for u in unplaced)
    ax.set_title(f"average moment ratio{' (dotted: v_c)' if len(unplaced) < len(Hs) else ''}{notes}", fontsize=TITLE_FS)
    ax.legend(fontsize=LEGEND_FS)
    if two:
        b = collapse_ax
        b.set_xlabel(rf"$v_0/(c\,H^{{\alpha}})$, $\alpha$ = {fit['alpha']:.3f} ± {fit['alpha_err']:.2g}")
        b.set_ylabel(
            rf"$\langle M_2/M_1\rangle / H^{{\beta}}$ [$m_p$], $\beta$ = {fit['beta']:.3f} ± {fit['beta_err']:.2g}"
        )
        b.set_title("thickness collapse (H in <d>)", fontsize=TITLE_FS)
        b.legend(fontsize=LEGEND_FS)
    return ax


def subset_points(points, H=None):
    """``(H, chosen, v_c)`` of :func:`subsets`: the thickness nearest ``H`` and the points
    drawn (lowest v0, the one nearest v_c when v_c exists, highest v0; no repeats)."""
    H, pts = pick_H(_points(points), H)
    vc = critical(pts)["v_c"]
    chosen = [pts[0]]
    if np.isfinite(vc):
        chosen.append(min(pts, key=lambda p: abs(p.v0 - vc)))
    chosen.append(pts[-1])
    uniq = []
    for p in chosen:
        if all(p is not q for q in uniq):
            uniq.append(p)
    return H, uniq, vc


def subsets(fig, points, H=None, *, options: AnalysisOptions = SUBSETS_OPTIONS):
    """p_X(m) of the classes beside the whole at up to three v0 (:func:`subset_points`), one
    panel each in a row added to ``fig`` (shared y axis), each class with its own MLE guide
    (:func:`class_tau_reports` with ``options``: window by KS over s >= 2, tau +- bootstrap
    error, p-value).
    Returns ``fig``."""
    H, uniq, vc = subset_points(points, H)
    near_vc = min(uniq, key=lambda q: abs(q.v0 - vc)) if np.isfinite(vc) else None
    axes = fig.subplots(1, len(uniq), squeeze=False, sharey=True)
    for ax, p in zip(axes[0], uniq):
        md = point_massdist(p)
        for cls in ("all",) + CLASS_NAMES:
            ok = md.p[cls] > 0
            frac = md.counts[cls].sum() / max(md.n_fragments, 1)
            lab = "all fragments" if cls == "all" else f"{cls} ({100 * frac:.0f} %)"
            ax.plot(
                md.bin_centres[ok], md.p[cls][ok], CLASS_MARKERS[cls], ms=3, lw=1, color=CLASS_COLOURS[cls], label=lab
            )
        reps = class_tau_reports(p, md, options)
        for cls, rep in reps.items():
            t = rep.get("mle")
            if t is None or "mu_lo" not in t or rep["verdict"]["kind"] != "power_law":
                continue
            xs, ys = mle_guide(t, md.n_fragments, md.particle_fraction, x_max=data_max(md, cls))
            pv = t.get("p_gof")
            ax.plot(
                xs,
                ys,
                "-",
                color=CLASS_COLOURS[cls],
                lw=2,
                alpha=0.6,
                label=f"  τ = {pm(t['tau'], t.get('err'))}"
                + (f", p = {pv:.2f}" if pv is not None and np.isfinite(pv) else "")
                + f" (s ≥ {t.get('s_lo', '?')})",
            )
        log_axes(ax)
        ax.set_xlabel(r"$m/M_\mathrm{tot}$")
        tag = " (≈ v_c)" if p is near_vc else ""
        ax.set_title(f"H = {H:g} <d>, v0/c = {p.v0:.3g}{tag}", fontsize=TITLE_FS)
        ax.legend(fontsize=LEGEND_FS)
    axes[0, 0].set_ylabel(r"$p_X(m)$ [per unit $m/M_\mathrm{tot}$], normalised by all fragments")
    return fig


def _gamma_text(g: dict) -> str:
    """What a panel's title says of the collapse exponent: its value, error and how the error
    was found (:func:`.analysis.velocity.gamma_error_text`), or why there is none."""
    if g["gamma"] is None:
        return textwrap.fill(f"γ not determined: {g['note']}", 60)
    return f"γ = {pm(g['gamma'], g['gamma_err'])}\n" + textwrap.fill(f"(error: {gamma_error_text(g)})", 60)


#: the master curve in mathtext
PSI_TEX = r"$\Psi = A\,x^{-\tau}\,\exp[-(x/x^*)^{\kappa}]$"


def _master_text(m: dict | None) -> str:
    if m is None:
        return f"{PSI_TEX} does not fit these points"
    return "" if m["constrained"] else r"the points do not constrain the cut-off of $\Psi$"


def _not_drawn(fig, axes, H: float, reason: str):
    """Every panel of a collapse that is not drawn says why."""
    for ax, cls in zip(axes.ravel(), ("all",) + CLASS_NAMES):
        ax.text(
            0.5,
            0.5,
            textwrap.fill(reason, 45),
            transform=ax.transAxes,
            ha="center",
            va="center",
            fontsize=TITLE_FS,
        )
        ax.set_title(cls, fontsize=TITLE_FS)
        ax.set_axis_off()
    fig.suptitle(f"velocity collapse, H = {H:g} <d>: not drawn", fontsize=10)
    return fig


def collapse(fig, points, H=None, *, result: dict | None = None, options: AnalysisOptions = AnalysisOptions()):
    """The velocity collapse p_X(m) (v0/c)^-gamma against (m/M_tot) (v0/c)^gamma over v0 > v_c,
    one of 2 x 2 panels added to ``fig`` per class (all, bulk, surface, spanning), with the
    master curve Psi where it is constrained: the numbers of
    :func:`.analysis.velocity.velocity_collapse` (``result``: the summary's entry of this H,
    computed with ``options``' collapse_boot and seed when None), so that the figure quotes what
    ``fraglab analyze`` does.  Where there is no collapse its panels say why; a class whose
    gamma is not determined is drawn unscaled.  Returns ``fig``."""
    H, pts = pick_H(_points(points), H)
    mds = [point_massdist(p) for p in pts]
    if result is None:
        cv = critical(pts)
        result = velocity_collapse(H, pts, cv["v_c"], mds=mds, v_c_reason=cv["reason"], options=options)
    axes = fig.subplots(2, 2, squeeze=False)
    if result["reason"]:
        return _not_drawn(fig, axes, H, result["reason"])
    use = [j for j, p in enumerate(pts) if any(abs(p.v0 - v) < 1e-12 for v in result["v0"])]
    for ax, cls in zip(axes.ravel(), ("all",) + CLASS_NAMES):
        g = result["classes"][cls]
        gamma = g["gamma"] if g["gamma"] is not None else 0.0
        X = []
        for k, j in enumerate(use):
            x, p_, v = mds[j].bin_centres, mds[j].p[cls], pts[j].v0
            ok = p_ > 0
            X.append(x[ok] * v**gamma)
            ax.plot(X[-1], p_[ok] * v ** (-gamma), "o", ms=3, color=curve_colour(k, len(use)), label=f"v0/c = {v:.3g}")
        if not any(len(x) for x in X):  # no fragment of this class: an empty log axis cannot be drawn
            ax.text(0.5, 0.5, f"no {cls} fragments", transform=ax.transAxes, ha="center", va="center")
            ax.set_title(f"{cls}: no fragments", fontsize=TITLE_FS)
            continue
        m = g.get("master")
        if m is not None and m["constrained"]:
            xg = np.geomspace(np.concatenate(X).min(), np.concatenate(X).max(), 200)
            ax.plot(
                xg,
                np.exp(psi_model(np.log(xg), np.log(m["A"]), m["tau"], np.log(m["x_star"]), m["kappa"])),
                "r-",
                lw=1.2,
                label=f"Ψ: τ = {pm(m['tau'], m['tau_err'])}, κ = {pm(m['kappa'], m['kappa_err'])}",
            )
        log_axes(ax)
        ax.set_xlabel(r"$(m/M_\mathrm{tot})\,(v_0/c)^{\gamma}$")
        ax.set_ylabel(r"$p_X(m)\,(v_0/c)^{-\gamma}$")
        extra = _master_text(m) if g["gamma"] is not None else ""
        ax.set_title(f"{cls}: {_gamma_text(g)}" + (f"\n{extra}" if extra else ""), fontsize=TITLE_FS)
        ax.legend(fontsize=LEGEND_FS)
    fig.suptitle(
        f"velocity collapse of partial distributions, H = {H:g} <d>, v0 > v_c = {result['v_c']:.3g} c", fontsize=10
    )
    return fig


__all__ = [
    "massdist",
    "moments",
    "subsets",
    "collapse",
    "slope",
    "thickness_collapse_fit",
    "subset_points",
    "pick_H",
    "mle_guide",
    "ls_guide",
    "cutoff_guide",
    "verdict_label",
    "critical",
    "data_max",
    "KINDS",
    "PSI_TEX",
    "MASSDIST_OPTIONS",
    "SUBSETS_OPTIONS",
    "SLOPE_OPTIONS",
]
