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

Non-finite numbers become None so the dict is valid JSON.
"""

from __future__ import annotations

from typing import Any, TypedDict

import numpy as np

from ..jsonutil import jsonable
from .collapse import fit_thickness_collapse, power_law_fit
from .critical import critical_velocity, split_velocity
from .gof import N_GOF_DEFAULT
from .massdist import MassDistribution, class_fractions_vs_delta, class_mass_fractions, point_massdist
from .moments import point_moments
from .point import PointData, as_points
from .regions import parse_regions, region_split
from .tau import S_MIN_DEFAULT
from .tau_ls import ls_window_scan
from .taureport import CLASS_N_GOF, MU_HI, S_LO_LS, class_tau_reports, tau_report
from .velocity import COLLAPSE_BOOT
from .velocity import velocity_collapse as collapse_above_vc


class _PointRecord(TypedDict):
    """What :func:`sweep_summary` keeps of each point for v_c and the collapses."""

    H: float
    v0: float
    _ratio: dict[str, np.ndarray]  # "mp", "Mtot" -> per-realisation M2/M1
    _largest: np.ndarray  # per-realisation m_max/M_tot
    md: MassDistribution
    point: PointData


def point_tau(
    point, md=None, *, mu_hi: float = MU_HI, s_lo_ls: int = S_LO_LS, n_boot: int = 500, seed: int = 0, **kw
) -> dict:
    """tau of one point by discrete MLE (s_lo by KS over s >= 2, s_hi = mu_hi N) and by LS
    on p(m), side by side with the diagnostics of :func:`.taureport.tau_report` (keywords
    ``include_singles``, ``s_lo``, ``n_gof``, ``compare``, ``progress`` pass through)."""
    return tau_report(point, md, mu_hi=mu_hi, s_lo_ls=s_lo_ls, n_boot=n_boot, seed=seed, **kw)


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


def _point_row(p, regions, region_by, *, n_boot, seed, include_singles, n_gof, progress, classes, n_gof_classes):
    """One point's row of the summary, and what the thickness entries and collapses need of it."""
    mom = point_moments(p)
    md = point_massdist(p)
    taus = point_tau(
        p,
        md,
        n_boot=n_boot,
        seed=seed,
        include_singles=include_singles,
        n_gof=n_gof,
        progress=f"goodness of fit H = {p.H:g}, v0 = {p.v0:.3g}" if progress else None,
    )
    row: dict[str, Any]
    row = {
        "H": p.H,
        "v0": p.v0,
        "realisations": p.n_realisations,
        "relaxed": int(np.sum(p.realisations["relaxed"])) if p.n_realisations else 0,
        "n_fragments": p.n_fragments,
    }
    row.update({k: v for k, v in mom.items() if k not in ("per_realisation", "realisations")})
    row["class_fraction"] = md.class_fractions()
    row["class_mass_fraction"] = class_mass_fractions(p)
    row["class_fraction_vs_delta"] = class_fractions_vs_delta(p)
    for key in ("mle", "ls", "singles", "agreement", "verdict", "shape", "cutoff"):
        row[f"tau_{key}"] = taus[key]
    if classes:
        row["tau_classes"] = class_tau_reports(
            p, md, n_boot=n_boot, seed=seed, include_singles=include_singles, n_gof=min(n_gof, n_gof_classes)
        )
    if regions is not None:
        row["regions"] = region_split(
            p,
            regions,
            region_by,
            md,
            n_boot=n_boot,
            seed=seed,
            include_singles=include_singles,
            n_gof=min(n_gof, n_gof_classes),
        )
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


def _thickness_entry(H, internal, rows, *, n_boot, seed) -> dict[str, Any]:
    """v_c (None unless placed, with the reason: .critical), the peak of <M2/M1> and tau at
    v_c and at the largest v0 for thickness H."""
    sub = [q for q in internal if q["H"] == H]
    v = [q["v0"] for q in sub]
    entry: dict[str, Any] = {"H": H, "n_v0": len(sub)}
    for unit in ("mp", "Mtot"):
        rat = [q["_ratio"][unit][np.isfinite(q["_ratio"][unit])] for q in sub]
        cv = critical_velocity(v, rat, n_boot=n_boot, seed=seed)
        if unit == "mp":
            entry.update(
                {
                    "v_c": cv["v_c"],
                    "v_c_reason": cv["reason"],
                    "v_c_err": cv["err"],
                    "v_c_err_stat": cv["err_stat"],
                    "v_c_err_stat_reason": cv["err_stat_reason"],
                    "v_c_err_grid": cv["err_grid"],
                    "v_c_cell": cv["cell"],
                    "v_c_method": cv["method"],
                    "interior": cv["interior"],
                }
            )
        entry[f"peak_{unit}"] = cv["peak"]
        entry[f"peak_{unit}_err"] = cv["peak_err"]
    sv = split_velocity(v, [q["_largest"] for q in sub], n_boot=n_boot, seed=seed)
    entry.update(
        {
            "v_split": sv["v_split"],
            "v_split_err": sv["err"],
            "v_split_cell": sv["cell"],
            "v_split_boot_without_crossing": sv["boot_without_crossing"],
        }
    )
    # tau at v_c (nearest grid point) and at the largest v0 (docs/model.md 10.5)
    rows_H = [r for r in rows if r["H"] == H]
    if np.isfinite(entry["v_c"]):
        j = int(np.argmin([abs(x - entry["v_c"]) for x in v]))
        entry["v0_near_v_c"] = v[j]
        entry["tau_mle_at_v_c"] = rows_H[j]["tau_mle"]
        entry["tau_ls_at_v_c"] = rows_H[j]["tau_ls"]
        entry["tau_verdict_at_v_c"] = rows_H[j]["tau_verdict"]
    entry["v0_max"] = v[-1]
    entry["tau_mle_at_v0_max"] = rows_H[-1]["tau_mle"]
    entry["tau_ls_at_v0_max"] = rows_H[-1]["tau_ls"]
    entry["tau_verdict_at_v0_max"] = rows_H[-1]["tau_verdict"]
    # window dependence of the least-squares tau at the largest v0 (docs/model.md 10.5)
    last = sub[-1]
    pf = last["md"].particle_fraction
    if np.isfinite(pf):
        scan = ls_window_scan(last["md"], [(s_ - 0.5) * pf for s_ in (3, 5, 10)], [0.05, 0.1, 0.2], n_boot=0)
        entry["tau_ls_window_scan"] = [
            {"s_lo": int(round(f["lo"] / pf + 0.5)), "mu_hi": f["hi"], "tau": f["tau"], "err": f["err"]} for f in scan
        ]
    return entry


def _thickness_collapse(good, internal, *, collapse_boot, seed) -> dict[str, Any]:
    """alpha and beta from v_c(H) and the peaks directly, and the collapse fit of <M2/M1>(v0, H)
    (docs/model.md 10.4) over the thicknesses ``good`` (interior, finite v_c)."""
    col: dict[str, Any] = {"direct": {}, "fit": {}}
    Hg = [t["H"] for t in good]
    col["direct"]["alpha"] = power_law_fit(Hg, [t["v_c"] for t in good], [t["v_c_err"] for t in good])
    rng = np.random.default_rng(seed)
    for unit in ("mp", "Mtot"):
        col["direct"][f"beta_{unit}"] = power_law_fit(
            Hg, [t[f"peak_{unit}"] for t in good], [t[f"peak_{unit}_err"] for t in good]
        )
        v_list, y_list, sub_all = [], [], []
        for H in Hg:
            sub = [q for q in internal if q["H"] == H]
            v_list.append(np.array([q["v0"] for q in sub]))
            y_list.append(np.array([np.nanmean(q["_ratio"][unit]) for q in sub]))
            sub_all.append(sub)
        boots = None
        if collapse_boot > 0:
            per_H = [_bootstrap_point_means(sub, unit, collapse_boot, rng) for sub in sub_all]
            boots = [[per_H[j][b] for j in range(len(Hg))] for b in range(collapse_boot)]
        try:
            col["fit"][unit] = fit_thickness_collapse(Hg, v_list, y_list, boot_curves=boots)
        except ValueError as exc:
            col["fit"][unit] = {"error": str(exc)}
    col["note"] = (
        "beta depends on the mass unit of M2/M1 (docs/model.md 11, choice 35): 'mp' = mean particle mass, "
        "'Mtot' = total mass; they differ by about 1 because M_tot ~ H"
    )
    return col


def sweep_summary(
    points,
    *,
    n_boot: int = 200,
    collapse_boot: int = COLLAPSE_BOOT,
    seed: int = 0,
    velocity_collapse: bool = True,
    include_singles: bool = False,
    n_gof: int = N_GOF_DEFAULT,
    progress: bool = False,
    classes: bool = True,
    n_gof_classes: int = CLASS_N_GOF,
    regions="auto",
    region_by: str = "r_plane",
) -> dict:
    """JSON-able summary of a sweep (see module docstring).

    ``include_singles``: let the MLE window start at s = 1 (default s >= 2); ``n_gof``:
    goodness-of-fit bootstrap sets per point (0: none); ``progress``: a tqdm bar per point
    for the goodness-of-fit bootstrap; ``classes``: the same tau report per fragment class
    (``tau_classes``), with ``n_gof_classes`` goodness-of-fit sets each; ``regions``: region
    boundaries (``"auto"``, a tuple or ``"0,8,16"``; None: no region split) of the variable
    ``region_by`` (:mod:`.regions`), each region's report with ``n_gof_classes`` sets."""
    pts = sorted(as_points(points), key=lambda p: (p.H, p.v0))
    regions = parse_regions(regions)
    rows: list[dict[str, Any]] = []
    internal: list[_PointRecord] = []
    for p in pts:
        row, record = _point_row(
            p,
            regions,
            region_by,
            n_boot=n_boot,
            seed=seed,
            include_singles=include_singles,
            n_gof=n_gof,
            progress=progress,
            classes=classes,
            n_gof_classes=n_gof_classes,
        )
        rows.append(row)
        internal.append(record)
    Hs = sorted({p.H for p in pts})
    thick = [_thickness_entry(H, internal, rows, n_boot=n_boot, seed=seed) for H in Hs]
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
            "mle": f"discrete in s, s_lo by KS distance over s >= {1 if include_singles else S_MIN_DEFAULT}, "
            f"s_hi = {MU_HI} N",
            "ls": f"log bins with m in [({S_LO_LS} - 1/2) m_p, {MU_HI} M_tot]",
        },
    }
    good = [t for t in thick if t["interior"]]
    if len(good) >= 2:
        out["collapse"] = _thickness_collapse(good, internal, collapse_boot=collapse_boot, seed=seed)
    if velocity_collapse:
        out["velocity_collapse"] = [
            collapse_above_vc(
                t["H"],
                [q["point"] for q in internal if q["H"] == t["H"]],
                t["v_c"],
                mds=[q["md"] for q in internal if q["H"] == t["H"]],
                v_c_reason=t["v_c_reason"],
                collapse_boot=collapse_boot,
                seed=seed,
            )
            for t in thick
        ]
    return jsonable(out)
