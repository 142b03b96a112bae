"""``fraglab analyze`` (table or JSON of a sweep file) and ``fraglab plot`` (figures)."""

from __future__ import annotations

import argparse
import json
import sys

from .text import usage_error

PLOT_KINDS = ("massdist", "moments", "subsets", "collapse", "slope", "regions")
REGION_VARIABLES = ("r_plane", "r_3d", "depth")  # as fraglab.engine.analysis.regions.VARIABLES
N_GOF_DEFAULT, N_GOF_MAX = 1000, 20000  # as fraglab.engine.analysis.gof (not imported: keeps --help fast)
CLASS_N_GOF = 200  # as fraglab.engine.analysis.options


def _fmt(x, err=None, digits=3):
    """``x ± err``; "-" for a missing or non-finite x, no ± where the error is unknown."""
    from fraglab.engine.textfmt import pm

    return pm(x, err, digits, missing="-")


def _quoted(v) -> bool:
    """Whether a verdict quotes a tau (only then does the text print exponents)."""
    return bool(v) and v.get("tau") is not None


def _report_lines(head: str, mle, ls, sg, ag, v, indent: str = "      ") -> list[str]:
    """The lines of one tau report (whole point or one class): the verdict first, then the
    fits behind it; exponents are printed only where the verdict quotes a tau (--json has
    every number)."""
    lines = [f"{head} {v['text'] if v else 'no verdict'}"]
    for f in (v or {}).get("flags") or []:
        lines.append(f"{indent}! {f}")
    q = _quoted(v) and (v or {}).get("kind") == "power_law"
    if not mle:
        return lines
    win = (
        f"s in [{mle['s_lo']}, {mle['s_hi']}] ({mle.get('s_lo_method', '')}; upper end "
        f"{mle.get('s_hi_method', '0.1 N')})"
        if "s_lo" in mle
        else f"m/M_tot in [{mle['lo']:.3g}, {mle['hi']:.3g}]"
    )
    g = mle.get("gof")
    gof = (
        f"goodness of fit p = {g['p']:.3g} ± {g['p_err']:.1g} ({g['n_gof']} sets)"
        if g and g.get("p") is not None
        else "goodness of fit not computed"
    )
    est = f"tau = {_fmt(mle['tau'], mle.get('err'))}" if q else "exponent not quoted (see the verdict)"
    lines.append(f"{indent}MLE {est}, {mle['n_tail']} fragments, {win}; {gof}")
    c = mle.get("compare")
    if c:
        parts = []
        for alt, label in (
            ("lognormal", "log-normal"),
            ("stretched_exponential", "stretched exp."),
            ("exponential", "exponential"),
            ("truncated_power_law", "cut-off"),
        ):
            if alt in c:
                parts.append(
                    f"{label} "
                    + (
                        "indistinguishable"
                        if c[alt].get("verdict") == "indistinguishable"
                        else f"R = {c[alt]['R']:.3g} (p = {c[alt]['p']:.2g})"
                    )
                )
        lines.append(f"{indent}likelihood ratio power law vs " + ", ".join(parts) + "  [R > 0 favours the power law]")
    if sg:
        sizes = "; ".join(
            f"s = {b['s']}: {b['n_obs']} vs {b['n_exp']:.0f} ± {b['n_exp_err']:.0f} expected "
            f"({b['excess']:.2g} x, z = {b['z']:.1f}) -> {b['label']}"
            for b in sg["by_size"]
        )
        lines.append(
            f"{indent}small fragments against the power law of s in [{sg['fit_window'][0]}, "
            f"{sg['fit_window'][1]}]: {sizes}"
        )
    if ls:
        est = f"LS tau = {_fmt(ls['tau'], ls.get('err'))}" if q else "LS slope not quoted"
        lines.append(
            f"{indent}{est} over m/M_tot in [{ls['lo']:.3g}, {ls['hi']:.3g}]"
            f" ({ls['n_bins']} bins, {ls['n_tail']} fragments, chi2/dof {ls['chi2_red']:.2g})"
        )
    if ag and not ag["agree"]:
        lines.append(f"{indent}! MLE and LS disagree ({ag['z']:.1f} combined errors): " + "; ".join(ag["reasons"]))
    for f in mle.get("flags") or []:
        lines.append(f"{indent}! MLE: {f}")
    return lines


def format_tau_diagnostics(summary: dict) -> list[str]:
    """Per point: the verdict, the MLE window and how it was chosen, goodness of fit,
    likelihood ratios, the single-sphere check, and the MLE/LS agreement flag with its likely
    reasons; then the same for each fragment class (bulk, surface, spanning) when the
    summary has them."""
    w = summary.get("windows", {})
    lines = [f"tau diagnostics (MLE: {w.get('mle', '?')}; LS: {w.get('ls', '?')}):"]
    for p in summary["points"]:
        head = f"  H = {p['H']:g}, v0 = {p['v0']:.4g}:"
        lines.extend(
            _report_lines(
                head,
                p.get("tau_mle"),
                p.get("tau_ls"),
                p.get("tau_singles"),
                p.get("tau_agreement"),
                p.get("tau_verdict"),
            )
        )
        subsets = [(cls, r.get("n_fragments", 0), r) for cls, r in (p.get("tau_classes") or {}).items()]
        subsets += [(g["name"], g["n_fragments"], g["tau"]) for g in (p.get("regions") or {}).get("regions", [])]
        for name, n, r in subsets:
            lines.extend(
                _report_lines(
                    f"    {name} ({n} fragments):",
                    r.get("mle"),
                    r.get("ls"),
                    r.get("singles"),
                    r.get("agreement"),
                    r.get("verdict"),
                    indent="        ",
                )
            )
    return lines


def _pct(x) -> str:
    return f"{100 * x:.0f} %" if x is not None else "-"


def format_regions(summary: dict) -> list[str]:
    """Per point the region split: the boundaries and how they were chosen, then per region
    its share of the fragments and of the mass, its single spheres and its verdict."""
    pts = [p for p in summary["points"] if p.get("regions")]
    if not pts:
        return []
    first = pts[0]["regions"]
    lines = [
        f"regions of the plate ({first['variable']} [<d>] of the fragments' {first['source']} from the impact "
        f"site, {first['site_source']}; rule: {first['rule']}):"
    ]
    for p in pts:
        rg = p["regions"]
        dz = rg.get("destroyed_zone")
        head = f"  H = {p['H']:g}, v0 = {p['v0']:.4g}:"
        if dz is not None:
            head += (
                f" destroyed zone r_d = {_fmt(dz['r_d'], dz['err'])}"
                if dz["r_d"]
                else " no destroyed zone (single spheres below the threshold from the first ring)"
                if dz["r_d"] is not None
                else " destroyed zone not determined (the single-sphere fraction never falls below "
                f"{dz['threshold']:g})"
            )
        lines.append(head)
        for reg in rg["regions"]:
            lines.append(
                f"    {reg['name']:<24} {_pct(reg['fragment_share']):>5} of the fragments, "
                f"{_pct(reg['mass_share']):>5} of the mass ({_pct(reg['mass_share_without_largest'])} without "
                f"the largest), {_pct(reg['single_fraction'])} single spheres: {verdict_cell(reg['verdict'])}"
            )
    return lines


def verdict_cell(v) -> str:
    """The verdict in a few words for the table: "power law 2.01 ± 0.03 [3, 250]", ..."""
    if not v:
        return "-"
    kind = v["kind"]
    win = f" [{v['s_lo']}, {v['s_hi']}]" if "s_lo" in v else ""
    if kind == "power_law":
        return f"power law {_fmt(v['tau'], v['err'])}{win}"
    if kind == "cutoff" and _quoted(v):
        return f"cut-off: τ {_fmt(v['tau'], v['err'])}, s* {_fmt(v['s_star'])}{win}"
    return {
        "curved": "curved: no single τ",
        "too_few": "too few fragments",
        "cutoff": "cut-off",
        "out_of_range": "exponent out of (1, 4)",
    }.get(kind, kind) + win


def format_table(summary: dict, attrs: dict) -> str:
    """The text of ``fraglab analyze``: the points, the regions, tau, v_c and v_split per
    thickness, the thickness and velocity collapses."""
    lines = []
    n_real = sum(p["realisations"] for p in summary["points"])
    lines.append(
        f"{summary['n_points']} points, {n_real} realisations "
        f"(fraglab {attrs.get('fraglab_version', '?')}, {attrs.get('model_version', '?')})"
    )
    head = (
        f"{'H':>5} {'v0/c':>7} {'real':>5} {'<n_frag>':>9} {'<M2/M1> [m_p]':>17} {'<M2/M1> [M_tot]':>19} "
        f"{'m_max/M_tot':>12}  {'verdict on p(s) [s window]':<44}"
    )
    lines.append(head)
    lines.append("-" * len(head))
    for p in summary["points"]:
        lines.append(
            f"{p['H']:>5g} {p['v0']:>7.4g} {p['realisations']:>5d} {_fmt(p['n_fragments']):>9} "
            f"{_fmt(p['M2_over_M1_mp'], p['M2_over_M1_mp_err']):>17} "
            f"{_fmt(p['M2_over_M1_Mtot'], p['M2_over_M1_Mtot_err']):>19} "
            f"{_fmt(p['largest_fraction']):>12}  {verdict_cell(p.get('tau_verdict')):<44}"
        )
    lines.append("")
    reg = format_regions(summary)
    if reg:
        lines.extend(reg + [""])
    lines.extend(format_tau_diagnostics(summary))
    lines.append("")
    lines.extend(_critical_lines(summary))
    lines.extend(_collapse_lines(summary))
    return "\n".join(lines)


def _critical_lines(summary: dict) -> list[str]:
    """v_c, its peak and v_split per thickness, with the tau verdicts near v_c and at the top v0."""
    lines = []
    lines.append(
        "critical velocity (maximum of <M2/M1>; error: bootstrap over realisations and the grid's "
        "resolution in quadrature):"
    )
    for t in summary["thickness"]:
        if t.get("interior"):
            note = (
                f"  ({t['v_c_method']} in [{t['v_c_cell'][0]:.3g}, {t['v_c_cell'][1]:.3g}]; "
                f"stat {_fmt(t.get('v_c_err_stat'))}, grid {_fmt(t.get('v_c_err_grid'))}"
                + (f"; stat not determined: {t['v_c_err_stat_reason']})" if t.get("v_c_err_stat_reason") else ")")
            )
        else:
            note = f"  (v_c not placed: {t.get('v_c_reason')})"
        lines.append(
            f"  H = {t['H']:g}: v_c = {_fmt(t.get('v_c'), t.get('v_c_err'))} c, "
            f"peak <M2/M1> = {_fmt(t.get('peak_mp'), t.get('peak_mp_err'))} m_p{note}"
        )
        cell = t.get("v_split_cell")
        lines.append(
            f"      v_split (<m_max/M_tot> falls through 1/2) = {_fmt(t.get('v_split'), t.get('v_split_err'))} c"
            + (f" in [{cell[0]:.3g}, {cell[1]:.3g}]" if cell else " (no crossing inside the v0 grid)")
        )
        taus = []
        for key, label in (("at_v_c", f"v0 = {t.get('v0_near_v_c', 0):.3g}"), ("at_v0_max", f"v0 = {t['v0_max']:.3g}")):
            v = t.get(f"tau_verdict_{key}")
            if v:
                taus.append(f"{label}: {verdict_cell(v)}")
        if taus:
            lines.append("      " + "; ".join(taus))
    return lines


def _collapse_lines(summary: dict) -> list[str]:
    """The thickness collapse and the velocity collapses."""
    lines = []
    col = summary.get("collapse")
    if col:
        lines.append("")
        lines.append("thickness collapse <M2/M1> = H^beta phi(v0 / H^alpha):")
        a = col["direct"]["alpha"]
        lines.append(
            f"  direct: alpha = {_fmt(a['exponent'], a['err'])} (v_c ~ H^alpha), "
            f"beta = {_fmt(col['direct']['beta_mp']['exponent'], col['direct']['beta_mp']['err'])} [m_p], "
            f"{_fmt(col['direct']['beta_Mtot']['exponent'], col['direct']['beta_Mtot']['err'])} [M_tot]"
        )
        for unit in ("mp", "Mtot"):
            f = col["fit"].get(unit, {})
            if "alpha" in f:
                lines.append(
                    f"  collapse fit [{'m_p' if unit == 'mp' else 'M_tot'}]: "
                    f"alpha = {_fmt(f['alpha'], f['alpha_err'])}, beta = {_fmt(f['beta'], f['beta_err'])} "
                    f"(cost {f['cost']:.3g}; errors: {f['err_method']})"
                )
    else:
        lines.append("")
        lines.append("thickness collapse: needs at least two H with an interior maximum of <M2/M1>")
    from fraglab.engine.analysis.velocity import gamma_error_text

    for vc in summary.get("velocity_collapse", []):
        for cls, g in vc["classes"].items():
            if g.get("gamma") is None:
                lines.append(f"  velocity collapse H = {vc['H']:g}, {cls}: {g.get('note', 'not determined')}")
                continue
            m = g.get("master")
            ms = (
                f"; Psi: tau = {_fmt(m['tau'], m['tau_err'])}, x* = {_fmt(m['x_star'], m['x_star_err'])}, "
                f"kappa = {_fmt(m['kappa'], m['kappa_err'])} (errors: {m.get('err_method', 'covariance')}"
                + (f"; chi2/dof {m['chi2_red']:.2g}" if m.get("chi2_red") is not None else "")
                + ")"
                if m and m.get("constrained")
                else "; Psi: cutoff not constrained by the data"
                if m
                else ""
            )
            how = gamma_error_text(g)
            lines.append(
                f"  velocity collapse H = {vc['H']:g}, {cls}: gamma = {_fmt(g['gamma'], g['gamma_err'])}"
                + (f" ({how})" if how else "")
                + ms
            )
    return lines


def cmd_analyze(args) -> int:
    from fraglab.engine.analysis import AnalysisOptions, OptionsError, sweep_summary
    from fraglab.engine.io.results_io import read_sweep_h5

    try:
        options = AnalysisOptions(
            n_boot=args.boot,
            n_gof=args.gof,
            include_singles=args.include_singles,
            classes=not args.no_classes,
            n_gof_classes=args.class_gof,
            regions=args.regions,
            region_by=args.region_by,
        )
    except OptionsError as exc:  # argparse checks every flag but --regions; the message names "regions"
        print(f"fraglab: error: --{exc}", file=sys.stderr)
        return 2
    try:
        points, attrs = read_sweep_h5(args.file)  # a ResultsFileError names what is wrong
    except ValueError as exc:
        return usage_error(str(exc))
    if not points:
        return usage_error(f"{args.file}: holds no points")
    summary = sweep_summary(points, options, progress=args.progress)
    if args.json:
        summary["file"] = {k: v for k, v in attrs.items() if isinstance(v, (str, int, float, bool))}
        json.dump(summary, sys.stdout, indent=1, allow_nan=False)
        print()
    else:
        print(format_table(summary, attrs))
    return 0


def cmd_plot(args) -> int:
    from fraglab.engine.figures import standard as plots
    from fraglab.engine.io.results_io import read_sweep_h5

    try:
        if len(args.file) == 1:
            points, _ = read_sweep_h5(args.file[0])
        else:  # several files: pooled as the report pools them (one model, one c)
            from fraglab.engine.report.pooling import pool_sweeps

            points = pool_sweeps(args.file).points
        if not points:
            raise ValueError(f"{', '.join(args.file)}: holds no points")
        Hs = sorted({p.H for p in points})
        if args.H is not None and not any(abs(args.H - h) < 1e-9 for h in Hs):
            raise ValueError(f"--H = {args.H:g} is not in the file: choose one of {', '.join(f'{h:g}' for h in Hs)}")
        fig = plots.make_figure(args.kind, points, H=args.H)
        fig.savefig(args.output, dpi=args.dpi, bbox_inches="tight")
    except (FileNotFoundError, ValueError) as exc:
        print(f"fraglab: error: {exc}", file=sys.stderr)
        return 2
    print(args.output)
    return 0


def _int_in(lo, hi):
    def conv(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{text} is out of range: must be in [{lo}, {hi}]")
        return v

    return conv


def add_resampling_flags(p) -> None:
    """``--boot`` and ``--gof``: the bootstrap resamples of the errors and the goodness-of-fit sets
    per point, for the commands that analyse sweep files (analyze, report)."""
    p.add_argument("--boot", type=_int_in(0, 100000), default=200, help="bootstrap resamples (default 200)")
    p.add_argument(
        "--gof",
        type=_int_in(0, N_GOF_MAX),
        default=N_GOF_DEFAULT,
        metavar="N",
        help=f"goodness-of-fit bootstrap sets per point, in [0, {N_GOF_MAX}] (default {N_GOF_DEFAULT}; 0: no p-value)",
    )


def register(sub) -> None:
    p = sub.add_parser(
        "analyze",
        help="fragment statistics of a sweep file (table or --json)",
        description="Per point: realisations, mean fragment count, <M2/M1> with error, largest "
        "fragment fraction, tau with its window; per H: v_c; collapse exponents.",
    )
    p.add_argument("file", help="sweep HDF5 file (fraglab sweep --out, or fetched from the service)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_resampling_flags(p)
    p.add_argument(
        "--include-singles",
        action="store_true",
        help="let the MLE window start at s = 1 (default: s >= 2, single spheres left out); right "
        "when the single spheres continue the power law (see the single-sphere line)",
    )
    p.add_argument(
        "--class-gof",
        type=_int_in(0, N_GOF_MAX),
        default=CLASS_N_GOF,
        metavar="N",
        help=f"goodness-of-fit sets per point for each fragment class (bulk, surface, spanning), at most "
        f"--gof (default {CLASS_N_GOF}; 0: no p-value)",
    )
    p.add_argument("--no-classes", action="store_true", help="skip the tau reports of the fragment classes")
    p.add_argument(
        "--regions",
        default="auto",
        metavar="auto|none|B1,B2,...",
        help="regions of the plate for p(m) by region: 'auto' (default: the destroyed zone, where most "
        "fragments are single spheres, and the rest), 'none', or boundaries in <d> such as 0,8,16 "
        "(the last region open above); docs/analysis.md",
    )
    p.add_argument(
        "--region-by",
        choices=REGION_VARIABLES,
        default="r_plane",
        help="the fragments' place the regions divide: distance from the impact site in the plane "
        "(default), in 3D, or depth from the impact face",
    )
    p.add_argument("--progress", action="store_true", help="progress bar for the goodness-of-fit bootstrap")
    p.set_defaults(func=cmd_analyze)

    q = sub.add_parser(
        "plot",
        help="figures from a sweep file",
        description="massdist: p(m) for several v0 with power-law guides; moments: <M2/M1> vs v0, "
        "raw and collapsed; subsets: bulk/surface/spanning beside the whole; collapse: "
        "velocity-collapsed partial distributions with the master curve; slope: the local slope "
        "d ln p / d ln m against m with its bootstrap band; regions: p(m) per region of "
        "the plate (destroyed zone and the rest) and the regions' shares against v0.",
    )
    q.add_argument(
        "file",
        nargs="+",
        help="sweep HDF5 file(s); several are pooled as by fraglab report (points "
        "of one (H, v0) merged, each realisation once)",
    )
    q.add_argument("--kind", choices=PLOT_KINDS, default="massdist", help="figure kind (default massdist)")
    q.add_argument("-o", "--output", default="fig.png", help="output image (png, pdf, svg; default fig.png)")
    q.add_argument(
        "--H", type=float, help="thickness to draw for massdist/subsets/collapse/regions (default: smallest)"
    )
    q.add_argument("--dpi", type=_int_in(30, 600), default=120, help="resolution, in [30, 600] (default 120)")
    q.set_defaults(func=cmd_plot)
