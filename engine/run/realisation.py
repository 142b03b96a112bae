"""One impact realisation end to end: packing, beams, impact, relaxation, fragments.

Stopping (docs/model.md 9):
* dynamic phase with zeta_b = control.zeta_b; when no beam has broken for
  n_quiet steps and t >= 2 L/c, or at the latest when the dynamic phase has lasted
  t_max_crossings L/c (a forced switch, named in stop_reason), switch to the
  relaxation phase (zeta_b_relax and fragment-frame damping at control.gamma_relax,
  docs/model.md 9.4); breaking stays active;
* stop ("relaxed") when, in the relaxation phase, no beam has broken for n_quiet
  steps and either (A) E_el < e_el_rel E_imp and max f_b < fb_max (stress free), or
  (B) the last n_quiet steps were static in the fragments' frames (E_el changed, and
  the dampers and contacts dissipated, less than e_el_rel E_imp) with max f_b < 1:
  a steady residual stress, named in stop_reason (see :func:`steady`);
* caps (docs/model.md 9.6): the relaxation phase may last t_relax_max from the
  switch, the whole run control.max_steps steps; a run that reaches a cap is returned
  with relaxed = False and stop_reason "not relaxed: ..." (never silent).
Energies and stop conditions are evaluated every ``control.energy_interval``
steps.  Divergence (a non-finite state, or a total mechanical energy above twice
its value at t = 0: the system has no energy source after the impact and only
dissipates) raises SimulationDiverged naming the step.  An unstable step
also breaks beams, which removes energy, so a moderately too large dt can show up
as sudden total breakage rather than energy growth: keep dt well below the
stability limit (~0.3 t0, docs/model.md 6.3).
"""

from __future__ import annotations

import fcntl
import math
import os
import time

import numpy as np

from ..model.beams import make_beams
from ..model.dynamics import Simulation
from ..model.fragments import identify, sample_box
from ..model.state import Particles
from ..result import HISTORY_COLUMNS, RealisationResult
from ..spec import RealisationSpec, SimulationDiverged
from ..version import MODEL_VERSION, engine_source_digest
from .impact import impact_velocities, select_impacted
from .packing import make_packing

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


#: Ledger columns of the history that dissipate inside or between fragments (docs/model.md 9.7).
_DISSIPATION = slice(HISTORY_COLUMNS.index("W_beam_dashpots"), HISTORY_COLUMNS.index("E_broken_beams"))
_E_EL = HISTORY_COLUMNS.index("E_el")


def steady(history, fb_history, window, t_from, tol) -> bool:
    """Whether the last ``window`` of time [t0], all of it after ``t_from``, was static in the
    fragments' frames (docs/model.md 9.5, stop condition B): E_el varied by less than ``tol``,
    the dampers and contacts dissipated less than ``tol`` in it, and the largest breaking index
    max f_b did not grow (by more than 0.01).

    ``history`` is the list of energy-history rows (``HISTORY_COLUMNS``), ``fb_history`` the
    max f_b of each row.  A damaged fragment
    can hold a self-equilibrated residual stress (crushed contacts inside it, pressing on
    intact beams) that no damping removes; this condition ends such runs, while a fragment
    that still rings keeps dissipating and changing E_el.
    """
    now = history[-1]
    t_start = now[0] - window
    if t_start < t_from:
        return False
    k = len(history) - 1
    while k > 0 and history[k][0] > t_start:
        k -= 1
    then = history[k]
    e_el = [row[_E_EL] for row in history[k:]]
    d_el = max(e_el) - min(e_el)
    d_w = sum(now[_DISSIPATION]) - sum(then[_DISSIPATION])
    return d_el < tol and d_w < tol and fb_history[-1] <= fb_history[k] + 0.01


class _StopRule:
    """The phases and the stop rule of one run (docs/model.md 9): the dynamic phase until the
    body is quiet after t = 2 L / c (or its cap), then the relaxation phase until the elastic
    energy is spent, the stress is steady, or the step cap is reached."""

    def __init__(self, sim, ctl, L: float, c: float, e_imp: float):
        self.sim, self.ctl, self.e_imp = sim, ctl, e_imp
        self.t_switch = 2.0 * L / c
        self.dynamic_steps, self.relax_steps, self.hard_cap = ctl.step_caps(L, c)
        self.max_steps = min(self.dynamic_steps, self.hard_cap)  # after the switch: switch step + relax_steps
        ek0, el0, _ = sim.energies()
        self.e_start = ek0 + el0
        self.history = [(0.0, ek0, el0, sim.n_broken, 0, *sim.ledger())]
        self.fb_history = [0.0]
        self.phase = 0
        self.switch_t = math.inf
        self.broken_at_switch = 0
        self.forced = ""
        self.relaxed = False
        self.stop_reason = ""

    def advance(self) -> tuple[float, float, float]:
        """One energy interval of steps: (E_kin, E_el, max f_b) after it, the history booked;
        SimulationDiverged if the energy is not finite or has doubled."""
        sim, ctl = self.sim, self.ctl
        sim.run(min(ctl.energy_interval, self.max_steps - sim.step))
        ek, el, fbmax = sim.energies()
        self.history.append((sim.t, ek, el, sim.n_broken, self.phase, *sim.ledger()))
        self.fb_history.append(fbmax)
        etot = ek + el
        if not (math.isfinite(etot) and np.isfinite(sim.p.pos).all()) or etot > 2.0 * self.e_start:
            raise SimulationDiverged(
                f"integration diverged at step {sim.step} (t = {sim.t:.4g} t0): total energy {etot:.4g} "
                f"vs {self.e_start:.4g} at t = 0; the time step dt = {ctl.dt} is likely too large for the "
                f"stiffness (try a smaller control.dt)"
            )
        return ek, el, fbmax

    def quiet(self) -> int:
        return self.sim.step - max(self.sim.last_break, 0)

    def settled(self, el: float, fbmax: float) -> bool:
        """Switch to the relaxation phase when due; True when the run has relaxed (stop_reason set)."""
        sim, ctl = self.sim, self.ctl
        quiet = self.quiet()
        if self.phase == 0 and ((quiet >= ctl.n_quiet and sim.t >= self.t_switch) or sim.step >= self.dynamic_steps):
            if quiet < ctl.n_quiet or sim.t < self.t_switch:
                self.forced = f"; switch forced at the dynamic cap (step {sim.step}, quiet {quiet} steps)"
            self.phase = 1
            self.switch_t = sim.t
            self.broken_at_switch = sim.n_broken
            sim.set_damping(ctl.zeta_b_relax)
            sim.set_fragment_damping(ctl.gamma_relax)
            self.max_steps = min(sim.step + self.relax_steps, self.hard_cap)
        elif self.phase == 1 and quiet >= ctl.n_quiet and el < ctl.e_el_rel * self.e_imp and fbmax < ctl.fb_max:
            self.relaxed = True
            self.stop_reason = "relaxed" + self.forced
        elif (
            self.phase == 1
            and quiet >= ctl.n_quiet
            and fbmax < 1.0
            and steady(self.history, self.fb_history, ctl.n_quiet * ctl.dt, self.switch_t, ctl.e_el_rel * self.e_imp)
        ):
            self.relaxed = True
            self.stop_reason = (
                f"relaxed: steady residual stress (E_el/E_imp = {el / self.e_imp:.3g}, "
                f"max f_b = {fbmax:.3g})" + self.forced
            )
        return self.relaxed

    def capped(self, el: float, fbmax: float) -> bool:
        """True at the step cap (stop_reason set: not relaxed)."""
        if self.sim.step < self.max_steps:
            return False
        self.stop_reason = (
            f"not relaxed: step cap {self.max_steps} reached (phase {self.phase}, "
            f"E_el/E_imp = {el / self.e_imp:.3g}, max f_b = {fbmax:.3g}, quiet {self.quiet()} steps)" + self.forced
        )
        return True


def run_realisation(spec: RealisationSpec, progress=None, snapshot=None, snapshot_every=500) -> RealisationResult:
    """Run ``spec`` to relaxation; a pure function of the spec (bit-identical on one build).

    ``progress``, if given, is called every PROGRESS_EVERY steps with a dict
    (step, t, n_broken, e_kin, e_el, phase); raising RunCancelled in it stops the run.
    ``snapshot(sim, pos0, final)``, if given, is called at t = 0, about every
    ``snapshot_every`` steps and once at the end (final = True); it must not modify the state.
    """
    spec.validate()
    from .soundspeed import spec_sound_speed

    c = spec_sound_speed(spec)
    wall0 = t_prep = time.perf_counter()  # the wall time leaves out a one-off measurement of c
    cpu0 = time.process_time()  # the core-seconds, which a loaded machine does not inflate
    part, beams, group, e_imp, packing = prepare(spec, c)
    pos0 = part.pos.copy()
    ctl = spec.control
    sim = Simulation(part, beams, spec.material, dt=ctl.dt, zeta_b=ctl.zeta_b, skin=ctl.skin, breaking=True)
    t_sim = time.perf_counter()
    rule = _StopRule(sim, ctl, spec.sample.L, c, e_imp)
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
