"""A bonded packing in motion (docs/model.md 4-6): :class:`Simulation` puts the particles, the
beams and the material into the states of :mod:`fraglab.engine.model.state` and runs them with the one
integrator (:class:`~fraglab.engine.model.integrator.Stepper`, free space: no gravity, no walls), with
the energies and the ledger a realisation books.

Every dissipated or released energy is booked (``sinks`` and the per-beam ``w_damp``,
``e_break``) for the energy budget of a realisation.  Determinism: beam forces are computed
per beam (in parallel) into per-beam arrays and gathered per particle in a fixed (beam index)
order; contacts are summed serially (:mod:`fraglab.engine.model.forces`).  The result is
bit-identical whatever the number of Numba threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..spec import ControlSpec
from .beam_block import beam_energy
from .beams import BeamArrays
from .integrator import Stepper
from .state import SINK_FRICTION, SINK_NORMAL, SINK_RELAX, Particles, beam_state, particle_state, step_params


@njit(cache=True, error_model="numpy")
def _kinetic_and_beams(P, B, prm):
    """(E_kin, beam elastic energy, max f_b over intact beams) of the current state."""
    vel = P.vel
    omg = P.omg
    mass = P.mass
    inertia = P.inertia
    ek = 0.0
    for p in range(vel.shape[0]):
        ek += 0.5 * mass[p] * (vel[p, 0] ** 2 + vel[p, 1] ** 2 + vel[p, 2] ** 2)
        ek += 0.5 * inertia[p] * (omg[p, 0] ** 2 + omg[p, 1] ** 2 + omg[p, 2] ** 2)
    eb, fbmax = beam_energy(P, B, prm)
    return ek, eb, fbmax


class Simulation(Stepper):
    """A bonded packing in free space, ready to step.

    Parameters
    ----------
    particles, beams : the struct-of-arrays state (modified in place).
    material : MaterialSpec (Hertz constants, breaking thresholds).
    dt : time step [t0]; zeta_b : beam damping ratio; skin : Verlet skin [<d>].
    breaking : evaluate the breaking rule (False for wave-speed and conservation tests).
    tally_contacts : keep the per-sphere contact ledger (``state.TALLY_*``: the diagnosis).
    """

    def __init__(
        self,
        particles: Particles,
        beams: BeamArrays,
        material,
        dt=ControlSpec.dt,
        zeta_b=ControlSpec.zeta_b,
        skin=ControlSpec.skin,
        breaking=True,
        tally_contacts=False,
    ):
        self.p = particles
        self.b = beams
        cutoff = 2.0 * float(particles.radius.max()) + skin
        prm = step_params(material, dt=dt, zeta_b=zeta_b, cutoff=cutoff, skin=skin, breaking=breaking)
        super().__init__(particle_state(particles, tally_contacts), beam_state(beams, particles.n), prm, skin)

    @property
    def break_step(self) -> np.ndarray:
        """Step at which each beam broke (-1: intact)."""
        return self.B.break_step

    @property
    def break_mode(self) -> np.ndarray:
        """0 stretching, 1 bending dominated, -1 intact."""
        return self.B.break_mode

    def set_damping(self, zeta_b: float) -> None:
        self.prm = self.prm._replace(zeta_b=float(zeta_b))

    def energies(self):
        """(E_kin, E_el, max f_b) of the current state; E_el = beam + Hertz energies (docs/model.md 9.5)."""
        ek, eb, fbmax = _kinetic_and_beams(self.P, self.B, self.prm)
        return ek, eb + self.contact_energy, fbmax

    def ledger(self):
        """Energy dissipated or released so far (docs/model.md 9.7, energy budget):
        (beam dashpots, contact normal damping, contact friction, fragment-frame damping,
        elastic energy of broken beams)."""
        return (
            float(self.B.w_damp.sum()),
            float(self.sinks[SINK_NORMAL]),
            float(self.sinks[SINK_FRICTION]),
            float(self.sinks[SINK_RELAX]),
            float(self.B.e_break.sum()),
        )

    def momentum(self):
        """Total linear momentum and angular momentum about the origin."""
        p = self.p
        lin = (p.mass[:, None] * p.vel).sum(axis=0)
        ang = (np.cross(p.pos, p.mass[:, None] * p.vel) + p.inertia[:, None] * p.omega).sum(axis=0)
        return lin, ang
