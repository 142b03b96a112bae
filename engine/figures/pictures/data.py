"""What the pictures draw: the reassembled plate of one realisation and, for the
animation, frames of its breakup (docs/python-api.md, "Pictures of the fragments").

The positions are the packing's (a pure function of the seed, cached by
:mod:`fraglab.engine.run.packing`); the fragment of every sphere is either read from a
results file that kept it (``fragment_labels``, docs/results-format.md) or recomputed
by running the realisation again: ``run_realisation`` is deterministic, so the
recomputation gives the same fragments bit for bit, which :func:`check_same` verifies
against the stored fragment masses before anything is drawn.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...io.vtk_snapshots import beam_strain
from ...model.dynamics import Particles
from ...model.fragments import Fragments, from_components, identify, sample_box
from ...run.impact import select_impacted
from ...run.packing import make_packing
from ...run.realisation import run_realisation
from ...spec import RealisationSpec

#: Frames kept for the animation: at most this many over the dynamic phase (2 L/c), plus the last.
MAX_FRAMES = 36


@dataclass(frozen=True)
class Plate:
    """One realisation reassembled: every sphere at its t = 0 position with its fragment.

    ``fragments`` is :class:`fraglab.engine.model.fragments.Fragments` (labels sorted by
    decreasing fragment mass: label 0 is the largest fragment); ``site`` the centre of the
    sphere the projectile hits (docs/model.md 7); lengths in <d>.  ``origin`` names the
    realisation as its user knows it (:func:`sweep_origin`: the sweep's seed and the
    realisation's index) where the spec's seed is one derived from them.
    """

    spec: RealisationSpec
    pos0: np.ndarray  # (N, 3)
    radius: np.ndarray  # (N,)
    mass: np.ndarray  # (N,) [rho_p <d>^3]
    fragments: Fragments
    site: np.ndarray  # (3,)
    origin: str = ""

    @property
    def labels(self) -> np.ndarray:
        return self.fragments.labels

    @property
    def sample_bbox(self) -> np.ndarray:
        return sample_box(self.pos0)

    @property
    def title(self) -> str:
        s = self.spec
        return (
            f"L = {s.sample.L:g}, H = {s.sample.H:g} <d>, v0 = {s.impact.v0:g} c, {self.origin or f'seed {s.seed}'}: "
            f"{self.fragments.n} fragments"
        )


def sweep_origin(sweep_seed: int, realisation: int) -> str:
    """A sweep's realisation as its user names it (``Plate.origin``): its spec's seed is derived
    from these two (:func:`fraglab.engine.run.sweepgrid.realisation_seed`), 19 digits nobody typed."""
    return f"sweep seed {sweep_seed}, realisation {realisation}"


@dataclass(frozen=True)
class Frames:
    """Snapshots of the breakup: times [t0], positions (F, N, 3), the axial strain
    (l - l0)/l0 and the intact flag of every beam (F, B), the beams' end indices (B,)."""

    t: np.ndarray
    pos: np.ndarray
    strain: np.ndarray
    intact: np.ndarray
    beam_i: np.ndarray
    beam_j: np.ndarray


def impact_site(spec: RealisationSpec, pos0, radius) -> np.ndarray:
    """Centre of the sphere the projectile hits (docs/model.md 7, step 3)."""
    return pos0[select_impacted(pos0, radius, spec.impact.face, "contact")[0]].copy()


def _particles(spec: RealisationSpec):
    packing = make_packing(spec.sample, spec.seed, spec.material)
    return Particles.at_rest(packing.pos, packing.radius, spec.material.rho_p)


def plate_from_labels(spec: RealisationSpec, labels) -> Plate:
    """The plate of ``spec`` with stored per-sphere fragment ``labels`` (no simulation)."""
    part = _particles(spec)
    labels = np.asarray(labels, np.int64)
    if labels.shape != (part.n,):
        raise ValueError(
            f"fragment_labels has {labels.size} entries but the packing of seed {spec.seed} has "
            f"{part.n} spheres: the labels belong to another realisation"
        )
    frags = from_components(part.pos, part.mass, labels, spec.control.delta_bb, spec.control.class_rule)
    return Plate(spec, part.pos, part.radius, part.mass, frags, impact_site(spec, part.pos, part.radius))


def recompute(spec: RealisationSpec, *, frames: bool = False, progress=None):
    """Run ``spec`` again and return ``(plate, result, frames)`` (``frames`` None unless asked).

    The fragments are :func:`fraglab.engine.model.fragments.identify` of the final beam state, as
    in ``run_realisation``; the frames are taken about every (2 L/c) / MAX_FRAMES, so that the
    dynamic phase, where the plate breaks, fills the animation.
    """
    spec.validate()
    state: dict = {"t": [], "pos": [], "strain": [], "intact": []}

    def snap(sim, pos0, final):
        b, p = sim.b, sim.p
        if final:
            state["final"] = (pos0.copy(), p.radius.copy(), p.mass.copy(), b.i.copy(), b.j.copy(), b.intact.copy())
        if frames and (len(state["t"]) < MAX_FRAMES or final) and (not state["t"] or sim.t > state["t"][-1]):
            state["t"].append(sim.t)
            state["pos"].append(p.pos.astype(np.float32))
            state["strain"].append(beam_strain(p.pos, b).astype(np.float32))
            state["intact"].append(b.intact != 0)
            state["ij"] = (b.i.copy(), b.j.copy())

    every = _frame_every(spec) if frames else 10**9
    result = run_realisation(spec, progress=progress, snapshot=snap, snapshot_every=every)
    pos0, radius, mass, bi, bj, intact = state["final"]
    frags = identify(pos0, mass, bi, bj, intact, spec.control.delta_bb, spec.control.class_rule)
    plate = Plate(spec, pos0, radius, mass, frags, impact_site(spec, pos0, radius))
    fr = None
    if frames:
        fr = Frames(
            np.array(state["t"]),
            np.stack(state["pos"]),
            np.stack(state["strain"]),
            np.stack(state["intact"]),
            *state["ij"],
        )
    return plate, result, fr


def _frame_every(spec: RealisationSpec) -> int:
    """Steps between frames: the dynamic phase (2 L/c) in MAX_FRAMES - 1 frames."""
    from ...run.soundspeed import spec_sound_speed

    c = spec_sound_speed(spec)
    steps = 2.0 * spec.sample.L / c / spec.control.dt
    return max(10, int(steps / (MAX_FRAMES - 1)))


class NotTheStoredResult(RuntimeError):
    """The fragments drawn differ from the stored ones (another model, or other labels)."""


def check_same(plate: Plate, fragment_mass, what: str) -> None:
    """Raise :class:`NotTheStoredResult` unless ``plate``'s fragment masses equal
    ``fragment_mass`` (sorted decreasing, as stored) exactly."""
    stored = np.asarray(fragment_mass, np.float64)
    if stored.shape != plate.fragments.mass.shape or not np.array_equal(stored, plate.fragments.mass):
        raise NotTheStoredResult(
            f"the fragments of seed {plate.spec.seed} ({plate.fragments.n}) differ from those of {what} "
            f"({stored.size}): the result was computed by another model version or for another spec"
        )
