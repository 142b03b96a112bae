"""Tables and figures of the relaxation and calibration studies from their committed sweep files.

    python validation/study.py points FILE.h5 [...]          per-point statistics (Markdown)
    python validation/study.py compare A.h5 B.h5             A against B, point by point, with z-scores
    python validation/study.py paired A.h5 B.h5              the same realisations (seeds) in A and B:
                                                             how many changed, mean differences
    python validation/study.py cost FILE.h5 [...]              core-hours: the realisations' own wall times
    python validation/study.py variants FILE.h5 [...] [--fig PNG --title T]
                                                             one row per variant file (L15_<name>.h5 ...;
                                                             A.h5+B.h5 pools the velocities of two files,
                                                             NAME=FILE.h5 names the row; a path must not
                                                             contain '=')

Statistics per point (docs/model.md 10): realisations, fraction relaxed, mean +- standard error
of the fragment count, of m_max/M_tot and of <M2/M1> (largest fragment removed, in units of the
mean particle mass m_p), the fraction of single-sphere fragments, and the mean energy budget
(docs/model.md 9.7) as fractions of E_imp.  v_c is the parabola vertex of <M2/M1>(v0) with a
bootstrap error over realisations (fraglab.engine.analysis.critical).
"""
from __future__ import annotations

import argparse
import os

import numpy as np

from fraglab.engine.analysis.critical import critical_velocity
from fraglab.engine.analysis.options import AnalysisOptions
from fraglab.engine.analysis.moments import realisation_moments
from fraglab.engine.io.results_io import read_sweep_h5

SINKS = ("e_beam_dashpots", "e_contact_normal", "e_contact_friction", "e_relax_damping", "e_broken_beams",
         "e_kin_final")


def _mean_err(x):
    x = np.asarray(x, float)
    return float(x.mean()), float(x.std(ddof=1) / np.sqrt(x.size)) if x.size > 1 else float("nan")


def point_stats(p) -> dict:
    """Per-realisation quantities of one point and their means with standard errors."""
    rec = p.realisations
    mom = realisation_moments(p.fragment_mass, p.realisation_offsets)
    mp = np.asarray(rec["mean_particle_mass"], float)
    off = p.realisation_offsets
    nfrag = np.diff(off)
    singles = np.array([(p.fragment_size[a:b] == 1).sum() for a, b in zip(off[:-1], off[1:])])
    out = {"H": p.H, "v0": p.v0, "R": int(nfrag.size), "relaxed": float(np.mean(rec["relaxed"])),
           "residual": float(np.mean([str(s).startswith("relaxed:") for s in rec["stop_reason"]])),
           "steps": _mean_err(rec["steps"]), "n_frag": _mean_err(nfrag),
           "m_max": _mean_err(mom["m_max"] / np.asarray(rec["total_mass"], float)),
           "M2M1": _mean_err(mom["ratio"] / mp), "M2M1_values": mom["ratio"] / mp,
           "singles": float(singles.sum() / max(nfrag.sum(), 1)), "c": float(np.mean(rec["sound_speed"]))}
    e_imp = np.asarray(rec["e_imp"], float)
    if np.all(e_imp > 0):
        out["budget"] = {k: float(np.mean(np.asarray(rec[k], float) / e_imp)) for k in SINKS}
    return out


def _fmt(me, digits=3):
    m, e = me
    return f"{m:.{digits}g} ± {e:.2g}" if np.isfinite(e) else f"{m:.{digits}g}"


def table_points(paths):
    rows = ["| file | H | v0/c | R | relaxed (B) | steps | n_frag | m_max/M_tot | <M2/M1> [m_p] | singles |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for path in paths:
        pts, _ = read_sweep_h5(path)
        for p in pts:
            s = point_stats(p)
            rows.append(f"| {os.path.basename(path)} | {s['H']:g} | {s['v0']:g} | {s['R']} | "
                        f"{s['relaxed']:.0%} ({s['residual']:.0%}) | {s['steps'][0]:.0f} | {_fmt(s['n_frag'])} | "
                        f"{_fmt(s['m_max'])} | {_fmt(s['M2M1'])} | {s['singles']:.2f} |")
    return "\n".join(rows)


def table_budget(paths):
    rows = ["| file | H | v0/c | dashpots | contact normal | friction | relax damping | broken beams | "
            "kinetic (final) | sum |", "|---|---|---|---|---|---|---|---|---|---|"]
    for path in paths:
        pts, _ = read_sweep_h5(path)
        for p in pts:
            b = point_stats(p).get("budget")
            if b is None:
                continue
            rows.append(f"| {os.path.basename(path)} | {p.H:g} | {p.v0:g} | "
                        + " | ".join(f"{b[k]:.3f}" for k in SINKS) + f" | {sum(b.values()):.3f} |")
    return "\n".join(rows)


def table_compare(a_path, b_path):
    a_pts, _ = read_sweep_h5(a_path)
    b_pts, _ = read_sweep_h5(b_path)
    b_by = {(p.H, p.v0): p for p in b_pts}
    rows = [f"| v0/c | quantity | {os.path.basename(a_path)} | {os.path.basename(b_path)} | z |", "|---|---|---|---|---|"]
    for pa in a_pts:
        pb = b_by.get((pa.H, pa.v0))
        if pb is None:
            continue
        sa, sb = point_stats(pa), point_stats(pb)
        for key, name in (("n_frag", "n_frag"), ("m_max", "m_max/M_tot"), ("M2M1", "<M2/M1> [m_p]"),
                          ("steps", "steps")):
            (ma, ea), (mb, eb) = sa[key], sb[key]
            z = (ma - mb) / np.hypot(ea, eb) if np.hypot(ea, eb) > 0 else float("nan")
            rows.append(f"| {pa.v0:g} | {name} | {_fmt(sa[key])} | {_fmt(sb[key])} | {z:+.2f} |")
        rows.append(f"| {pa.v0:g} | relaxed | {sa['relaxed']:.0%} | {sb['relaxed']:.0%} | |")
    return "\n".join(rows)


def _per_seed(p) -> dict:
    """seed -> (n_frag, m_max/M_tot, M2/M1 [m_p], n_broken) of every realisation of a point."""
    rec = p.realisations
    mom = realisation_moments(p.fragment_mass, p.realisation_offsets)
    return {int(seed): (int(n), float(mx / mt), float(r / mp), int(nb)) for seed, n, mx, mt, r, mp, nb in zip(
        rec["seed"], np.diff(p.realisation_offsets), mom["m_max"], rec["total_mass"], mom["ratio"],
        rec["mean_particle_mass"], rec["n_broken"])}


def table_paired(a_path, b_path):
    """Realisations present in both files (same seed at the same point), compared one by one:
    the number whose largest fragment changed, and the mean paired difference B - A with its
    standard error, which is far smaller than the unpaired error when most pairs agree."""
    a_pts, _ = read_sweep_h5(a_path)
    b_by = {(p.H, p.v0): p for p in read_sweep_h5(b_path)[0]}
    rows = ["| v0/c | pairs | m_max changed | d n_frag | d n_broken | d m_max/M_tot | d <M2/M1> [m_p] |",
            "|---|---|---|---|---|---|---|"]
    for pa in a_pts:
        pb = b_by.get((pa.H, pa.v0))
        if pb is None:
            continue
        A, B = _per_seed(pa), _per_seed(pb)
        common = sorted(set(A) & set(B))
        if len(common) < 2:
            continue
        d = np.array([[B[k][i] - A[k][i] for i in range(4)] for k in common], float)
        changed = int((np.abs(d[:, 1]) > 1e-9).sum())
        rows.append(f"| {pa.v0:g} | {len(common)} | {changed} | " + " | ".join(
            _fmt(_mean_err(d[:, i])) for i in (0, 3, 1, 2)) + " |")
    return "\n".join(rows)


def table_cost(paths):
    """Core-hours per file from each realisation's recorded wall time (one realisation runs on
    one core; the sound-speed measurement of a sweep and its start-up are not included)."""
    rows = ["| file | realisations | core-hours |", "|---|---|---|"]
    total_n, total_s = 0, 0.0
    for path in paths:
        pts, _ = read_sweep_h5(path)
        w = np.concatenate([np.asarray(p.realisations["wall_time"], float) for p in pts]) if pts else np.zeros(0)
        total_n += w.size
        total_s += float(w.sum())
        rows.append(f"| {os.path.relpath(path)} | {w.size} | {w.sum() / 3600:.2f} |")
    rows.append(f"| total | {total_n} | {total_s / 3600:.2f} |")
    return "\n".join(rows)


def variant_name(path: str) -> str:
    """L15_nodiss.h5 -> nodiss: the file name without its size prefix."""
    name = os.path.basename(path)[:-3]
    head, _, rest = name.partition("_")
    return rest if head[:1] == "L" and head[1:].isdigit() and rest else name


def variant_points(path: str):
    """The points of one variant: one file, or several joined by '+' (e.g. a grid and its
    extension to lower v0), each (H, v0) taken from one file only, all at one c."""
    pts = [p for part in path.split("+") for p in read_sweep_h5(part)[0]]
    keys = [(p.H, p.v0) for p in pts]
    if len(set(keys)) != len(keys):
        raise SystemExit(f"{path}: a point (H, v0) appears more than once")
    c = {float(v) for p in pts for v in np.asarray(p.realisations["sound_speed"])}
    if max(c) - min(c) > 1e-9 * max(c):
        raise SystemExit(f"{path}: the files were made at different c ({sorted(c)})")
    return sorted(pts, key=lambda p: (p.H, p.v0))


def variant_rows(paths):
    out = []
    for arg in paths:
        label, _, path = arg.rpartition("=")
        name = label or variant_name(path.split("+")[0])
        pts = variant_points(path)
        stats = [point_stats(p) for p in pts]
        vc = critical_velocity([s["v0"] for s in stats], [s["M2M1_values"] for s in stats], AnalysisOptions(n_boot=300))
        at02 = next((s for s in stats if abs(s["v0"] - 0.2) < 1e-9), None)
        out.append({"name": name, "c": stats[0]["c"], "vc": vc, "stats": stats, "at02": at02,
                    "relaxed": float(np.mean([s["relaxed"] for s in stats])), "R": sum(s["R"] for s in stats)})
    return out


def table_variants(rows):
    lines = ["| variant | c | realisations | relaxed | v_c/c | <M2/M1>_max [m_p] | m_max/M_tot at 0.2 c | singles at 0.2 c |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        vc = r["vc"]
        edge = "" if vc.get("interior") else " (edge)"
        a = r["at02"]
        at02 = f"{_fmt(a['m_max'])} | {a['singles']:.2f}" if a else "- | -"
        lines.append(f"| {r['name']} | {r['c']:.3f} | {r['R']} | {r['relaxed']:.0%} | "
                     f"{vc['v_c']:.3g} ± {vc['err']:.2g}{edge} | {vc['peak']:.3g} ± {vc['peak_err']:.2g} | {at02} |")
    return "\n".join(lines)


def figure_variants(rows, path, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for r in rows:
        v = [s["v0"] for s in r["stats"]]
        m = [s["M2M1"][0] for s in r["stats"]]
        e = [s["M2M1"][1] for s in r["stats"]]
        ax.errorbar(v, m, yerr=e, marker="o", ms=3, capsize=2, label=r["name"],
                    lw=2.2 if r["name"] == "default" else 1.0)
    ax.set_xscale("log")
    ax.set_xlabel("v0 / c (each variant's own c)")
    ax.set_ylabel("<M2/M1>  [m_p]")
    ax.axvline(0.2, color="0.6", ls=":", lw=1)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("points")
    p.add_argument("files", nargs="+")
    p.add_argument("--budget", action="store_true")
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    pr = sub.add_parser("paired")
    pr.add_argument("a")
    pr.add_argument("b")
    co = sub.add_parser("cost")
    co.add_argument("files", nargs="+")
    v = sub.add_parser("variants")
    v.add_argument("files", nargs="+")
    v.add_argument("--fig")
    v.add_argument("--title", default="H = 3: <M2/M1>(v0) per model variant")
    args = ap.parse_args()
    if args.cmd == "points":
        print(table_points(args.files))
        if args.budget:
            print()
            print(table_budget(args.files))
    elif args.cmd == "compare":
        print(table_compare(args.a, args.b))
    elif args.cmd == "cost":
        print(table_cost(args.files))
    elif args.cmd == "paired":
        print(table_paired(args.a, args.b))
    else:
        rows = variant_rows(args.files)
        print(table_variants(rows))
        if args.fig:
            figure_variants(rows, args.fig, args.title)


if __name__ == "__main__":
    main()
