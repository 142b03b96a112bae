"""The report's figures (PNG), drawn with the figure helpers of :mod:`fraglab.engine.figures.plots`
where one exists, onto :class:`matplotlib.figure.Figure` objects created here (no pyplot, no
backend chosen: saving a Figure uses the Agg canvas).

Each function draws one figure, saves it under ``out_dir`` and returns its file name;
:func:`draw_all` draws every figure of items 1-6 and returns, per item, the list of
``(file name, caption)``.
"""

from __future__ import annotations

import logging
import math
import os

import numpy as np
from matplotlib.figure import Figure

from ..analysis.massdist import point_massdist
from ..analysis.options import AnalysisOptions
from ..figures import plots, style
from ..spec import CLASS_NAMES
from .items import quotes_tau, singles_fraction
from .text import hname

log = logging.getLogger(__name__)

DPI = 110


def _save(fig: Figure, out_dir: str, name: str) -> str:
    fig.savefig(os.path.join(out_dir, name), dpi=DPI, bbox_inches="tight")
    log.debug("wrote %s", os.path.join(out_dir, name))
    return name


def _of_H(points, H):
    return sorted((p for p in points if p.H == H), key=lambda p: p.v0)


def fig_critical(points, item1: dict, out_dir: str) -> str:
    """Item 1: <M2/M1> against v0 per H with v_c dotted (plots.moments), and v_c(H) with its
    errors (the grid cell's part where the statistical one is not determined, said in the
    legend) and the fitted power law, beside v_split(H) (m_max/M_tot = 1/2); the legend
    below the panel."""
    fig = Figure(figsize=(12.0, 4.6))
    ax, bx = fig.subplots(1, 2)
    plots.moments(ax, points)
    vc = [t for t in item1["v_c"] if t["v_c"] is not None]
    split = [t for t in item1["v_c"] if t["v_split"] is not None]  # JSON-able: None where not determined
    if split:
        bx.errorbar(
            [t["H"] for t in split],
            [t["v_split"] for t in split],
            yerr=[t["v_split_err"] or 0.0 for t in split],
            fmt="s",
            mfc="none",
            capsize=3,
            color="tab:blue",
            label="v_split(H): <m_max/M_tot> = 1/2",
        )
    if vc:
        H = np.array([t["H"] for t in vc])
        grid_only = [f"{t['H']:g}" for t in vc if t["v_c_err"] is None]
        bx.errorbar(
            H,
            [t["v_c"] for t in vc],
            yerr=[t["v_c_err"] if t["v_c_err"] is not None else t["v_c_err_grid"] for t in vc],
            fmt="o",
            capsize=3,
            color="black",
            label="v_c(H)"
            + (f"; at H = {', '.join(grid_only)} the bar is the grid cell's part only" if grid_only else ""),
        )
        fit = item1["fit"]
        if fit and fit.get("exponent") is not None and fit.get("prefactor") is not None:
            hg = np.geomspace(H.min(), H.max(), 50)
            bx.plot(
                hg,
                fit["prefactor"] * hg ** fit["exponent"],
                "r--",
                label=f"v_c ∝ H^α, α = {style.pm(fit['exponent'], fit.get('err'))}",
            )
    else:
        bx.text(0.5, 0.5, "no thickness with an interior maximum", transform=bx.transAxes, ha="center")
    if vc or split:
        style.log_axes(bx)
        # below the panel: a legend inside would hide the few points a campaign has
        bx.legend(fontsize=style.LEGEND_FS, loc="upper center", bbox_to_anchor=(0.5, -0.15), frameon=False)
    bx.set_xlabel("plate thickness H [<d>]")
    bx.set_ylabel(r"transition velocity $/c$")
    bx.set_title("v_c(H): maximum of <M2/M1>; v_split(H)", fontsize=style.TITLE_FS)
    return _save(fig, out_dir, "critical_velocity.png")


def fig_thickness_collapse(points, item2: dict, out_dir: str) -> str | None:
    """Item 2: the raw curves and the thickness collapse with the fitted alpha, beta (m_p)."""
    fit = (item2.get("fit") or {}).get("mp") or {}
    if fit.get("alpha") is None or fit.get("beta") is None:
        return None
    fit = {**fit, "alpha_err": fit.get("alpha_err") or float("nan"), "beta_err": fit.get("beta_err") or float("nan")}
    fig = Figure(figsize=(12.0, 4.6))
    ax, bx = fig.subplots(1, 2)
    plots.moments(ax, points, collapse_ax=bx, fit=fit)
    return _save(fig, out_dir, "thickness_collapse.png")


def fig_massdist(points, H: float, v0s: list, out_dir: str, name: str, options: AnalysisOptions, title: str) -> str:
    """p(m) of the points of thickness H at the velocities ``v0s`` (plots.massdist with ``options``)."""
    pts = [p for p in _of_H(points, H) if any(abs(p.v0 - v) < 1e-12 for v in v0s)]
    fig = Figure(figsize=(6.4, 5.0))
    ax = fig.subplots()
    plots.massdist(ax, pts, options=options)
    ax.set_title(f"{title}, H = {H:g} <d>", fontsize=style.TITLE_FS)
    return _save(fig, out_dir, name)


def fig_tau_v0(item3: dict, out_dir: str) -> str | None:
    """Item 3: tau against v0 per H, only where the verdict quotes one (filled: power law,
    open: power law with cut-off); None, no figure, where no verdict quotes a tau (the
    section says so, :func:`.tables.md_tau`)."""
    quoted = [r for r in item3["tau_v0"] if quotes_tau(r["verdict"])]
    if not quoted:
        return None
    fig = Figure(figsize=(6.4, 4.6))
    ax = fig.subplots()
    Hs = sorted({r["H"] for r in item3["tau_v0"]})
    for j, H in enumerate(Hs):
        c = style.curve_colour(j, len(Hs), "plasma")
        for kind, mfc in (("power_law", c), ("cutoff", "none")):
            rs = [r for r in quoted if r["H"] == H and r["verdict"]["kind"] == kind]
            if rs:
                ax.errorbar(
                    [r["v0"] for r in rs],
                    [r["verdict"]["tau"] for r in rs],
                    yerr=[r["verdict"].get("err") or 0.0 for r in rs],
                    fmt="o-",
                    mfc=mfc,
                    color=c,
                    capsize=2,
                    label=f"H = {H:g}" + (" (cut-off)" if kind == "cutoff" else ""),
                )
    ax.legend(fontsize=style.LEGEND_FS)
    ax.set_xlabel(r"impact velocity $v_0/c$")
    ax.set_ylabel(r"$\tau$ (discrete MLE, bootstrap error)")
    ax.set_title("τ(v0) where the verdict quotes one", fontsize=style.TITLE_FS)
    return _save(fig, out_dir, "tau_v0.png")


def fig_mean_rescaled(points, item3: dict, out_dir: str) -> str:
    """Item 3: <m> p(m) against m/<m> for the thinnest and thickest plates (the v0 of the
    rescaling measure), with the rms scatter of ln p before and after."""
    Hs = sorted({item3["thin"], item3["thick"]})
    fig = Figure(figsize=(5.2 * len(Hs), 4.4))
    axes = fig.subplots(1, len(Hs), squeeze=False)[0]
    for ax, H in zip(axes, Hs):
        res = next(r for r in item3["mean_rescaling"] if r["H"] == H)
        pts = [p for p in _of_H(points, H) if p.v0 in res["v0"]]
        for j, (p, m) in enumerate(zip(pts, res["mean_mass"])):
            md = point_massdist(p, per_realisation=False)
            ok = md.counts["all"] > 0
            ax.plot(
                md.bin_centres[ok] / m["mean_mass"],
                md.p["all"][ok] * m["mean_mass"],
                "o-",
                ms=3,
                lw=0.8,
                color=style.curve_colour(j, len(pts)),
                label=f"v0/c = {p.v0:.3g}",
            )
        style.log_axes(ax)
        ax.set_xlabel(r"$m/\langle m\rangle$")
        ax.set_ylabel(r"$\langle m\rangle\,p(m)$")
        ax.set_title(
            f"H = {H:g} <d>, {res['v0_set']}: rms of ln p {style.pm(res['rms_raw'], digits=2)} raw, "
            f"{style.pm(res['rms_rescaled'], digits=2)} rescaled",
            fontsize=style.TITLE_FS,
        )
        ax.legend(fontsize=style.LEGEND_FS)
    return _save(fig, out_dir, "mean_mass_rescaling.png")


def fig_shares(item4: dict, out_dir: str) -> str:
    """Item 4: each class's share of the fragments and of the mass against v0, per H."""
    fig = Figure(figsize=(12.0, 4.6))
    axes = fig.subplots(1, 2, sharey=True)
    Hs = sorted({r["H"] for r in item4["shares"]})
    styles = ["-", "--", ":", "-.", (0, (5, 1)), (0, (1, 3)), (0, (3, 1, 1, 1))]
    for ax, key, what in zip(axes, ("number", "mass"), ("fragments", "mass")):
        for j, H in enumerate(Hs):
            rs = [r for r in item4["shares"] if r["H"] == H]
            for cls in CLASS_NAMES:
                ax.plot(
                    [r["v0"] for r in rs],
                    [r[key][cls] for r in rs],
                    marker=style.CLASS_MARKERS[cls][0],
                    ms=3,
                    ls=styles[j % len(styles)],
                    color=style.CLASS_COLOURS[cls],
                    label=f"{cls}, H = {H:g}" if len(Hs) > 1 else cls,
                )
        ax.set_xlabel(r"impact velocity $v_0/c$")
        ax.set_title(f"share of the {what}", fontsize=style.TITLE_FS)
        ax.legend(fontsize=style.LEGEND_FS, ncol=max(1, len(Hs) // 3))
    axes[0].set_ylabel("fraction")
    return _save(fig, out_dir, "subset_shares.png")


def fig_subsets(points, H: float, out_dir: str, options: AnalysisOptions) -> str:
    """Item 4: p_X(m) of the classes at the lowest v0, at v_c and at the highest v0 (plots.subsets)."""
    n = len(plots.subset_points(points, H)[1])
    fig = Figure(figsize=(4.4 * n, 4.2))
    plots.subsets(fig, points, H, options=options)
    fig.tight_layout()
    return _save(fig, out_dir, f"subsets_{hname(H)}.png")


def fig_velocity_collapse(points, H: float, result: dict, out_dir: str) -> str:
    """Item 5: the velocity collapse per class with the master curve (plots.collapse), of the
    summary's numbers ``result`` (its velocity_collapse entry of H)."""
    fig = Figure(figsize=(9.5, 7.5))
    plots.collapse(fig, points, H, result=result)
    fig.tight_layout()
    return _save(fig, out_dir, f"velocity_collapse_{hname(H)}.png")


def fig_below(points, summary: dict, out_dir: str) -> str:
    """Item 6: the largest fragment m_max/M_tot and the fraction of single spheres against
    v0/v_c per H: how the residue gives way to small fragments approaching v_c."""
    fig = Figure(figsize=(12.0, 4.4))
    ax, bx = fig.subplots(1, 2, sharex=True)
    vcs = {t["H"]: t["v_c"] for t in summary["thickness"] if t["v_c"] is not None}
    rows = {(r["H"], r["v0"]): r for r in summary["points"]}
    for j, H in enumerate(sorted(vcs)):
        pts = _of_H(points, H)
        x = [p.v0 / vcs[H] for p in pts]
        c = style.curve_colour(j, len(vcs), "plasma")
        lf = [rows[(p.H, p.v0)]["largest_fraction"] for p in pts]
        le = [rows[(p.H, p.v0)]["largest_fraction_err"] or 0.0 for p in pts]
        ax.errorbar(
            x,
            [v if v is not None else math.nan for v in lf],
            yerr=le,
            fmt="o-",
            ms=3,
            capsize=2,
            color=c,
            label=f"H = {H:g}",
        )
        bx.plot(x, [singles_fraction(p) for p in pts], "o-", ms=3, color=c, label=f"H = {H:g}")
    for a, lab in ((ax, r"largest fragment $m_\max/M_\mathrm{tot}$"), (bx, "fraction of single spheres (s = 1)")):
        a.axvline(1.0, color="grey", ls=":", lw=0.8)
        a.set_xlabel(r"$v_0/v_c$")
        a.set_ylabel(lab)
        if vcs:
            a.legend(fontsize=style.LEGEND_FS)
    ax.set_title("the residue against the small fragments (dotted: v_c)", fontsize=style.TITLE_FS)
    return _save(fig, out_dir, "below_v_c.png")


def fig_regions(points, H: float, out_dir: str, options: AnalysisOptions) -> str:
    """Item 9: p(m) per region of the plate at three v0 and the regions' shares (regionplots.regions)."""
    from ..figures.regions import regions

    n = len(plots.subset_points(points, H)[1]) + 1
    fig = Figure(figsize=(4.6 * n, 4.4))
    regions(fig, points, H, options=options)
    fig.tight_layout()
    return _save(fig, out_dir, f"regions_{hname(H)}.png")


def draw_all(points, summary: dict, items: dict, out_dir: str, options: AnalysisOptions) -> dict[str, list]:
    """Every figure of items 1-6 and 9: ``{item: [(file name, caption), ...]}``; the tau
    reports behind the p(m), class and region figures with ``options``."""
    figs: dict[str, list] = {k: [] for k in "1234569"}
    figs["1"].append((fig_critical(points, items["1"], out_dir), "<M2/M1> against v0 per H (dotted: v_c) and v_c(H)"))
    name = fig_thickness_collapse(points, items["2"], out_dir)
    if name:
        figs["2"].append((name, "the thickness collapse <M2/M1>/H^beta against v0/H^alpha"))
    it3 = items["3"]
    for H in sorted({it3["thin"], it3["thick"]}):
        a = next(x for x in it3["at"] if x["H"] == H)
        v0s = [v for v in (a["v0_at_v_c"], a["v0_at_half_c"]) if v is not None]
        figs["3"].append(
            (
                fig_massdist(
                    points, H, v0s, out_dir, f"massdist_{hname(H)}.png", options, f"p(m) at v_c and {it3['v_half']:g} c"
                ),
                f"p(m) at v_c and 0.5 c, H = {H:g}",
            )
        )
    name = fig_tau_v0(it3, out_dir)
    if name:
        figs["3"].append((name, "τ(v0) per H where the verdict quotes one"))
    figs["3"].append((fig_mean_rescaled(points, it3, out_dir), "p(m) rescaled by the mean fragment mass"))
    figs["4"].append((fig_shares(items["4"], out_dir), "share of the fragments and of the mass per class"))
    for H in sorted({p.H for p in points}):
        figs["4"].append((fig_subsets(points, H, out_dir, options), f"p_X(m) per class, H = {H:g}"))
        vel = next(e for e in summary["velocity_collapse"] if e["H"] == H)
        figs["5"].append((fig_velocity_collapse(points, H, vel, out_dir), f"velocity collapse, H = {H:g}"))
    figs["6"].append((fig_below(points, summary, out_dir), "m_max/M_tot and single spheres against v0/v_c"))
    how = items["9"]["how"]
    if how is not None:
        for H in sorted({p.H for p in points}):
            figs["9"].append(
                (
                    fig_regions(points, H, out_dir, options),
                    f"p(m) per region of the plate and the regions' shares, H = {H:g} "
                    f"({how['variable']} of the fragments' {how['source']})",
                )
            )
    for H in sorted({it3["thin"], it3["thick"]}):
        below = [r["v0"] for r in items["6"]["rows"] if r["H"] == H]
        if below:
            figs["6"].append(
                (
                    fig_massdist(
                        points, H, below, out_dir, f"below_v_c_massdist_{hname(H)}.png", options, "p(m) below v_c"
                    ),
                    f"p(m) below v_c, H = {H:g}",
                )
            )
    return figs
