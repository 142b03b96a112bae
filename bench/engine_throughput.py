"""Engine throughput on the plate benchmark (bench/README.md; LAMMPS on the same plates: bench/lammps/).

Cases (each in its own process, so that peak memory is per case):
  step-H3, step-H15   L = 30 plate, impact at v0 = 0.2 c, a fixed number of steps
                      after the impact, on 1 thread and on all cores:
                      particle-steps/s and beam-steps/s of the stepping
                      (beams, contacts, breaking checks and integration included)
  startup             a fresh process to the end of its first (tiny) realisation, with an
                      empty and with a warm Numba cache
  build-H3, build-H15 time to sediment one packing, cut it and put beams on it (no cache)
  realisation-H3/H7/H11/H15
                      one whole realisation at --v0 (default 0.2 c): packing, impact, relaxation
                      (--uncached-packing: the packing is built inside the timed call)

--order morton renumbers the spheres of the step cases along a Z-order (Morton) curve of
cells of one mean diameter before their beams are built (beams then sorted by their first
sphere): the experiment that tells whether memory order is a lever (bench/README.md).

Usage:  python bench/engine_throughput.py [--steps 2000] [--cases ...] [--json]
The sound speed is the nominal c = 1.5 sqrt(E_b/rho_p) unless --sound-speed is given
(throughput does not depend on it beyond the amount of damage).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

#: The nominal sound speed c = 1.5 sqrt(E_b/rho_p) of the step cases (throughput hardly depends on it).
NOMINAL_SOUND_SPEED = 1.5
CASES = [
    "startup",
    "build-H3",
    "step-H3",
    "realisation-H3",
    "realisation-H7",
    "realisation-H11",
    "build-H15",
    "step-H15",
    "realisation-H15",
]
ORDERS = ("built", "morton")


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def spec_for(H, c, seed=1, v0=0.2):
    from fraglab.engine import RealisationSpec

    return RealisationSpec.from_dict(
        {"sample": {"L": 30.0, "H": float(H)}, "impact": {"v0": float(v0), "sound_speed": c}, "seed": seed}
    )


def case_build(H, c):
    import numba
    from fraglab.engine.run.packing import make_packing
    from fraglab.engine.run.realisation import prepare
    from fraglab.engine.spec import MaterialSpec, SampleSpec

    numba.set_num_threads(1)
    make_packing(SampleSpec(L=4, H=3), 0, MaterialSpec(), use_cache=False)  # compile the kernels first
    import numpy as np
    from fraglab.engine.model.beams import make_beams
    from fraglab.engine.model.state import Particles
    from fraglab.engine.run.order import packing_q6

    spec = spec_for(H, c)
    t = time.perf_counter()
    packing = make_packing(spec.sample, spec.seed, spec.material, use_cache=False)
    part = Particles.at_rest(packing.pos, packing.radius, spec.material.rho_p)
    beams = make_beams(part.pos, part.radius, part.mass, part.inertia, part.quat, spec.material, spec.sample.l_cut)
    build = time.perf_counter() - t
    prepare(spec, c)  # fills the packing cache for the step and realisation cases
    q6 = packing_q6(packing.pos)
    lo, hi = packing.pos.min(axis=0) + 2.0, packing.pos.max(axis=0) - 2.0
    inner = np.all((packing.pos > lo) & (packing.pos < hi), axis=1)
    return {
        "case": f"build-H{H}",
        "H": H,
        "particles": part.n,
        "beams": beams.n,
        "build_s": build,
        "packing_fraction": packing.packing_fraction,
        "bulk_packing_fraction": packing.bulk_packing_fraction(),
        "q6_mean": float(np.nanmean(q6)),
        "q6_interior": float(np.nanmean(q6[inner])) if inner.any() else None,
    }


def morton_order(pos, cell=1.0):
    """Permutation that sorts the points ``pos`` (N, 3) along the Z-order curve of cubic cells
    of side ``cell`` (10 bits per axis, interleaved x, y, z)."""
    import numpy as np

    q = np.floor((pos - pos.min(axis=0)) / cell).astype(np.uint64)
    code = np.zeros(len(pos), np.uint64)
    for bit in range(10):
        for axis in range(3):
            code |= ((q[:, axis] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + axis)
    return np.argsort(code, kind="stable")


def use_particle_order(order):
    """Make ``prepare`` build its beams on the spheres renumbered by ``order`` (ORDERS)."""
    if order == "built":
        return
    import dataclasses

    from fraglab.engine.run import realisation

    build = realisation.make_packing

    def reordered(*args, **kwargs):
        packing = build(*args, **kwargs)
        perm = morton_order(packing.pos)
        return dataclasses.replace(packing, pos=packing.pos[perm], radius=packing.radius[perm])

    realisation.make_packing = reordered


def case_step(H, c, steps, order="built"):
    import numba
    from fraglab.engine.model.dynamics import Simulation
    from fraglab.engine.run.realisation import prepare

    use_particle_order(order)
    spec = spec_for(H, c)
    out = []
    threads_list = sorted({1, numba.config.NUMBA_NUM_THREADS})
    for threads in threads_list:
        numba.set_num_threads(threads)
        part, beams, group, *_ = prepare(spec, c)
        sim = Simulation(part, beams, spec.material, dt=spec.control.dt, zeta_b=spec.control.zeta_b)
        sim.run(10)  # compile / warm up
        t = time.perf_counter()
        cpu = time.process_time()
        sim.run(steps)
        wall = time.perf_counter() - t
        cpu = time.process_time() - cpu
        out.append(
            {
                "case": f"step-H{H}",
                "H": H,
                "order": order,
                "particles": part.n,
                "beams": beams.n,
                "steps": steps,
                "threads": threads,
                "wall_s": wall,
                "cpu_s": cpu,
                "particle_steps_per_s": part.n * steps / wall,
                "beam_steps_per_s": beams.n * steps / wall,
                "broken": sim.n_broken,
                "pairs": sim.n_pairs,
                "pair_rebuilds": sim.pair_rebuilds,
            }
        )
    return out


def case_realisation(H, c, v0=0.2, seed=1, cached_packing=True):
    """One whole realisation on one thread; with ``cached_packing=False`` its packing is built
    inside the timed call (as in a sweep, where every realisation has a packing of its own)."""
    import numba
    from fraglab.engine import run_realisation
    from fraglab.engine.run.realisation import warm_up

    numba.set_num_threads(1)  # as in a sweep worker: one realisation per core
    warm_up()  # compile (or load) every kernel first: the timing is the run's
    spec = spec_for(H, c, seed=seed, v0=v0)
    if not cached_packing:
        os.environ["FRAGLAB_CACHE"] = tempfile.mkdtemp(prefix="fraglab-bench-nocache-")
    r = run_realisation(spec)
    return {
        "case": f"realisation-H{H}",
        "H": H,
        "v0": v0,
        "particles": r.n_particles,
        "beams": r.n_beams,
        "steps": r.steps,
        "relaxed": r.relaxed,
        "stop_reason": r.stop_reason,
        "wall_s": r.wall_time,
        "cpu_s": r.cpu_time,
        "last_break_step": int(r.break_step[-1]) if r.break_step.size else -1,
        "broken": r.n_broken,
        "fragments": r.n_fragments,
        "beam_steps_per_s": r.n_beams * r.steps / r.timings["dynamics"],
        "timings": r.timings,
    }


_FIRST_STEP = (
    "import time; t = time.perf_counter(); from fraglab.engine.run.realisation import warm_up; warm_up(); "
    "print(time.perf_counter() - t)"
)


def case_startup():
    """Time from a fresh process to the end of its first realisation (warm_up: a tiny plate),
    once with an empty Numba cache (every kernel compiles) and once with the cache it left
    (what a seeded worker slot pays, service/supervisor.py)."""
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "NUMBA_CACHE_DIR": tempfile.mkdtemp(prefix="fraglab-numba-")}
    times = []
    for _ in range(2):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", _FIRST_STEP], env=env, check=True, capture_output=True)
        times.append(time.perf_counter() - t)
    return {"case": "startup", "particles": 0, "beams": 0, "cold_s": times[0], "warm_s": times[1]}


def run_case(name, c, steps, v0=0.2, uncached_packing=False, order="built"):
    kind, h = name.split("-H") if "-H" in name else (name, "0")
    H = int(h)
    if kind == "startup":
        res = [case_startup()]
    elif kind == "build":
        res = [case_build(H, c)]
    elif kind == "step":
        res = case_step(H, c, steps, order)
    else:
        res = [case_realisation(H, c, v0=v0, cached_packing=not uncached_packing)]
    for r in res:
        r["peak_rss_mb"] = peak_rss_mb()
        r.setdefault("threads", 1)
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--cases", nargs="+", default=CASES, choices=CASES)
    ap.add_argument("--sound-speed", type=float, default=NOMINAL_SOUND_SPEED)
    ap.add_argument("--v0", type=float, default=0.2, help="impact speed of the realisation cases [c]")
    ap.add_argument(
        "--uncached-packing", action="store_true", help="realisation cases build their packing inside the timed call"
    )
    ap.add_argument("--order", choices=ORDERS, default="built", help="numbering of the spheres of the step cases")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(run_case(args.one, args.sound_speed, args.steps, args.v0, args.uncached_packing, args.order)))
        return
    env = dict(os.environ)
    env.setdefault("FRAGLAB_CACHE", tempfile.mkdtemp(prefix="fraglab-bench-"))
    for name in args.cases:  # step/realisation cases reuse the packing cached by the build case
        extra = ["--v0", str(args.v0), "--order", args.order] + (
            ["--uncached-packing"] if args.uncached_packing else []
        )
        proc = subprocess.run(
            [
                sys.executable,
                __file__,
                "--one",
                name,
                "--steps",
                str(args.steps),
                "--sound-speed",
                str(args.sound_speed),
                *extra,
            ],
            env=env,
            capture_output=True,
            text=True,
        )
        if proc.returncode:
            print(proc.stderr, file=sys.stderr)
            sys.exit(proc.returncode)
        for r in json.loads(proc.stdout.strip().splitlines()[-1]):
            if args.json:
                print(json.dumps(r))
            else:
                line = f"{r['case']:16s} N={r['particles']:6d} beams={r['beams']:6d} threads={r['threads']}"
                if r["case"] == "startup":
                    line = (
                        f"startup: fresh process to its first realisation {r['cold_s']:.1f} s with an empty "
                        f"Numba cache, {r['warm_s']:.1f} s with a warm one"
                    )
                elif "build_s" in r:
                    line += (
                        f"  build {r['build_s']:.1f} s  phi {r['packing_fraction']:.3f}"
                        f"  q6 {r['q6_mean']:.3f} (interior {r['q6_interior'] or float('nan'):.3f})"
                    )
                elif r["case"].startswith("step"):
                    line += (
                        f"  steps={r['steps']}  {r['particle_steps_per_s']:.3g} particle-steps/s  "
                        f"{r['beam_steps_per_s']:.3g} beam-steps/s"
                    )
                else:
                    line += (
                        f"  steps={r['steps']} relaxed={r['relaxed']}  wall {r['wall_s']:.1f} s  "
                        f"({r['beam_steps_per_s']:.3g} beam-steps/s in the dynamics)"
                    )
                line += f"  peak RSS {r['peak_rss_mb']:.0f} MB"
                print(line, flush=True)


if __name__ == "__main__":
    main()
