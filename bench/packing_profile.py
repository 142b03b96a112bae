"""Where the packing's time goes: the deposition, its kernels, the cut and the beams.

For the plate of the step cases (L = 30, seed 1, the default material) at --H, one thread:
the whole deposition (``fraglab.engine.run.packing.sediment``: steps, seconds, microseconds a
step, settled or capped), then each part of a deposition step timed on its own on the
deposited (densest, uncut) state, best of --repeats rounds of --calls calls: the forces
(gravity, the sphere-sphere Hertz contact pass, the walls), kick + drift (the closing half
kick costs about as much) and one pair-list rebuild; then the cut and the beams (Delaunay triangulation and the
beams' constants, ``make_beams``).  The deposition simulates N_gen = 0.64 L^2 (H + 2) / v
spheres and keeps those below z = H, so its share of the work is largest for thin plates.

Usage:  python bench/packing_profile.py [--H 3] [--calls 50] [--repeats 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import logging
import time

from step_profile import best_time

log = logging.getLogger("packing_profile")


def profile(H, calls, repeats):
    import numba
    from fraglab.engine.model import integrator
    from fraglab.engine.model.beams import make_beams
    from fraglab.engine.model.forces import force_pass
    from fraglab.engine.model.neighbours import build_pairs
    from fraglab.engine.model.state import Particles
    from fraglab.engine.run import packing as pk
    from fraglab.engine.spec import MaterialSpec, SampleSpec

    numba.set_num_threads(1)
    material = MaterialSpec()
    sample = SampleSpec(L=30.0, H=float(H))
    pk.make_packing(SampleSpec(L=4, H=3), 0, material, use_cache=False)  # compile the kernels first
    t = time.perf_counter()
    pos, radius, steps, settled = pk.sediment(sample.L, sample.H, sample.dd, sample.mu_sed, 1, material)
    t_sed = time.perf_counter() - t

    part = Particles.at_rest(pos, radius, material.rho_p)
    run = pk._deposition(part, 1e-3, material, sample.mu_sed, sample.L, 1e-6)
    P, B, C, prm, env, pl = run.P, run.B, run.pair_state(), run.prm, run.env, run.pairs
    parts = {
        "forces (gravity, contacts, walls)": lambda: force_pass(P, B, C, prm, env, run.sinks, 0),
        "kick + drift": lambda: integrator._kick_drift(P, 0.0, 0.0, 1.0),
        "pair-list rebuild": lambda: build_pairs(
            P.pos, prm.cutoff, pl.nb_ptr, pl.nb_other, pl.nb_beam, pl.pair_i, pl.pair_j, pl.pair_beam, C.pos_ref
        ),
    }
    kernels = {name: best_time(fn, calls, repeats) for name, fn in parts.items()}

    t = time.perf_counter()
    cpos, crad = pk.cut(pos, radius, sample.H)
    t_cut = time.perf_counter() - t
    kept = Particles.at_rest(cpos, crad, material.rho_p)
    t = time.perf_counter()
    beams = make_beams(kept.pos, kept.radius, kept.mass, kept.inertia, kept.quat, material, sample.l_cut)
    t_beams = time.perf_counter() - t
    return {
        "H": H,
        "spheres_deposited": int(part.n),
        "spheres_kept": int(kept.n),
        "contact_pairs": int(pl.n_pairs),
        "steps": int(steps),
        "settled": bool(settled),
        "deposition_s": t_sed,
        "us_per_step": 1e6 * t_sed / steps,
        "kernels_us": {k: 1e6 * v for k, v in kernels.items()},
        "cut_s": t_cut,
        "beams_s": t_beams,
        "beams": int(beams.n),
    }


def main():
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--H", type=int, default=3)
    ap.add_argument("--calls", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    r = profile(args.H, args.calls, args.repeats)
    if args.json:
        print(json.dumps(r))
        return
    log.info(
        "H = %d: %d spheres deposited, %d kept, %d pairs at the end",
        r["H"],
        r["spheres_deposited"],
        r["spheres_kept"],
        r["contact_pairs"],
    )
    log.info(
        "deposition: %d steps (%s) in %.2f s, %.0f us a step",
        r["steps"],
        "settled" if r["settled"] else "capped",
        r["deposition_s"],
        r["us_per_step"],
    )
    for name, us in r["kernels_us"].items():
        log.info("  %-36s %8.0f us", name, us)
    log.info("cut %.3f s; beams (Delaunay + constants) %.2f s, %d beams", r["cut_s"], r["beams_s"], r["beams"])


if __name__ == "__main__":
    main()
