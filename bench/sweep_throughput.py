"""Sweep throughput: realisations per hour on 1 and on all cores, parallel efficiency, and
the time to analyse 10^6 synthetic fragments.

    .venv/bin/python bench/sweep_throughput.py                 # L = 8, H = 3, 2 v0 x 8 realisations
    .venv/bin/python bench/sweep_throughput.py --L 30 --realisations 8 --json

Each core count runs the same grid with a different sweep seed (fresh packings, as in a
real sweep), after one in-process warm-up realisation that loads the compiled kernels.
Packings and sound speeds are cached in a temporary FRAGLAB_CACHE for the run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time

import numpy as np


def sweep_rate(jobs: int, args, seed: int) -> dict:
    from fraglab.engine.run.sweep import run_local_sweep
    from fraglab.engine.run.sweepgrid import SweepSpec

    spec = SweepSpec(
        thicknesses=(args.H,),
        velocities=tuple(args.v0),
        realisations=args.realisations,
        seed=seed,
        sample={"L": args.L},
        impact={"sound_speed": args.sound_speed},
    )
    from fraglab.engine.io.results_io import read_sweep_h5

    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        rep = run_local_sweep(spec, os.path.join(d, "bench.h5"), jobs=jobs, progress=False)
        wall = time.perf_counter() - t
        points, _ = read_sweep_h5(os.path.join(d, "bench.h5"))
    if rep.failed:
        raise SystemExit(f"bench: {len(rep.failed)} realisations failed: {rep.failed[0]}")
    busy = float(sum(p.realisations["wall_time"].sum() for p in points))
    return {
        "jobs": jobs,
        "realisations": rep.done,
        "wall_s": wall,
        "per_hour": 3600.0 * rep.done / wall,
        "mean_realisation_s": busy / max(rep.done, 1),
        "busy_fraction": busy / (jobs * wall),
    }


def analysis_time(n_fragments: int, realisations: int = 2000) -> dict:
    """Time moments, p(m) and both tau fits (with 1000 bootstrap resamples) on synthetic
    fragments (sizes from a Zipf law, N = 3000 particles per realisation), and an HDF5
    write + read of the same point."""
    from fraglab.engine.analysis import AnalysisOptions, PointData, point_massdist, point_moments, tau_report
    from fraglab.engine.io.results_io import read_sweep_h5
    from fraglab.engine.run.results_file import write_results

    rng = np.random.default_rng(0)
    per = n_fragments // realisations
    s = np.minimum(rng.zipf(1.8, size=per * realisations), 3000)
    masses = np.split(s * (1 + 0.01 * rng.standard_normal(s.size)), realisations)
    p = PointData.from_arrays(
        3, 0.3, masses, sizes=np.split(s, realisations), total_mass=3000.0, mean_particle_mass=1.0
    )
    out = {"n_fragments": int(p.n_fragments), "realisations": realisations}
    t = time.perf_counter()
    point_moments(p)
    out["moments_s"] = time.perf_counter() - t
    t = time.perf_counter()
    md = point_massdist(p)
    out["massdist_s"] = time.perf_counter() - t
    t = time.perf_counter()
    tau = tau_report(p, md, AnalysisOptions(n_boot=1000))
    out["tau_mle_and_ls_s"] = time.perf_counter() - t
    out["tau_mle"] = tau["mle"]["tau"] if tau["mle"] else None
    out["analysis_total_s"] = out["moments_s"] + out["massdist_s"] + out["tau_mle_and_ls_s"]
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "a.h5")
        t = time.perf_counter()
        write_results(path, [p])
        out["h5_write_s"] = time.perf_counter() - t
        out["h5_size_mb"] = os.path.getsize(path) / 1e6
        t = time.perf_counter()
        read_sweep_h5(path)
        out["h5_read_s"] = time.perf_counter() - t
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--L", type=float, default=8.0, help="plate side [<d>] (default 8)")
    ap.add_argument("--H", type=float, default=3.0, help="thickness [<d>] (default 3)")
    ap.add_argument("--v0", type=float, nargs="+", default=[0.2, 0.5], help="velocities [c]")
    ap.add_argument("--realisations", type=int, default=8, help="per point (default 8)")
    ap.add_argument("--sound-speed", type=float, default=1.5, help="fixed c (no measurement)")
    ap.add_argument("--jobs", type=int, nargs="+", default=None, help="core counts (default: 1 and all)")
    ap.add_argument("--fragments", type=float, default=1e6, help="fragments for the analysis timing")
    ap.add_argument("--skip-sweep", action="store_true", help="only time the analysis")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    os.environ.setdefault("FRAGLAB_CACHE", tempfile.mkdtemp(prefix="fraglab-bench-cache-"))
    ncpu = os.cpu_count() or 1
    jobs_list = args.jobs or sorted({1, ncpu})
    result = {
        "machine": f"{platform.node()} {platform.processor() or platform.machine()}, {ncpu} cores",
        "python": platform.python_version(),
        "grid": {"L": args.L, "H": args.H, "v0": args.v0, "realisations": args.realisations},
    }
    if not args.skip_sweep:
        # warm-up: compile / load the kernels once, so the first timing is not a compile
        from fraglab.engine import RealisationSpec, run_realisation

        run_realisation(
            RealisationSpec.from_dict(
                {
                    "sample": {"L": args.L, "H": args.H},
                    "impact": {"v0": args.v0[0], "sound_speed": args.sound_speed},
                    "seed": 999,
                }
            )
        )
        runs = [sweep_rate(j, args, seed=100 + k) for k, j in enumerate(jobs_list)]
        base = next((r for r in runs if r["jobs"] == 1), None)
        for r in runs:
            r["efficiency"] = (r["per_hour"] / (r["jobs"] * base["per_hour"])) if base else None
        result["sweep"] = runs
    result["analysis"] = analysis_time(int(args.fragments))
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"machine: {result['machine']}, python {result['python']}")
    if "sweep" in result:
        g = result["grid"]
        print(f"grid: L = {g['L']:g}, H = {g['H']:g}, v0 = {g['v0']}, {g['realisations']} realisations per point")
        for r in result["sweep"]:
            eff = f", efficiency {100 * r['efficiency']:.0f} %" if r["efficiency"] is not None else ""
            print(
                f"  {r['jobs']:>3} process(es): {r['realisations']} realisations in {r['wall_s']:.1f} s "
                f"= {r['per_hour']:.0f} realisations/hour{eff} (mean realisation {r['mean_realisation_s']:.2f} s, "
                f"workers busy {100 * r['busy_fraction']:.0f} % of the wall time)"
            )
    a = result["analysis"]
    print(
        f"analysis of {a['n_fragments']:.0e} fragments ({a['realisations']} realisations): moments "
        f"{a['moments_s']:.2f} s, p(m) {a['massdist_s']:.2f} s, tau MLE+LS with 1000 bootstraps "
        f"{a['tau_mle_and_ls_s']:.2f} s, total {a['analysis_total_s']:.2f} s; HDF5 write {a['h5_write_s']:.2f} s "
        f"({a['h5_size_mb']:.0f} MB), read {a['h5_read_s']:.2f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
