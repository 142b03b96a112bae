"""``fraglab diagnose``: where the impact's energy goes, ring by ring from the impact site, and how
the pulse travels (:mod:`fraglab.engine.run.diagnosis`), for the realisations of a small grid
with the seeds a sweep of the same grid would use; writes OUT/diagnosis.json and OUT/diagnosis.png."""

from __future__ import annotations

import json
import logging
import os
from concurrent.futures import ProcessPoolExecutor

from fraglab.engine import SpecError

from .grid_flags import GRID_FLAGS, add_grid_flags, grid_from_args
from .sweep_cmd import run_refusing

log = logging.getLogger(__name__)
#: at most this many realisations in one diagnosis (each is a whole run with its ledger)
MAX_REALISATIONS = 64


def _one(task):
    from fraglab.engine.run.diagnosis import diagnose, summarise

    H, v0, r, spec, ring, every = task
    result, series = diagnose(spec, ring=ring, every=every)
    return {
        "H": H,
        "v0": v0,
        "realisation": r,
        "seed": spec.seed,
        "n_fragments": int(result.fragment_mass.size),
        "largest_fraction": float(result.fragment_mass.max() / result.total_mass) if result.fragment_mass.size else 0.0,
        "broken_fraction": float(result.n_broken / max(result.n_beams, 1)),
        "result": result,
        "diagnosis": summarise(series),
    }


def cmd_diagnose(args) -> int:
    return run_refusing(args, lambda: _diagnose(args))


def _diagnose(args) -> int:
    from fraglab.engine.figures.diagnosis import diagnosis_figure
    from fraglab.engine.jsonutil import jsonable
    from fraglab.engine.run.diagnosis import by_point
    from fraglab.engine.run.sweepgrid import SweepSpec

    d = grid_from_args({}, args)
    for key in ("thicknesses", "velocities"):
        if key not in d:
            raise SpecError(f"{GRID_FLAGS[key]} is required")
    d.setdefault("realisations", 1)
    sweep = SweepSpec.from_dict(d).validate()
    n = len(sweep.thicknesses) * len(sweep.velocities) * sweep.realisations
    if n > MAX_REALISATIONS:
        raise SpecError(f"the grid has {n} realisations: a diagnosis takes at most {MAX_REALISATIONS}")
    if not args.ring > 0:
        raise SpecError(f"--ring = {args.ring}: must be > 0 (<d>)")
    if not 1 <= args.every <= 10000:
        raise SpecError(f"--every = {args.every}: must be an integer in [1, 10000] (steps)")
    if not 1 <= args.jobs <= 4096:
        raise SpecError(f"--jobs = {args.jobs}: must be an integer in [1, 4096]")
    tasks = [(H, v0, r, spec, args.ring, args.every) for H, v0, r, spec in sweep.tasks()]
    with ProcessPoolExecutor(args.jobs) as pool:
        runs = []
        for run in pool.map(_one, tasks):
            log.info("H = %g, v0 = %g c, realisation %d: done", run["H"], run["v0"], run["realisation"])
            runs.append(run)
    points = by_point(runs)
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "diagnosis.json")
    with open(path + ".tmp", "w") as f:
        json.dump(jsonable({"sweep": d, "points": points}), f, indent=1)
    os.replace(path + ".tmp", path)
    diagnosis_figure(points).savefig(os.path.join(args.out, "diagnosis.png"), dpi=120)
    print(f"wrote {path} and {os.path.join(args.out, 'diagnosis.png')}")
    return 0


def register(sub) -> None:
    p = sub.add_parser(
        "diagnose",
        help="where the impact's energy goes, ring by ring, and how the pulse travels",
        description="Run each realisation of the grid (the seeds of a sweep of the same grid) with the "
        "contact ledger on and read it in rings of r_plane around the impact site: the energy dissipated "
        "by contact damping, contact friction, beam dashpots and released by broken beams, the touching "
        "and sliding contacts, the pulse's largest speed and strain. Writes OUT/diagnosis.json and "
        "OUT/diagnosis.png; the destroyed zone r_d of each point splits its ledger inside and outside.",
    )
    add_grid_flags(p)
    p.add_argument("-o", "--out", required=True, help="output directory (created)")
    p.add_argument("--ring", type=float, default=1.0, help="width of the rings of r_plane [<d>] (default 1)")
    p.add_argument("--every", type=int, default=50, help="steps between readings (default 50)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    p.set_defaults(func=cmd_diagnose)
