"""The tau report of one point: MLE and least squares side by side, with the window, the
goodness of fit, the model comparison, the single-sphere diagnostic and a flag when the
two estimators disagree (docs/analysis.md, "tau").

:func:`tau_report` is what the summary, ``fraglab analyze``, ``fraglab plot`` and the HDF5
``tau`` group call, with the resamples of an :class:`~.options.AnalysisOptions`.

The report is a :class:`TauReport`, a TypedDict rather than a dataclass: it is a JSON record
(stored verbatim as the ``tau`` group's ``report_json``, copied into the summary's rows and
read by key by the CLI, the report and the service), so a TypedDict types its keys for mypy
while the object, and every JSON written from it, stays the plain dict it was.  The fits
inside (``mle``, ``ls``, ...) stay ``dict[str, Any]``: their keys differ by estimator.
"""

from __future__ import annotations

import math
from typing import Any, NotRequired, TypedDict

import numpy as np

from .compare import ALTERNATIVES, compare_discrete
from .gof import gof_discrete
from .massdist import point_massdist, point_particle_fraction
from .options import STANDALONE, AnalysisOptions
from .tau import S_MIN_DEFAULT, tau_mle_continuous, tau_mle_discrete
from .tau_ls import fit_tau_ls
from .verdict import assess_shape, cutoff_fit, verdict, verdict_text

#: Default fit windows (docs/model.md 10.5): lower end above the discreteness range, upper end
#: below the hump of the largest fragments.
S_LO_LS = 5  # least squares: bins with m >= (5 - 1/2) m_p
MU_HI = 0.1  # upper bound of both windows: m <= 0.1 M_tot
N_MIN = 50  # fewest fragments in a window worth a fit
P_REJECT = 0.1  # CSN: a goodness-of-fit p at or below this rules the power law out
Z_DISAGREE = 2.0  # |tau_MLE - tau_LS| > Z_DISAGREE * sqrt(err_MLE^2 + err_LS^2): disagree
DEBRIS_EXCESS = 1.25  # singles above this factor times the s >= 2 power law (and 3 sigma): a debris peak


class TauReport(TypedDict):
    """The tau report of one point or subset (:func:`tau_report`); keys in the order written."""

    mle: dict[str, Any] | None  # discrete MLE (continuous without a particle mass)
    ls: dict[str, Any] | None  # least squares on p(m)
    singles: dict[str, Any] | None  # singles_diagnostic
    agreement: dict[str, Any] | None  # MLE against LS
    include_singles: bool
    s_min: int  # the smallest lower end of the MLE window
    verdict: dict[str, Any]  # .verdict.verdict, with its text and flags
    shape: dict[str, Any] | None  # .verdict.assess_shape
    cutoff: dict[str, Any] | None  # the truncated power law of a cut-off verdict
    n_fragments: NotRequired[int]  # a class's report (class_tau_reports): its fragments


def singles_diagnostic(s, s_hi: int, fit_lo: int = 3) -> dict | None:
    """Do the single spheres (and pairs) continue the power law?  The discrete MLE on
    [``fit_lo``, s_hi] (s = 1 and 2 left out, so a debris excess at either does not bend
    the fit) is extrapolated to s = 1 and to s = 2 (:func:`.shape.extrapolated_count`:
    ``n_exp = n_fit s^-tau / sum_{fit_lo}^{s_hi} k^-tau`` with the extrapolation's own
    error), giving ``excess = n_obs / n_exp`` and ``z = (n_obs - n_exp) / sqrt(n_exp + Var
    n_exp)``.  Each size is labelled "debris excess" (excess > DEBRIS_EXCESS, z > 3),
    "deficit" (excess < 1/DEBRIS_EXCESS, z < -3) or "continues the power law".  The top
    level describes s = 1 (``debris_peak``: its debris excess); ``by_size`` holds both."""
    from .shape import extrapolated_count

    s = np.asarray(s).astype(np.int64)
    s = s[s <= s_hi]
    if s_hi < fit_lo + 1:
        return None
    by_size = []
    for k in (1, 2):
        e = extrapolated_count(s, fit_lo, s_hi, k, k)
        if e is None or not e["n_exp"] > 0:
            return None
        label = (
            "debris excess"
            if e["excess"] > DEBRIS_EXCESS and e["z"] > 3.0
            else "deficit"
            if e["excess"] < 1.0 / DEBRIS_EXCESS and e["z"] < -3.0
            else "continues the power law"
        )
        by_size.append({"s": k, **e, "label": label})
    one = by_size[0]
    return {
        "n1": one["n_obs"],
        "fraction_of_fragments": float(one["n_obs"] / max(s.size, 1)),
        "n1_expected": one["n_exp"],
        "n1_expected_err": one["n_exp_err"],
        "excess": one["excess"],
        "z": one["z"],
        "label": one["label"],
        "tau_fit": one["tau_fit"],
        "fit_window": one["fit_window"],
        "debris_peak": one["label"] == "debris excess",
        "by_size": by_size,
    }


def _agreement(mle: dict, ls: dict, singles: dict | None, gof: dict | None) -> dict:
    """Compare the two estimators; list the likely reasons when they disagree."""
    fin = lambda v: v is not None and math.isfinite(v)
    e1 = mle["err"] if fin(mle.get("err")) else mle.get("err_fisher", float("nan"))
    e2 = ls["err"] if fin(ls.get("err")) else ls.get("err_fit", float("nan"))
    diff = mle["tau"] - ls["tau"]
    comb = math.sqrt(e1**2 + e2**2) if math.isfinite(e1) and math.isfinite(e2) else float("nan")
    z = abs(diff) / comb if comb > 0 else float("inf")
    agree = bool(z <= Z_DISAGREE)
    out: dict[str, Any]
    out = {
        "agree": agree,
        "difference": float(diff),
        "combined_err": float(comb),
        "z": float(z),
        "criterion": f"|tau_MLE - tau_LS| <= {Z_DISAGREE:g} sqrt(err_MLE^2 + err_LS^2)",
        "reasons": [],
    }
    if agree:
        return out
    r = out["reasons"]
    if mle.get("s_lo") == 1 and singles is not None and singles["debris_peak"]:
        r.append(
            f"MLE window includes the debris peak: single spheres are {singles['excess']:.1f} times the "
            f"power law of s >= 2"
        )
    for name, f in (("MLE", mle), ("LS", ls)):
        if f.get("n_tail", 0) < N_MIN:
            r.append(f"fewer than {N_MIN} fragments in the {name} window ({f.get('n_tail', 0)})")
    if gof is not None and math.isfinite(gof.get("p", float("nan"))) and gof["p"] <= P_REJECT:
        r.append(
            f"the power law is rejected in the MLE window (goodness-of-fit p = {gof['p']:.2g}): "
            "the slope depends on the window"
        )
    if ls.get("chi2_red", 0) > 2.0:
        r.append(
            f"LS residuals exceed the counting noise (chi2/dof = {ls['chi2_red']:.2g}): p(m) is curved in the LS window"
        )
    if ls.get("n_sparse_bins", 0) > 0:
        r.append(
            f"{ls['n_sparse_bins']} of {ls['n_bins']} LS bins hold fewer than 10 fragments: the log of "
            "small counts biases the slope"
        )
    if "s_lo" in mle and "s_lo" in ls and mle["s_lo"] != ls["s_lo"]:
        r.append(
            f"the windows differ (MLE from s = {mle['s_lo']}, LS from s = {ls['s_lo']}): a curved p(m) "
            "gives each window another slope"
        )
    if not r:
        r.append("no known cause: few realisations make both bootstrap errors uncertain")
    return out


def tau_report(
    point,
    md=None,
    options: AnalysisOptions = STANDALONE,
    *,
    mu_hi: float = MU_HI,
    s_lo_ls: int = S_LO_LS,
    s_lo: int | str = "auto",
    progress=None,
    n_min: int = N_MIN,
) -> TauReport:
    """tau of one point by discrete MLE and by least squares, with diagnostics; ``options``:
    the bootstrap resamples and seed, ``n_gof``, ``include_singles`` and ``compare``.

    * ``mle``: window [s_lo, s_hi] with s_hi = floor(mu_hi N) and s_lo chosen by KS over
      s >= 2 (``include_singles``: s >= 1; an integer ``s_lo`` fixes it), the
      bootstrap-over-realisations ``err``, the goodness of fit ``gof`` (``p_gof``), the
      Vuong comparisons ``compare`` (None without ``options.compare``) and ``flags``;
    * ``ls``: weighted least squares on p(m) over [(s_lo_ls - 1/2) m_p, mu_hi M_tot];
    * ``singles``: :func:`singles_diagnostic`; ``agreement``: the comparison of both.

    A subset of the fragments (a class, a region) is a point of its own
    (:meth:`~fraglab.engine.analysis.point.PointData.subset`), with ``md`` its distribution.
    """
    md = md if md is not None else point_massdist(point)
    pf = point_particle_fraction(point)
    n_boot, seed = options.n_boot, options.seed
    s_min = 1 if options.include_singles else S_MIN_DEFAULT
    fit = cut = ls = singles = agreement = shape = verd = None
    sizes = point.fragment_size
    offsets = point.realisation_offsets
    if np.isfinite(pf) and sizes.size:
        N = 1.0 / pf  # mean particles per sample
        s_hi_max = int(math.floor(mu_hi * N))
        fixed = None if s_lo == "auto" else int(s_lo)
        shape = assess_shape(sizes, s_hi_max, offsets.size - 1, s_min=s_min, n_min=n_min, s_lo=fixed)
        if "s_hi" in shape:
            s_hi = shape["s_hi"]
            fit = tau_mle_discrete(
                sizes, offsets, s_lo=s_lo, s_hi=s_hi, n_boot=n_boot, seed=seed, n_min=n_min, s_min=s_min
            )
            if fit is not None:
                fit["mu_lo"] = fit["s_lo"] * pf
                fit["mu_hi"] = fit["s_hi"] * pf
                fit["s_hi_max"] = s_hi_max
                fit["s_hi_method"] = (
                    "0.1 N"
                    if shape["upper_end"]["rule"] == "0.1 N"
                    else "below a hump of large fragments (excess z = "
                    f"{shape['upper_end']['z_max']:.2g} above s = {s_hi})"
                )
                _judge_fit(fit, sizes, s_hi, fixed, options, n_min=n_min, progress=progress)
            if shape["kind"] == "cutoff":
                cut = cutoff_fit(sizes, offsets, s_hi, s_min=s_min, n_min=n_min, s_lo=fixed, n_boot=n_boot, seed=seed)
                if cut is not None:
                    cut["mu_lo"], cut["mu_hi"] = cut["s_lo"] * pf, cut["s_hi"] * pf
        singles = singles_diagnostic(sizes, shape.get("s_hi", s_hi_max))
        verd = verdict(shape, fit, cut, pf)
        if fit is not None and fit["s_lo"] == 1 and singles is not None:
            fit["flags"].append(_singles_flag(singles))
        lo = (s_lo_ls - 0.5) * pf
        ls = fit_tau_ls(md, lo, mu_hi, n_boot=n_boot, seed=seed)
        if ls is not None:
            ls["s_lo"] = s_lo_ls
    elif point.n_fragments:
        verd = verdict(None, None, None)
        fit, ls = _continuous_fits(point, md, mu_hi, n_boot=n_boot, seed=seed)
    if ls is not None:
        ls["mu_lo"], ls["mu_hi"] = ls["lo"], ls["hi"]
        ls["flags"] = []
        if ls["n_tail"] < N_MIN:
            ls["flags"].append(f"fewer than {N_MIN} fragments in the window")
    if fit is not None and ls is not None:
        agreement = _agreement(fit, ls, singles, fit.get("gof"))
    verd = verd or {"kind": "too_few", "reason": "no fragments", "tau": None, "err": None}
    verd.setdefault("text", verdict_text(verd))
    verd["flags"] = _verdict_flags(verd, fit, agreement)
    return TauReport(
        mle=fit,
        ls=ls,
        singles=singles,
        agreement=agreement,
        include_singles=options.include_singles,
        s_min=s_min,
        verdict=verd,
        shape=shape,
        cutoff=cut,
    )


def _judge_fit(fit, sizes, s_hi, fixed, options: AnalysisOptions, *, n_min, progress) -> None:
    """Add to a discrete MLE fit its goodness of fit (``gof``, ``p_gof``), its Vuong comparisons
    (``compare``) and the ``flags`` they raise (docs/analysis.md)."""
    fit["flags"] = []
    gof = gof_discrete(
        sizes,
        s_hi,
        s_min=fit["s_min"],
        n_min=n_min,
        s_lo=fixed,
        n_gof=options.n_gof,
        seed=options.seed,
        progress=progress,
    )
    fit["gof"] = gof
    fit["p_gof"] = gof["p"] if gof else None
    if gof and math.isfinite(gof["p"]) and gof["p"] <= P_REJECT:
        fit["flags"].append(f"power law rejected in its window (goodness-of-fit p = {gof['p']:.2g} <= {P_REJECT:g})")
    fit["compare"] = compare_discrete(sizes, fit["s_lo"], s_hi, tau=fit["tau"]) if options.compare else None
    if fit["compare"]:
        for alt in ALTERNATIVES:
            c = fit["compare"][alt]
            if c["verdict"] == alt:
                fit["flags"].append(f"{alt.replace('_', ' ')} fits better (R = {c['R']:.3g}, p = {c['p']:.2g})")
    if fit["n_tail"] < N_MIN:
        fit["flags"].append(f"fewer than {N_MIN} fragments in the window")


def _singles_flag(sg: dict) -> str:
    """The flag of an MLE window that reaches down to single spheres (s = 1)."""
    if sg["debris_peak"]:
        return (
            f"window includes the debris peak at s = 1: {sg['n1']} single spheres, {sg['excess']:.2g} times "
            f"the power law of s >= 3"
        )
    return (
        f"window includes single spheres (s = 1); they continue the power law of s >= 3 "
        f"(n1 / expected = {sg['excess']:.2g})"
    )


def _continuous_fits(point, md, mu_hi: float, *, n_boot: int, seed: int) -> tuple[dict | None, dict | None]:
    """(MLE, LS) of a point without a particle mass: the continuous MLE on m/M_tot with its lower
    bound chosen by KS, and least squares from that bound."""
    mu = point.fragment_mass / point.fragment_total_mass()
    mle = tau_mle_continuous(mu, point.realisation_offsets, lo="auto", hi=mu_hi, n_boot=n_boot, seed=seed)
    if mle is not None:
        mle["mu_lo"], mle["mu_hi"] = mle["lo"], mu_hi
        mle["gof"] = mle["compare"] = mle["p_gof"] = None
        mle["flags"] = ["no goodness of fit or model comparison: fragment sizes need the particle mass"]
    mu_lo = mle["lo"] if mle else mu.min()
    return mle, fit_tau_ls(md, mu_lo, mu_hi, n_boot=n_boot, seed=seed)


def _verdict_flags(v: dict, mle: dict | None, ag: dict | None) -> list[str]:
    """What a reader should know beside the quoted tau of verdict ``v``: the power law's
    goodness of fit (of the MLE ``mle``), the least-squares disagreement (``ag``)."""
    flags = []
    if v["kind"] == "power_law" and mle is not None:
        p = mle.get("p_gof")
        if p is not None and math.isfinite(p) and p <= P_REJECT:
            flags.append(f"goodness-of-fit p = {p:.2g} <= {P_REJECT:g}")
        if ag is not None and not ag["agree"]:
            flags.append(f"least squares disagree ({ag['z']:.1f} combined errors)")
    return flags


def class_point(point, cls):
    """The fragments of one class (``cls``: 0/1/2 or a name of :data:`CLASS_NAMES`) of a
    PointData, with the realisations, their records (M_tot, m_p) and the realisation
    offsets kept: ``m/M_tot`` stays each fragment's fraction of its whole sample, so the
    windows (s_hi = 0.1 N) are those of the whole point."""
    from ..spec import CLASS_NAMES

    c = CLASS_NAMES.index(cls) if isinstance(cls, str) else int(cls)
    return point.subset(np.asarray(point.fragment_class) == c)


def class_tau_reports(point, md=None, options: AnalysisOptions = STANDALONE) -> dict[str, TauReport]:
    """:func:`tau_report` for each fragment class (bulk, surface, spanning): the same window
    choice (KS over s >= 2), bootstrap error over realisations, goodness of fit, Vuong
    comparisons and MLE/LS agreement, on the fragments of that class alone.  The LS fit uses
    the partial density p_X on the whole point's bin edges (``md``; its normalisation by
    N_frag,total does not change the slope).  Each report has ``options.class_n_gof``
    goodness-of-fit sets.

    Returns ``{class name: report}``; each report has ``n_fragments`` (of the class) too."""
    from ..spec import CLASS_NAMES

    md = md if md is not None else point_massdist(point)
    sub_options = options.replace(n_gof=options.class_n_gof)
    out = {}
    for c, name in enumerate(CLASS_NAMES):
        sub = class_point(point, c)
        mds = point_massdist(sub, edges=md.bin_edges)
        rep = tau_report(sub, mds, sub_options)
        rep["n_fragments"] = int(sub.n_fragments)
        out[name] = rep
    return out
