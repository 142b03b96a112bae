"""Where a step's time goes: each kernel of one velocity-Verlet step timed on its own.

The plate of the step cases of ``bench/engine_throughput.py`` (L = 30, impact at --v0) is run
for --warm-steps steps, then each part of a step (docs/model.md 6.2) is called repeatedly on
that state and timed (best of --repeats rounds of --calls calls, one thread):
kick + drift, the displacement check, the beam pass (beam law and breaking rule), the gather
of beam forces per particle, the contact pass, the closing half kick and one pair-list
rebuild.  Breaking is switched off while the parts are timed, so that every call sees the
same beams.

Usage:  python bench/step_profile.py [--H 3] [--v0 0.2] [--warm-steps 500] [--json]
"""

from __future__ import annotations

import argparse
import json
import time


def best_time(fn, calls, repeats):
    """Smallest mean time per call over ``repeats`` rounds of ``calls`` calls [s]."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t) / calls)
    return best


def profile(H, v0, warm_steps, calls, repeats, c=1.5):
    import numba
    from fraglab.engine import RealisationSpec
    from fraglab.engine.model import dynamics as dyn
    from fraglab.engine.model import forces, integrator
    from fraglab.engine.model.contacts import contact_pass
    from fraglab.engine.model.neighbours import build_pairs, max_displacement_sq
    from fraglab.engine.run.realisation import prepare

    numba.set_num_threads(1)
    spec = RealisationSpec.from_dict(
        {"sample": {"L": 30.0, "H": float(H)}, "impact": {"v0": float(v0), "sound_speed": c}, "seed": 1}
    )
    part, beams, *_ = prepare(spec, c)
    sim = dyn.Simulation(part, beams, spec.material, dt=spec.control.dt, zeta_b=spec.control.zeta_b)
    sim.run(warm_steps)
    P, B, C = sim.P, sim.B, sim.pair_state()
    prm = sim.prm._replace(breaking=False)
    pl = sim.pairs
    parts = {
        "kick + drift": lambda: integrator._kick_drift(P, 0.0, 0.0, 1.0),
        "displacement check": lambda: max_displacement_sq(P.pos, C.pos_ref),
        "beam pass": lambda: forces.beam_pass(P, B, prm, 0),
        "gather": lambda: forces.gather(P, B),
        "contacts": lambda: contact_pass(P, B, C, prm, sim.sinks),
        "half kick": lambda: integrator._kick(P, 0.0),
        "pair-list rebuild": lambda: build_pairs(
            P.pos, prm.cutoff, pl.nb_ptr, pl.nb_other, pl.nb_beam, pl.pair_i, pl.pair_j, pl.pair_beam, C.pos_ref
        ),
    }
    times = {
        name: best_time(fn, calls if "rebuild" not in name else max(1, calls // 10), repeats)
        for name, fn in parts.items()
    }
    intact = int(B.intact.sum())
    t_run = best_time(lambda: sim.run(20), 1, repeats) / 20
    return {
        "H": H,
        "v0": v0,
        "particles": part.n,
        "beams": beams.n,
        "intact": intact,
        "pairs": sim.n_pairs,
        "rebuilds_per_step": sim.pair_rebuilds / max(sim.step, 1),
        "parts_us": {k: v * 1e6 for k, v in times.items()},
        "step_us": t_run * 1e6,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--H", type=int, default=3)
    ap.add_argument("--v0", type=float, default=0.2)
    ap.add_argument("--warm-steps", type=int, default=500)
    ap.add_argument("--calls", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    r = profile(a.H, a.v0, a.warm_steps, a.calls, a.repeats)
    if a.json:
        print(json.dumps(r))
        return
    print(
        f"H = {r['H']}, v0 = {r['v0']} c: {r['particles']} spheres, {r['intact']} of {r['beams']} beams intact, "
        f"{r['pairs']} pairs, a rebuild every {1 / max(r['rebuilds_per_step'], 1e-9):.0f} steps"
    )
    for name, us in r["parts_us"].items():
        print(f"  {name:20s} {us:9.1f} us   {us * 1e3 / r['intact']:6.1f} ns per intact beam")
    print(f"  {'whole step':20s} {r['step_us']:9.1f} us   {r['step_us'] * 1e3 / r['intact']:6.1f} ns per intact beam")


if __name__ == "__main__":
    main()
