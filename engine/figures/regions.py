"""The figure of p(m) by region of the plate (``fraglab plot --kind regions``, the report's
item 9), drawn onto a Figure that the caller owns, in the style of :mod:`.plots`.

Panels: p(m) per region at up to three v0 of one thickness (:func:`.plots.subset_points`:
lowest, nearest v_c, highest), each region normalised by all fragments of the point so that
the regions add up to p(m), with the MLE guide where the region's verdict is a power law;
and the share of each region, of the fragments and of the mass, against v0.  The regions
are those of :func:`.analysis.regions.region_split` (docs/analysis.md, "Regions of the plate").
"""

from __future__ import annotations

import numpy as np

from ..analysis import AnalysisOptions, point_massdist
from ..analysis.regions import region_counts, region_split
from . import plots, style

#: the resamples of the regions figure (the destroyed zone's r_d, each region's tau report)
REGIONS_OPTIONS = AnalysisOptions(n_boot=100, n_gof=100, compare=False)

#: region 0 (the destroyed zone under "auto"), 1, 2, ... (Okabe-Ito, as the classes)
REGION_COLOURS = ("#D55E00", "#0072B2", "#009E73", "#CC79A7", "#E69F00", "#56B4E9")
REGION_MARKERS = ("o", "s", "^", "D", "v", "P")


def _colour(j: int) -> str:
    return REGION_COLOURS[j % len(REGION_COLOURS)]


def region_massdist(ax, p, split: dict, H: float, tag: str = "") -> None:
    """p(m) of each region of one point (``split``: its :func:`region_split`) onto ``ax``."""
    md = point_massdist(p)
    ok = md.p["all"] > 0
    ax.plot(md.bin_centres[ok], md.p["all"][ok], "-", color="black", lw=1, label="all fragments")
    width = np.diff(md.bin_edges)
    counts = region_counts(p, md, split["boundaries"], split["variable"])
    for j, (reg, n) in enumerate(zip(split["regions"], counts)):
        dens = n / (max(md.n_fragments, 1) * width)
        sel = dens > 0
        ax.plot(
            md.bin_centres[sel],
            dens[sel],
            REGION_MARKERS[j % 6] + "--",
            ms=3,
            lw=1,
            color=_colour(j),
            label=f"{reg['name']} ({100 * reg['fragment_share']:.0f} %): {plots.verdict_label(reg['verdict'])}",
        )
        t, v = reg["tau"].get("mle"), reg["verdict"]
        if t is not None and "mu_lo" in t and v["kind"] == "power_law":
            xs, ys = plots.mle_guide(t, md.n_fragments, md.particle_fraction, x_max=md.bin_centres[sel].max())
            ax.plot(
                xs,
                ys,
                "-",
                color=_colour(j),
                lw=2,
                alpha=0.6,
                label=f"  τ = {style.pm(v['tau'], v.get('err'))} (s in [{v['s_lo']}, {v['s_hi']}])",
            )
    style.log_axes(ax)
    ax.set_xlabel(r"$m/M_\mathrm{tot}$")
    dz = split.get("destroyed_zone")
    rd = f", r_d = {style.pm(dz['r_d'], dz.get('err'))} <d>" if dz and dz.get("r_d") else ""
    ax.set_title(f"H = {H:g} <d>, v0/c = {p.v0:.3g}{tag}{rd}", fontsize=style.TITLE_FS)
    ax.legend(fontsize=style.LEGEND_FS)


AUTO_NAMES = ("destroyed zone", "outside it")


def region_shares_of(split: dict, key: str) -> list[float]:
    """The ``key`` share of each region of ``split``; for the automatic regions always two,
    the destroyed zone and the rest: (0, all) where r_d = 0, NaN where r_d is not determined
    (then there is no destroyed zone to give a share to)."""
    regs = split["regions"]
    dz = split.get("destroyed_zone")
    if dz is None:
        return [r[key] for r in regs]
    if dz.get("r_d") is None:
        return [float("nan")] * 2
    return [r[key] for r in regs] if len(regs) == 2 else [0.0, regs[0][key]]


def region_shares(ax, rows: list) -> None:
    """The share of each region against v0 from ``rows`` = [(v0, split), ...]; a v0 whose
    destroyed zone is not determined has no share (the legend names it)."""
    first = rows[0][1]
    auto = first.get("destroyed_zone") is not None
    names = AUTO_NAMES if auto else [r["name"] for r in first["regions"]]  # given: one region per boundary
    keys = (("fragment_share", "-", "fragments"), ("mass_share_without_largest", ":", "mass without the largest"))
    shares = {key: [region_shares_of(s, key) for _, s in rows] for key, _, _ in keys}
    for j, name in enumerate(names):
        for key, ls, lab in keys:
            ax.plot(
                [v0 for v0, _ in rows],
                [float("nan") if sh[j] is None else sh[j] for sh in shares[key]],
                ls=ls,
                marker=REGION_MARKERS[j % 6],
                ms=3,
                color=_colour(j),
                label=f"{name}: {lab}",
            )
    missing = [v0 for v0, s in rows if auto and s["destroyed_zone"].get("r_d") is None]
    if missing:
        ax.plot([], [], " ", label="r_d not determined (no share) at v0/c = " + ", ".join(f"{v:.3g}" for v in missing))
    ax.set_xlabel(r"impact velocity $v_0/c$")
    ax.set_ylabel("share")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=style.LEGEND_FS)


def regions(fig, points, H=None, *, options: AnalysisOptions = REGIONS_OPTIONS):
    """p(m) per region at up to three v0 and the regions' shares against v0, one row of panels
    added to ``fig`` (:func:`.analysis.regions.region_split` with ``options``: the regions, the
    resamples).  Returns ``fig``."""
    H, uniq, vc = plots.subset_points(points, H)
    _, pts = plots.pick_H(plots._points(points), H)
    near_vc = min(uniq, key=lambda q: abs(q.v0 - vc)) if np.isfinite(vc) else None
    splits = {id(p): region_split(p, options) for p in pts}
    axes = fig.subplots(1, len(uniq) + 1, squeeze=False)[0]
    for ax, p in zip(axes, uniq):
        region_massdist(ax, p, splits[id(p)], H, " (≈ v_c)" if p is near_vc else "")
    axes[0].set_ylabel(r"$p(m)$ per region [per unit $m/M_\mathrm{tot}$], normalised by all fragments")
    region_shares(axes[-1], [(p.v0, splits[id(p)]) for p in pts])
    first = splits[id(pts[0])]
    axes[-1].set_title(
        f"share per region ({first['variable']} of the {first['source'].split(' (')[0]})", fontsize=style.TITLE_FS
    )
    return fig
