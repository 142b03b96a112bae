"""One impact realisation end to end: packing, beams, impact, relaxation, fragments.

The phases and the stop rule are :mod:`fraglab.engine.run.stop_rule` (docs/model.md 9).
"""

from __future__ import annotations

import fcntl
import os
import time

import numpy as np

from ..model.beams import make_beams
from ..model.dynamics import Simulation
from ..model.fragments import identify, sample_box
from ..model.state import Particles
from ..result import HISTORY_COLUMNS, RealisationResult
from ..spec import RealisationSpec
from ..version import MODEL_VERSION, engine_source_digest
from .impact import impact_velocities, select_impacted
from .packing import make_packing
from .stop_rule import StopRule

PROGRESS_EVERY = 500  # steps between progress callbacks


def prepare(spec: RealisationSpec, c: float):
    """Packing, beams and impact of ``spec``: returns (particles, beams, group, E_imp, packing)."""
    packing = make_packing(spec.sample, spec.seed, spec.material)
    part = Particles.at_rest(packing.pos, packing.radius, spec.material.rho_p)
    beams = make_beams(part.pos, part.radius, part.mass, part.inertia, part.quat, spec.material, spec.sample.l_cut)
    imp = spec.impact
    group = select_impacted(part.pos, part.radius, imp.face, imp.neighbours, beams.i, beams.j, imp.group_radius)
    part.vel[group] = impact_velocities(part.pos, part.mass, group, imp.v0 * c, imp.direction)
    e_imp = 0.5 * float((part.mass[group] * (part.vel[group] ** 2).sum(axis=1)).sum())
    return part, beams, group, e_imp, packing


def run_realisation(
    spec: RealisationSpec, progress=None, snapshot=None, snapshot_every=500, tally_contacts=False
) -> RealisationResult:
    """Run ``spec`` to relaxation; a pure function of the spec (bit-identical on one build).

    ``progress``, if given, is called every PROGRESS_EVERY steps with a dict
    (step, t, n_broken, e_kin, e_el, phase); raising RunCancelled in it stops the run.
    ``snapshot(sim, pos0, final)``, if given, is called at t = 0, about every
    ``snapshot_every`` steps and once at the end (final = True); it must not modify the state.
    ``tally_contacts``: keep the per-sphere contact ledger for the snapshots (the diagnosis,
    :mod:`fraglab.engine.run.diagnosis`; the result is the same bits either way).
    """
    spec.validate()
    from .soundspeed import spec_sound_speed

    c = spec_sound_speed(spec)
    wall0 = t_prep = time.perf_counter()  # the wall time leaves out a one-off measurement of c
    cpu0 = time.process_time()  # the core-seconds, which a loaded machine does not inflate
    part, beams, group, e_imp, packing = prepare(spec, c)
    pos0 = part.pos.copy()
    ctl = spec.control
    sim = Simulation(
        part,
        beams,
        spec.material,
        dt=ctl.dt,
        zeta_b=ctl.zeta_b,
        skin=ctl.skin,
        breaking=True,
        tally_contacts=tally_contacts,
    )
    t_sim = time.perf_counter()
    rule = StopRule(sim, ctl, spec.sample.L, c, e_imp)
    next_progress = PROGRESS_EVERY
    next_snapshot = snapshot_every
    if snapshot is not None:
        snapshot(sim, pos0, False)
    while True:
        ek, el, fbmax = rule.advance()
        if rule.settled(el, fbmax):
            break
        if progress is not None and sim.step >= next_progress:
            next_progress += PROGRESS_EVERY
            progress(
                {
                    "step": sim.step,
                    "t": sim.t,
                    "n_broken": sim.n_broken,
                    "e_kin": ek,
                    "e_el": el,
                    "phase": rule.phase,
                    "max_steps": rule.max_steps,
                }
            )
        if snapshot is not None and sim.step >= next_snapshot:
            next_snapshot += snapshot_every
            snapshot(sim, pos0, False)
        if rule.capped(el, fbmax):
            break
    if snapshot is not None:
        snapshot(sim, pos0, True)
    t_frag = time.perf_counter()
    frags = identify(pos0, part.mass, beams.i, beams.j, beams.intact, ctl.delta_bb, ctl.class_rule)
    broken = np.flatnonzero(sim.break_step >= 0)
    order = np.lexsort((broken, sim.break_step[broken]))
    broken = broken[order]
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    return RealisationResult(
        spec_hash=spec.spec_hash(),
        model_version=MODEL_VERSION,
        seed=spec.seed,
        n_particles=part.n,
        n_beams=beams.n,
        n_broken=sim.n_broken,
        n_impacted=int(group.size),
        total_mass=float(part.mass.sum()),
        mean_particle_mass=float(part.mass.mean()),
        packing_fraction=packing.packing_fraction,
        sound_speed=float(c),
        steps=sim.step,
        relaxed=rule.relaxed,
        stop_reason=rule.stop_reason,
        wall_time=wall,
        cpu_time=cpu,
        engine_digest=engine_source_digest(),
        fragment_mass=frags.mass,
        fragment_size=frags.size,
        fragment_class=frags.cls,
        fragment_bbox=frags.bbox,
        fragment_com=frags.com,
        impact_site=tuple(float(v) for v in pos0[group[0]]),
        impact_face=spec.impact.face,
        energy_history=np.array(rule.history, dtype=np.float64).reshape(-1, len(HISTORY_COLUMNS)),
        break_step=sim.break_step[broken].astype(np.int64),
        break_beam=broken.astype(np.int64),
        break_mode=sim.break_mode[broken].astype(np.int8),
        sample_bbox=tuple(float(v) for v in sample_box(pos0)),
        broken_in_relaxation=(sim.n_broken - rule.broken_at_switch) if rule.phase == 1 else 0,
        timings={
            "packing_and_beams": t_sim - t_prep,
            "dynamics": t_frag - t_sim,
            "fragments": time.perf_counter() - t_frag,
            "packing_cached": packing.build_time == 0.0,
            "pair_rebuilds": sim.pair_rebuilds,
        },
        e_imp=e_imp,
        e_kin_final=float(ek),
        e_el_final=float(el),
        **_ledger_fields(sim),
    )


def _ledger_fields(sim) -> dict:
    names = ("e_beam_dashpots", "e_contact_normal", "e_contact_friction", "e_relax_damping", "e_broken_beams")
    return dict(zip(names, sim.ledger()))


def warm_up() -> None:
    """Compile (or load from Numba's cache) every kernel a realisation uses, with a tiny run.

    Call it in a parent process before starting worker processes that share one cache
    directory, so that the workers only read the cache and never write it at once.
    Processes that warm up at the same time take turns (an exclusive lock on a file in
    Numba's cache directory), so a cold cache is written by one process at a time."""
    tiny = RealisationSpec.from_dict(
        {
            "sample": {"L": 4.0, "H": 3.0},
            "impact": {"v0": 0.3, "sound_speed": 1.5},
            "control": {"max_steps": 60},
            "seed": 0,
        }
    )
    cache = os.environ.get("NUMBA_CACHE_DIR") or "."
    os.makedirs(cache, exist_ok=True)
    with open(os.path.join(cache, ".fraglab-warm-up.lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        run_realisation(tiny)
