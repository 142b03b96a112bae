"""The report's Markdown: one section per item (issue 18, items 1-8), from the numbers of
:mod:`.items` and :mod:`.cost`, with the item's figures linked.  Every number goes through
:mod:`.text`, so a missing one reads "not determined", never NaN."""

from __future__ import annotations

from ..analysis.velocity import gamma_error_text
from ..spec import CLASS_NAMES
from .items import quotes_tau
from .text import ND, finite, num, pct, pm, table, tau_cell

TITLES = {
    "1": "<M2/M1> against v0 and the critical velocity v_c(H)",
    "2": "The thickness collapse <M2/M1>(v0, H) = H^β φ(v0/H^α)",
    "3": "p(m) at v_c and at 0.5 c, τ(v0), and the mean-mass rescaling",
    "4": "The bulk, surface and spanning subsets",
    "5": "The velocity collapse p(m) = v0^γ Ψ(m v0^γ)",
    "6": "Below v_c: the residue and the small fragments",
    "7": "Cost and commands",
    "8": "The predictions in one table",
    "9": "Where the fragments come from: p(m) by region of the plate",
}


def _figures(figs) -> str:
    return "\n".join(f"![{cap}]({name})" for name, cap in figs or [])


def _section(key: str, body: list[str], figs=None) -> str:
    parts = [f"## {key}. {TITLES[key]}", *body]
    if figs:
        parts.append(_figures(figs))
    return "\n\n".join(p for p in parts if p) + "\n"


def _vc_errors(t: dict) -> str:
    """The statistical and grid parts of v_c's error, each with why it is missing."""
    if not t["interior"]:
        return ND
    stat = num(t["v_c_err_stat"], 2) if finite(t["v_c_err_stat"]) else f"{ND} ({t['v_c_err_stat_reason']})"
    return f"{stat}, {num(t['v_c_err_grid'], 2)}"


def md_critical(it: dict, figs=None) -> str:
    pts = table(
        ["H", "v0/c", "realisations", "<n_frag>", "<M2/M1> [m_p]"],
        [
            [
                f"{r['H']:g}",
                f"{r['v0']:.4g}",
                r["realisations"],
                num(r["n_fragments"]),
                pm(r["M2_over_M1_mp"], r["M2_over_M1_mp_err"]),
            ]
            for r in it["points"]
        ],
    )
    vcs = table(
        ["H", "v0 points", "v_c/c", "error (stat, grid)", "method", "peak <M2/M1> [m_p]", "v_split/c", "v_split cell"],
        [
            [
                f"{t['H']:g}",
                t["n_v0"],
                pm(t["v_c"], t["v_c_err"] if finite(t["v_c_err"]) else 0.0) if t["interior"] else ND,
                _vc_errors(t),
                (
                    f"{t['v_c_method']} in [{t['v_c_cell'][0]:.3g}, {t['v_c_cell'][1]:.3g}]"
                    if t["interior"]
                    else f"no v_c: {t['v_c_reason']}"
                ),
                pm(t["peak_mp"], t["peak_mp_err"]),
                pm(t["v_split"], t["v_split_err"]) if finite(t["v_split"]) else ND,
                f"[{t['v_split_cell'][0]:.3g}, {t['v_split_cell'][1]:.3g}]"
                if t["v_split_cell"]
                else "no crossing in the grid",
            ]
            for t in it["v_c"]
        ],
    )
    f = it["fit"]
    if not f or not finite(f.get("exponent")):
        fit = "Power-law fit v_c ∝ H^α: not determined (needs two thicknesses with an interior maximum)."
    else:
        q = (
            f"χ²/dof = {num(f['chi2_red'])} with {f['dof']} degrees of freedom, p = {num(f['p_chi2'], 2)}"
            if finite(f.get("chi2_red"))
            else "no quality measure (it needs three thicknesses with v_c errors)"
        )
        fit = (
            f"Weighted power-law fit v_c ∝ H^α over H = {', '.join(f'{h:g}' for h in it['fit_thicknesses'])}: "
            f"**α = {pm(f['exponent'], f.get('err'))}**; {q}."
        )
    fs = it["fit_split"]
    split = (
        "v_split, where the mean largest fragment <m_max/M_tot> first falls through 1/2 (linear "
        "interpolation between the grid points that bracket it), marks the transition where <M2/M1> "
        "has a plateau rather than a peak; it is a second marker, not the paper's v_c. "
        + (
            f"Weighted power-law fit v_split ∝ H^α over H = {', '.join(f'{h:g}' for h in it['fit_split_thicknesses'])}: "
            f"**α = {pm(fs['exponent'], fs.get('err'))}**"
            + (
                f"; χ²/dof = {num(fs['chi2_red'])} with {fs['dof']} degrees of freedom, p = {num(fs['p_chi2'], 2)}."
                if finite(fs.get("chi2_red"))
                else "."
            )
            if fs and finite(fs.get("exponent"))
            else "Its power-law fit needs two thicknesses with a crossing."
        )
    )
    return _section("1", [f"Errors: {it['errors']}.", pts, vcs, fit, split], figs)


def md_collapse(it: dict, figs=None) -> str:
    if not it.get("fit"):
        return _section("2", [f"Not determined: {it['reason']}."])
    rows = []
    for unit, f in it["fit"].items():
        if "alpha" not in f:
            rows.append([unit, ND, ND, ND, ND, f.get("error", "")])
            continue
        rows.append(
            [
                "m_p" if unit == "mp" else "M_tot",
                pm(f["alpha"], f["alpha_err"]),
                pm(f["beta"], f["beta_err"]),
                num(f["cost"]),
                num(f.get("rms_scatter_ln"), 2),
                f"{f['err_method']} ({f['n_boot']} resamples)",
            ]
        )
    t = table(["<M2/M1> unit", "α", "β", "cost", "rms scatter of ln <M2/M1>", "errors"], rows)
    d = it["direct_beta"]
    direct = (
        f"Direct β from the peak heights <M2/M1>_max ∝ H^β: {pm(d['mp']['exponent'], d['mp']['err'])} [m_p], "
        f"{pm(d['Mtot']['exponent'], d['Mtot']['err'])} [M_tot] ({it['note']})."
    )
    ag = it.get("alpha_agreement")
    if ag and finite(ag.get("z")):
        agree = (
            f"α from the collapse against α from v_c(H) (item 1): difference {num(ag['difference'])}, "
            f"{num(ag['z'], 2)} combined errors: **{'they agree' if ag['agree'] else 'they disagree'}** "
            f"({ag['criterion']})."
        )
    else:
        agree = "Agreement of α from the collapse with α from v_c(H): not determined (an error is missing)."
    qual = (
        "Quality: the cost is the mean over the common v0/H^α grid of the variance of ln <M2/M1> between "
        "the collapsed curves (docs/analysis.md); its square root is their rms relative scatter."
    )
    return _section(
        "2", [f"Thicknesses: {', '.join(f'{h:g}' for h in it['thicknesses'])}.", t, qual, direct, agree], figs
    )


def _window(w) -> str:
    return f"[{w[0]}, {w[1]}]" if w and w[0] is not None else ND


def _mle_ls(r: dict) -> str:
    if r["mle_ls_agree"] is None:
        return ND
    ls = f" (LS τ = {pm(r['ls_tau'], r['ls_err'])})" if r["ls_tau"] is not None else ""
    return ("agree" if r["mle_ls_agree"] else f"disagree ({num(r['mle_ls_z'], 2)} combined errors)") + ls


def md_tau(it: dict, figs=None) -> str:
    at = table(
        ["H", "v_c/c", "v0/c nearest v_c", "verdict on p(m)", f"v0/c nearest {it['v_half']:g} c", "verdict"],
        [
            [
                f"{a['H']:g}",
                num(a["v_c"]),
                num(a["v0_at_v_c"]),
                tau_cell(a["verdict_at_v_c"]),
                num(a["v0_at_half_c"]),
                tau_cell(a["verdict_at_half_c"]),
            ]
            for a in it["at"]
        ],
    )
    rows = [
        [
            f"{r['H']:g}",
            f"{r['v0']:.4g}",
            num(r["n_fragments"]),
            tau_cell(r["verdict"]),
            _window(r["mle_window"]),
            num(r["p_gof"], 2) if r["p_gof"] is not None else "not computed",
            ", ".join(a.replace("_", " ") for a in r["alternatives_favoured"]) or "none",
            _mle_ls(r),
        ]
        for r in it["tau_v0"]
    ]
    tv = table(
        [
            "H",
            "v0/c",
            "<n_frag>",
            "verdict (τ where quoted)",
            "MLE window s",
            "goodness-of-fit p",
            "alternatives favoured (Vuong)",
            "MLE vs LS",
        ],
        rows,
    )
    resc = table(
        ["H", "v0 used", "rms of ln p, raw", "rms of ln p, m/<m>", "cost ratio rescaled/raw"],
        [
            [f"{r['H']:g}", r["v0_set"], num(r["rms_raw"], 2), num(r["rms_rescaled"], 2), num(r["ratio"], 2)]
            for r in it["mean_rescaling"]
        ],
    )
    note = (
        "τ is the discrete MLE with its bootstrap error, quoted only where the verdict quotes one "
        '(docs/analysis.md, "Verdict"); the window, the goodness of fit and the model comparison are those '
        "of the power-law fit."
    )
    resc_note = (
        "Mean-mass rescaling: x = m/<m>, y = <m> p(m) with <m> the mean fragment mass of each point; "
        "the rms is the square root of the collapse cost (variance of ln p between curves, bins of at "
        "least 10 fragments). A ratio well below 1 means that the rescaling collapses the curves."
    )
    none = (
        ""
        if any(quotes_tau(r["verdict"]) for r in it["tau_v0"])
        else "No verdict quotes a τ at any point, so τ(v0) has no figure."
    )
    return _section("3", [at, note, tv, none, resc_note, resc], figs)


def md_subsets(it: dict, figs=None) -> str:
    sh = table(
        ["H", "v0/c"] + [f"{c} (number)" for c in CLASS_NAMES] + [f"{c} (mass)" for c in CLASS_NAMES],
        [
            [f"{r['H']:g}", f"{r['v0']:.4g}"]
            + [pct(r["number"][c]) for c in CLASS_NAMES]
            + [pct(r["mass"][c]) for c in CLASS_NAMES]
            for r in it["shares"]
        ],
    )
    at_rows = []
    for a in it["at"]:
        for label, v0, vs in (("≈ v_c", a["v0_at_v_c"], a["at_v_c"]), ("highest v0", a["v0_max"], a["at_v0_max"])):
            if vs is not None:
                at_rows.append([f"{a['H']:g}", f"{label}: {v0:.4g}"] + [tau_cell(vs[c]) for c in CLASS_NAMES])
    at = table(["H", "v0/c"] + list(CLASS_NAMES), at_rows)
    allv = table(
        ["H", "v0/c"] + list(CLASS_NAMES),
        [[f"{r['H']:g}", f"{r['v0']:.4g}"] + [tau_cell(r["verdicts"][c]) for c in CLASS_NAMES] for r in it["shares"]],
    )
    return _section(
        "4",
        [
            "Share of the fragments (number) and of the mass, per class:",
            sh,
            "Verdict on p_X(m) per class at v_c and at the highest v0 (τ where quoted):",
            at,
            "Verdict per class at every point:",
            allv,
        ],
        figs,
    )


def _param(m: dict, key: str) -> str:
    """A master-curve parameter, "not determined" where its error exceeds its size."""
    v, e = m.get(key), m.get(f"{key}_err")
    if finite(v) and finite(e) and e > abs(v):
        return f"{ND} ({num(v)} ± {num(e, 2)})"
    return pm(v, e)


def _master(m) -> list[str]:
    if not m:
        return ["Ψ does not fit: not determined"] + [ND] * 4
    cut = m.get("constrained")
    q = f"{num(m.get('chi2_red'), 2)} (p = {num(m.get('p_chi2'), 2)})"
    return [
        _param(m, "tau"),
        _param(m, "x_star") if cut else ND + " (no cut-off)",
        _param(m, "kappa") if cut else ND + " (no cut-off)",
        _param(m, "A"),
        q,
    ]


def md_velocity(it: dict, figs=None) -> str:
    rows = []
    for e in it["by_H"]:
        if not e["classes"]:
            rows.append([f"{e['H']:g}", "all", f"not determined: {e['reason']}"] + [ND] * 6)
        for cls, g in e["classes"].items():
            if g.get("gamma") is None:
                rows.append([f"{e['H']:g}", cls, f"not determined: {g['note']}"] + [ND] * 6)
                continue
            rows.append(
                [f"{e['H']:g}", cls, pm(g["gamma"], g.get("gamma_err")), gamma_error_text(g)] + _master(g.get("master"))
            )
    t = table(["H", "fragments", "γ", "γ's error", "Ψ: τ", "x*", "κ", "A", "χ²/dof (p)"], rows)
    note = (
        "γ by the collapse cost over the v0 above v_c; its error the bootstrap over realisations where every "
        "v0 has two realisations, else the half-width where the cost rises by 10 % (the table says which). "
        "Ψ = A x^-τ exp(-(x/x*)^κ) fitted to the collapsed points (errors: bootstrap with γ refitted, "
        "docs/analysis.md). "
        "Where the data show no cut-off, x* and κ are not determined; a parameter whose error exceeds its size "
        "is not determined either."
    )
    return _section("5", [note, t], figs)


def md_below(it: dict, figs=None) -> str:
    if not it["rows"]:
        return _section("6", ["No point lies below v_c (or no v_c is determined)."], figs)
    t = table(
        [
            "H",
            "v0/c",
            "v0/v_c",
            "realisations",
            "m_max/M_tot",
            "m_2nd/M_tot",
            "<n_frag>",
            "single spheres",
            "<M2/M1> [m_p]",
            "verdict on p(m)",
        ],
        [
            [
                f"{r['H']:g}",
                f"{r['v0']:.4g}",
                num(r["v0_over_v_c"], 2),
                r["realisations"],
                pm(r["largest_fraction"], r["largest_fraction_err"]),
                num(r["second_largest_fraction"]),
                pm(r["n_fragments"], r["n_fragments_err"]),
                pct(r["singles_fraction"]),
                pm(r["M2_over_M1_mp"], r["M2_over_M1_mp_err"]),
                tau_cell(r["verdict"]),
            ]
            for r in it["rows"]
        ],
    )
    return _section(
        "6",
        [
            "Every point below v_c: the largest fragment (the residue), the second largest, the "
            "fragment count and the share of single spheres among the fragments.",
            t,
        ],
        figs,
    )


def md_cost(it: dict) -> str:
    t = table(
        ["H", "realisations", "timed", "of them by CPU", "core-hours", "mean per realisation [s]"],
        [
            [f"{r['H']:g}", r["realisations"], r["timed"], r["cpu_timed"], f"{r['core_hours']:.3g}", num(r["mean_s"])]
            for r in it["by_H"]
        ]
        + [["all", it["total_realisations"], "", "", f"{it['total_core_hours']:.3g}", ""]],
    )
    files = table(
        ["file", "realisations", "left out as duplicates", "timed by CPU", "core-hours", "note"],
        [
            [f["file"], f["realisations"], f["duplicates"], f["cpu_timed"], f"{f['core_hours']:.3g}", f["note"] or ""]
            for f in it["files"]
        ],
    )
    cmds = "\n".join(f"# {f['file']}\n{f['command'] or '# no command recorded'}" for f in it["files"])
    return _section(
        "7",
        [f"Core-hours from {it['note']}.", t, files, "Commands (from each file's sweep_spec):", f"```\n{cmds}\n```"],
    )


def md_predictions(it: dict) -> str:
    rows = []
    for r in it["rows"]:
        v = r.get("verdict")
        val = (
            pm(r["value"], r["err"]) if finite(r["value"]) else (f"not quoted: {tau_cell(v)}" if v is not None else ND)
        )
        rows.append([r["quantity"], f"{r['H']:g}" if r["H"] is not None else "all", val, r.get("note") or ""])
    return _section("8", [table(["quantity", "H", "value ± error", "note"], rows)])


def md_regions(it: dict, figs=None) -> str:
    how = it["how"]
    if how is None:
        return _section("9", ["No region split (the summary was made without regions)."])
    intro = (
        f"Each fragment's place: {how['variable']} [{how['unit']}] of its {how['source']} from the impact site "
        f"({how['site_source']}). Regions: {how['rule']}. Shares: of the fragments, of the mass (mean of "
        "region mass / M_tot over realisations) and of the mass without each realisation's largest fragment; "
        'verdict on the region\'s p(s) (τ where quoted; docs/analysis.md, "Regions of the plate").'
    )
    rows = []
    for r in it["rows"]:
        rd = pm(r["r_d"], r["r_d_err"]) if r["r_d"] is not None else ND
        for g in r["regions"]:
            rows.append(
                [
                    f"{r['H']:g}",
                    f"{r['v0']:.4g}",
                    rd,
                    g["name"],
                    g["n_fragments"],
                    pct(g["fragment_share"]),
                    pct(g["mass_share"]),
                    pct(g["mass_share_without_largest"]),
                    pct(g["single_fraction"]),
                    tau_cell(g["verdict"]),
                ]
            )
    tab = table(
        [
            "H",
            "v0/c",
            "r_d [<d>]",
            "region",
            "fragments",
            "share (number)",
            "share (mass)",
            "share (mass without the largest)",
            "single spheres",
            "verdict",
        ],
        rows,
    )
    return _section("9", [intro, tab], figs)


RENDER = {
    "1": md_critical,
    "2": md_collapse,
    "3": md_tau,
    "4": md_subsets,
    "5": md_velocity,
    "6": md_below,
    "7": lambda it, figs=None: md_cost(it),
    "8": lambda it, figs=None: md_predictions(it),
    "9": md_regions,
}
