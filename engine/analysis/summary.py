"""The sweep summary: the table that ``fraglab analyze`` prints and the service serves.

:func:`sweep_summary` takes the points of a sweep (PointData from ``read_sweep_h5``, or
``(H, v0, list[RealisationResult])`` triples) and returns a JSON-able dict:

* ``points``: per (H, v0): realisations, mean fragment count, <M2/M1> +- stderr in
  m_p and M_tot units, largest-fragment fraction, class fractions (by number and by
  mass), tau by discrete MLE and by least squares, each with its window, the MLE's
  goodness of fit and model comparisons, the single-sphere diagnostic and the agreement
  flag (:mod:`.taureport`); ``tau_classes``: the same report for the bulk, surface and
  spanning fragments alone (:func:`.taureport.class_tau_reports`); ``regions``: p(m) by
  region of the plate with the same report per region, the shares of fragments and mass
  (:func:`.regions.region_split`);
* ``thickness``: per H: v_c +- its error and the peak height; where no v_c is placed
  (:mod:`.critical`: a maximum at the edge of the grid) ``v_c`` is None and ``v_c_reason``
  says why, as ``v_c_err_stat_reason`` does for a missing bootstrap error;
* ``collapse`` (>= 2 H with an interior maximum): alpha and beta, directly (v_c ~ H^alpha,
  peak ~ H^beta) and by the collapse fit, in both mass units;
* ``velocity_collapse``: per H (:mod:`.velocity`) and class, gamma of p_X = v0^gamma
  Psi(m v0^gamma) over v0 > v_c and the master-curve fit (tau, x*, kappa), with
  bootstrap-over-realisations errors (``collapse_boot`` resamples) where every v0 has two
  realisations; ``reason`` where there is no collapse.

The rows of ``points`` are :class:`PointRow` and the entries of ``thickness`` are
:class:`ThicknessEntry`: TypedDicts rather than dataclasses, since they are JSON records
(``fraglab analyze --json``, the service's summary, the report) read by key by the CLI, the
report and the service; a TypedDict types their keys for mypy while the summary stays the
plain dict, and its JSON the bytes, it was.  The options of every resample and fit are one
:class:`~.options.AnalysisOptions`.

Non-finite numbers become None so the dict is valid JSON.
"""

from __future__ import annotations

from typing import Any, NotRequired, TypedDict

import numpy as np

from ..jsonutil import jsonable
from .collapse import fit_thickness_collapse, power_law_fit
from .critical import critical_velocity, split_velocity
from .massdist import MassDistribution, class_fractions_vs_delta, class_mass_fractions, point_massdist
from .moments import point_moments
from .options import AnalysisOptions
from .point import PointData, as_points
from .regions import region_split
from .tau import S_MIN_DEFAULT
from .tau_ls import ls_window_scan
from .taureport import MU_HI, S_LO_LS, TauReport, class_tau_reports, tau_report
from .velocity import velocity_collapse as collapse_above_vc


class _PointRecord(TypedDict):
    """What :func:`sweep_summary` keeps of each point for v_c and the collapses."""

    H: float
    v0: float
    _ratio: dict[str, np.ndarray]  # "mp", "Mtot" -> per-realisation M2/M1
    _largest: np.ndarray  # per-realisation m_max/M_tot
    md: MassDistribution
    point: PointData


class PointRow(TypedDict):
    """One point's row of the summary (``points``): counts, the moments of
    :func:`.moments.point_moments` (means over realisations, ``*_err`` their standard errors),
    the class fractions and the tau report's parts (``tau_*``)."""

    H: float
    v0: float
    realisations: int
    relaxed: int
    n_fragments: float  # mean per realisation
    M2_over_M1: float
    M2_over_M1_err: float
    M2_over_M1_mp: float
    M2_over_M1_mp_err: float
    M2_over_M1_Mtot: float
    M2_over_M1_Mtot_err: float
    n_fragments_err: float
    largest_fraction: float
    largest_fraction_err: float
    second_largest_fraction: float
    second_largest_fraction_err: float
    broken_fraction: float
    broken_fraction_err: float
    class_fraction: Any
    class_mass_fraction: Any
    class_fraction_vs_delta: Any
    tau_mle: dict[str, Any] | None
    tau_ls: dict[str, Any] | None
    tau_singles: dict[str, Any] | None
    tau_agreement: dict[str, Any] | None
    tau_verdict: dict[str, Any]
    tau_shape: dict[str, Any] | None
    tau_cutoff: dict[str, Any] | None
    tau_classes: NotRequired[dict[str, TauReport]]  # options.classes
    regions: NotRequired[dict[str, Any]]  # options.regions: .regions.region_split


class _AtVc(TypedDict, total=False):
    """tau at the grid point nearest v_c (where v_c is placed)."""

    v0_near_v_c: float
    tau_mle_at_v_c: dict[str, Any] | None
    tau_ls_at_v_c: dict[str, Any] | None
    tau_verdict_at_v_c: dict[str, Any]


class _WindowScan(TypedDict, total=False):
    tau_ls_window_scan: list[dict[str, Any]]  # where the particle mass is known


class ThicknessEntry(TypedDict):
    """One thickness of the summary (``thickness``): v_c with its errors and reason
    (:mod:`.critical`), the peak of <M2/M1> in both units, v_split, and tau at v_c and at
    the largest v0."""

    H: float
    n_v0: int
    v_c: float
    v_c_reason: str | None
    v_c_err: float
    v_c_err_stat: float
    v_c_err_stat_reason: str | None
    v_c_err_grid: float
    v_c_cell: list[float] | None
    v_c_method: str
    interior: bool
    peak_mp: float
    peak_mp_err: float
    peak_Mtot: float
    peak_Mtot_err: float
    v_split: float
    v_split_err: float
    v_split_cell: list[float] | None
    v_split_boot_without_crossing: float
    v0_near_v_c: NotRequired[float]
    tau_mle_at_v_c: NotRequired[dict[str, Any] | None]
    tau_ls_at_v_c: NotRequired[dict[str, Any] | None]
    tau_verdict_at_v_c: NotRequired[dict[str, Any]]
    v0_max: float
    tau_mle_at_v0_max: dict[str, Any] | None
    tau_ls_at_v0_max: dict[str, Any] | None
    tau_verdict_at_v0_max: dict[str, Any]
    tau_ls_window_scan: NotRequired[list[dict[str, Any]]]


def _bootstrap_point_means(points, key, n_boot, rng):
    """Resampled <ratio> curves: list (B) of arrays over points."""
    rows = []
    for p in points:
        r = p["_ratio"][key]
        r = r[np.isfinite(r)]
        if r.size == 0:
            rows.append(np.full(n_boot, np.nan))
        else:
            rows.append(r[rng.integers(0, r.size, size=(n_boot, r.size))].mean(axis=1))
    return np.stack(rows, axis=1) if rows else np.zeros((n_boot, 0))


def _point_row(p, options: AnalysisOptions, progress: bool) -> tuple[PointRow, _PointRecord]:
    """One point's row of the summary, and what the thickness entries and collapses need of it."""
    mom = point_moments(p)
    md = point_massdist(p)
    taus = tau_report(p, md, options, progress=f"goodness of fit H = {p.H:g}, v0 = {p.v0:.3g}" if progress else None)
    row: PointRow = {
        "H": p.H,
        "v0": p.v0,
        "realisations": p.n_realisations,
        "relaxed": int(np.sum(p.realisations["relaxed"])) if p.n_realisations else 0,
        "n_fragments": mom["n_fragments"],
        "M2_over_M1": mom["M2_over_M1"],
        "M2_over_M1_err": mom["M2_over_M1_err"],
        "M2_over_M1_mp": mom["M2_over_M1_mp"],
        "M2_over_M1_mp_err": mom["M2_over_M1_mp_err"],
        "M2_over_M1_Mtot": mom["M2_over_M1_Mtot"],
        "M2_over_M1_Mtot_err": mom["M2_over_M1_Mtot_err"],
        "n_fragments_err": mom["n_fragments_err"],
        "largest_fraction": mom["largest_fraction"],
        "largest_fraction_err": mom["largest_fraction_err"],
        "second_largest_fraction": mom["second_largest_fraction"],
        "second_largest_fraction_err": mom["second_largest_fraction_err"],
        "broken_fraction": mom["broken_fraction"],
        "broken_fraction_err": mom["broken_fraction_err"],
        "class_fraction": md.class_fractions(),
        "class_mass_fraction": class_mass_fractions(p),
        "class_fraction_vs_delta": class_fractions_vs_delta(p),
        "tau_mle": taus["mle"],
        "tau_ls": taus["ls"],
        "tau_singles": taus["singles"],
        "tau_agreement": taus["agreement"],
        "tau_verdict": taus["verdict"],
        "tau_shape": taus["shape"],
        "tau_cutoff": taus["cutoff"],
    }
    if options.classes:
        row["tau_classes"] = class_tau_reports(p, md, options)
    if options.regions is not None:
        row["regions"] = region_split(p, options, md)
    pr = mom["per_realisation"]
    record: _PointRecord = {
        "H": p.H,
        "v0": p.v0,
        "_ratio": {"mp": pr["ratio_mp"], "Mtot": pr["ratio_mtot"]},
        "_largest": pr["largest_fraction"],
        "md": md,
        "point": p,
    }
    return row, record


def _thickness_entry(H, internal, rows: list[PointRow], options: AnalysisOptions) -> ThicknessEntry:
    """v_c (None unless placed, with the reason: .critical), the peak of <M2/M1> and tau at
    v_c and at the largest v0 for thickness H."""
    sub = [q for q in internal if q["H"] == H]
    v = [q["v0"] for q in sub]
    cv, cv_mtot = (
        critical_velocity(v, [q["_ratio"][unit][np.isfinite(q["_ratio"][unit])] for q in sub], options)
        for unit in ("mp", "Mtot")
    )
    sv = split_velocity(v, [q["_largest"] for q in sub], options)
    # tau at v_c (nearest grid point) and at the largest v0 (docs/model.md 10.5)
    rows_H = [r for r in rows if r["H"] == H]
    at_vc: _AtVc = {}
    if np.isfinite(cv["v_c"]):
        j = int(np.argmin([abs(x - cv["v_c"]) for x in v]))
        near = rows_H[j]
        at_vc = {
            "v0_near_v_c": v[j],
            "tau_mle_at_v_c": near["tau_mle"],
            "tau_ls_at_v_c": near["tau_ls"],
            "tau_verdict_at_v_c": near["tau_verdict"],
        }
    # window dependence of the least-squares tau at the largest v0 (docs/model.md 10.5)
    last = sub[-1]
    pf = last["md"].particle_fraction
    scan: _WindowScan = {}
    if np.isfinite(pf):
        fits = ls_window_scan(last["md"], [(s_ - 0.5) * pf for s_ in (3, 5, 10)], [0.05, 0.1, 0.2], n_boot=0)
        scan = {
            "tau_ls_window_scan": [
                {"s_lo": int(round(f["lo"] / pf + 0.5)), "mu_hi": f["hi"], "tau": f["tau"], "err": f["err"]}
                for f in fits
            ]
        }
    return {
        "H": H,
        "n_v0": len(sub),
        "v_c": cv["v_c"],
        "v_c_reason": cv["reason"],
        "v_c_err": cv["err"],
        "v_c_err_stat": cv["err_stat"],
        "v_c_err_stat_reason": cv["err_stat_reason"],
        "v_c_err_grid": cv["err_grid"],
        "v_c_cell": cv["cell"],
        "v_c_method": cv["method"],
        "interior": cv["interior"],
        "peak_mp": cv["peak"],
        "peak_mp_err": cv["peak_err"],
        "peak_Mtot": cv_mtot["peak"],
        "peak_Mtot_err": cv_mtot["peak_err"],
        "v_split": sv["v_split"],
        "v_split_err": sv["err"],
        "v_split_cell": sv["cell"],
        "v_split_boot_without_crossing": sv["boot_without_crossing"],
        **at_vc,
        "v0_max": v[-1],
        "tau_mle_at_v0_max": rows_H[-1]["tau_mle"],
        "tau_ls_at_v0_max": rows_H[-1]["tau_ls"],
        "tau_verdict_at_v0_max": rows_H[-1]["tau_verdict"],
        **scan,
    }


def _thickness_collapse(good: list[ThicknessEntry], internal, options: AnalysisOptions) -> dict[str, Any]:
    """alpha and beta from v_c(H) and the peaks directly, and the collapse fit of <M2/M1>(v0, H)
    (docs/model.md 10.4) over the thicknesses ``good`` (interior, finite v_c)."""
    col: dict[str, Any] = {"direct": {}, "fit": {}}
    Hg = [t["H"] for t in good]
    col["direct"]["alpha"] = power_law_fit(Hg, [t["v_c"] for t in good], [t["v_c_err"] for t in good])
    rng = np.random.default_rng(options.seed)
    peaks = {
        "mp": ([t["peak_mp"] for t in good], [t["peak_mp_err"] for t in good]),
        "Mtot": ([t["peak_Mtot"] for t in good], [t["peak_Mtot_err"] for t in good]),
    }
    for unit in ("mp", "Mtot"):
        col["direct"][f"beta_{unit}"] = power_law_fit(Hg, *peaks[unit])
        v_list, y_list, sub_all = [], [], []
        for H in Hg:
            sub = [q for q in internal if q["H"] == H]
            v_list.append(np.array([q["v0"] for q in sub]))
            y_list.append(np.array([np.nanmean(q["_ratio"][unit]) for q in sub]))
            sub_all.append(sub)
        boots = None
        if options.collapse_boot > 0:
            per_H = [_bootstrap_point_means(sub, unit, options.collapse_boot, rng) for sub in sub_all]
            boots = [[per_H[j][b] for j in range(len(Hg))] for b in range(options.collapse_boot)]
        try:
            col["fit"][unit] = fit_thickness_collapse(Hg, v_list, y_list, boot_curves=boots)
        except ValueError as exc:
            col["fit"][unit] = {"error": str(exc)}
    col["note"] = (
        "beta depends on the mass unit of M2/M1 (docs/model.md 11, choice 35): 'mp' = mean particle mass, "
        "'Mtot' = total mass; they differ by about 1 because M_tot ~ H"
    )
    return col


def sweep_summary(points, options: AnalysisOptions = AnalysisOptions(), *, progress: bool = False) -> dict:
    """JSON-able summary of a sweep (see module docstring), every resample and fit as
    ``options`` says (its defaults: those of ``fraglab analyze``); ``progress``: a tqdm bar
    per point for the goodness-of-fit bootstrap."""
    pts = sorted(as_points(points), key=lambda p: (p.H, p.v0))
    rows: list[PointRow] = []
    internal: list[_PointRecord] = []
    for p in pts:
        row, record = _point_row(p, options, progress)
        rows.append(row)
        internal.append(record)
    Hs = sorted({p.H for p in pts})
    thick = [_thickness_entry(H, internal, rows, options) for H in Hs]
    out: dict[str, Any]
    out = {
        "n_points": len(pts),
        "thicknesses": Hs,
        "velocities": sorted({p.v0 for p in pts}),
        "points": rows,
        "thickness": thick,
        "units": {
            "H": "<d>",
            "v0": "c (measured sound speed)",
            "M2_over_M1_mp": "mean particle mass m_p",
            "M2_over_M1_Mtot": "total mass M_tot",
            "M2_over_M1": "rho_p <d>^3",
            "largest_fraction": "M_tot",
            "tau window": "s in particles, mu = m/M_tot",
        },
        "windows": {
            "mle": f"discrete in s, s_lo by KS distance over s >= {1 if options.include_singles else S_MIN_DEFAULT}, "
            f"s_hi = {MU_HI} N",
            "ls": f"log bins with m in [({S_LO_LS} - 1/2) m_p, {MU_HI} M_tot]",
        },
    }
    good = [t for t in thick if t["interior"]]
    if len(good) >= 2:
        out["collapse"] = _thickness_collapse(good, internal, options)
    if options.velocity_collapse:
        out["velocity_collapse"] = [
            collapse_above_vc(
                t["H"],
                [q["point"] for q in internal if q["H"] == t["H"]],
                t["v_c"],
                mds=[q["md"] for q in internal if q["H"] == t["H"]],
                v_c_reason=t["v_c_reason"],
                options=options,
            )
            for t in thick
        ]
    return jsonable(out)
