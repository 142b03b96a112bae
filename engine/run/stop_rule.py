"""The phases and the stop rule of one run (docs/model.md 9).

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

import math

import numpy as np

from ..result import HISTORY_COLUMNS
from ..spec import SimulationDiverged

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


class StopRule:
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
