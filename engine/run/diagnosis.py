"""Where the impact's energy goes, and how the pulse travels (docs/calibration.md, the diagnosis
of model 7; ``fraglab diagnose``).

A realisation is run with the per-sphere contact ledger on (:data:`fraglab.engine.model.state.TALLY_COLUMNS`:
the result is the same bits as without it), and every ``every`` steps the plate is read in rings
of ``ring`` <d> of r_plane, the distance in the plane of the plate (x, y) of a sphere's t = 0
centre from the impact site (the selected sphere's t = 0 centre, docs/model.md 7):

* the ledger of each ring so far: the energy dissipated by contact normal damping and by contact
  friction (half of each pair's to each of its spheres), by the beams' dashpots and released by
  broken beams (a beam belongs to the ring of its t = 0 midpoint), and the kinetic energy now;
* the touching unbonded contacts of its spheres and how many of them slide (|F_t| = mu F_n),
  each pair counted half at each sphere;
* the pulse: the largest speed of a sphere of the ring (the impacted group left out) and the
  largest axial strain |l - l0| / l0 of an intact beam of the ring.

Energies are in units of E_imp. The sums over rings equal the realisation's own ledger
(tests/test_diagnosis.py); the fragment-frame damping of the relaxation phase is booked whole
by the realisation, not by ring.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model.state import TALLY_FRICTION, TALLY_NORMAL, TALLY_SLIDING, TALLY_TOUCHING
from ..result import RealisationResult
from ..spec import RealisationSpec
from .impact import select_impacted
from .realisation import run_realisation

#: what is booked per ring at every sample (the columns of :attr:`RingSeries.values`)
RING_QUANTITIES = (
    "W_contact_normal",
    "W_contact_friction",
    "W_beam_dashpots",
    "E_broken_beams",
    "E_kin",
    "contacts_touching",
    "contacts_sliding",
    "max_speed",
    "max_strain",
)

#: the ledger's parts: per ring in :func:`summarise`, inside and outside r_d in :func:`by_point`
LEDGER = ("W_contact_normal", "W_contact_friction", "W_beam_dashpots", "E_broken_beams", "E_kin")


@dataclass
class RingSeries:
    """One realisation read in rings: ``t`` (S,) [t0], ``values`` (S, rings, quantities of
    :data:`RING_QUANTITIES`), the ring edges [<d>], the spheres per ring, E_imp and the speed
    v_imp of the impacted group."""

    ring: float
    edges: np.ndarray
    spheres: np.ndarray
    e_imp: float = 0.0  # the realisation's, set when it has run
    v_imp: float = 0.0  # v0 c
    t: list = field(default_factory=list)
    values: list = field(default_factory=list)

    def as_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.t), np.asarray(self.values)


class _Reader:
    """The snapshot callback of :func:`run_realisation` that books :class:`RingSeries`."""

    def __init__(self, spec: RealisationSpec, ring: float):
        self.spec, self.ring = spec, ring
        self.series: RingSeries | None = None

    def _start(self, sim, pos0):
        imp = self.spec.impact
        b = sim.b
        group = select_impacted(pos0, sim.p.radius, imp.face, imp.neighbours, b.i, b.j, imp.group_radius)
        site = pos0[group[0]]
        r = np.hypot(pos0[:, 0] - site[0], pos0[:, 1] - site[1])
        mid = 0.5 * (pos0[b.i] + pos0[b.j])
        r_beam = np.hypot(mid[:, 0] - site[0], mid[:, 1] - site[1])
        n = int(np.floor(max(r.max(), r_beam.max()) / self.ring)) + 1
        self.sphere_ring = np.minimum((r / self.ring).astype(np.int64), n - 1)
        self.beam_ring = np.minimum((r_beam / self.ring).astype(np.int64), n - 1)
        self.moving = np.ones(r.size, bool)
        self.moving[group] = False
        self.series = RingSeries(
            ring=self.ring, edges=np.arange(n + 1) * self.ring, spheres=np.bincount(self.sphere_ring, minlength=n)
        )

    def __call__(self, sim, pos0, final):
        if self.series is None:
            self._start(sim, pos0)
        s = self.series
        n = s.spheres.size
        p, B = sim.p, sim.B
        tally = sim.P.contact_tally
        ring_sum = lambda w, where=self.sphere_ring: np.bincount(where, weights=w, minlength=n)
        speed = np.sqrt((p.vel**2).sum(axis=1))
        strain = np.abs(np.linalg.norm(p.pos[B.j] - p.pos[B.i], axis=1) / sim.b.l0 - 1.0) * (B.intact != 0)
        e_kin = 0.5 * (p.mass * (p.vel**2).sum(axis=1) + p.inertia * (p.omega**2).sum(axis=1))
        row = np.stack(
            [
                ring_sum(tally[:, TALLY_NORMAL]),
                ring_sum(tally[:, TALLY_FRICTION]),
                ring_sum(B.w_damp, self.beam_ring),
                ring_sum(B.e_break, self.beam_ring),
                ring_sum(e_kin),
                ring_sum(0.5 * tally[:, TALLY_TOUCHING]),
                ring_sum(0.5 * tally[:, TALLY_SLIDING]),
                _ring_max(speed * self.moving, self.sphere_ring, n),
                _ring_max(strain, self.beam_ring, n),
            ],
            axis=1,
        )
        s.t.append(sim.t)
        s.values.append(row)


def _ring_max(values: np.ndarray, ring: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros(n)
    np.maximum.at(out, ring, values)
    return out


def diagnose(spec: RealisationSpec, ring: float = 1.0, every: int = 50) -> tuple[RealisationResult, RingSeries]:
    """Run ``spec`` with the contact ledger and read it in rings of ``ring`` <d> every ``every``
    steps (module doc); returns the realisation's result (the same as without the diagnosis) and
    its :class:`RingSeries`."""
    if not ring > 0:
        raise ValueError(f"ring = {ring!r}: must be > 0 (<d>)")
    if not (isinstance(every, int) and every >= 1):
        raise ValueError(f"every = {every!r}: must be an integer >= 1 (steps)")
    reader = _Reader(spec, float(ring))
    result = run_realisation(spec, snapshot=reader, snapshot_every=every, tally_contacts=True)
    series = reader.series
    assert series is not None  # the first snapshot is at t = 0
    series.e_imp, series.v_imp = result.e_imp, spec.impact.v0 * result.sound_speed
    return result, series


def summarise(series: RingSeries) -> dict:
    """The diagnosis of one realisation as plain data: per ring, the final ledger and E_kin
    (fractions of E_imp), the pulse (the largest speed over time, and v_imp, and the largest strain),
    the contacts at the time of their largest number; and the totals over time."""
    t, v = series.as_arrays()
    q = {name: k for k, name in enumerate(RING_QUANTITIES)}
    final = v[-1]
    e = series.e_imp
    peak = int(np.argmax(v[:, :, q["contacts_touching"]].sum(axis=1)))

    return {
        "ring": series.ring,
        "r": (0.5 * (series.edges[:-1] + series.edges[1:])).tolist(),
        "spheres": series.spheres.tolist(),
        "E_imp": e,
        "v_imp": series.v_imp,
        "final": {name: (final[:, q[name]] / e).tolist() for name in LEDGER},
        "max_speed": v[:, :, q["max_speed"]].max(axis=0).tolist(),
        "max_strain": v[:, :, q["max_strain"]].max(axis=0).tolist(),
        "contacts_at_peak": {
            "t": float(t[peak]),
            "touching": v[peak, :, q["contacts_touching"]].tolist(),
            "sliding": v[peak, :, q["contacts_sliding"]].tolist(),
        },
        "time": {
            "t": t.tolist(),
            **{name: (v[:, :, q[name]].sum(axis=1) / e).tolist() for name in LEDGER},
            "contacts_touching": v[:, :, q["contacts_touching"]].sum(axis=1).tolist(),
            "contacts_sliding": v[:, :, q["contacts_sliding"]].sum(axis=1).tolist(),
        },
    }


def by_point(runs: list[dict]) -> list[dict]:
    """Group diagnosed realisations (dicts with ``H``, ``v0``, ``result`` and ``diagnosis``, the
    :func:`summarise` of each) by point; each point gets the radius r_d of its destroyed zone from
    its fragments (:func:`fraglab.engine.analysis.regions.destroyed_zone`) and the mean ledger, as
    fractions of E_imp, inside r < r_d and outside (rings split at their centres)."""
    from ..analysis.point import as_points
    from ..analysis.regions import destroyed_zone

    groups: dict[tuple, list[dict]] = {}
    for run in runs:
        groups.setdefault((run["H"], run["v0"]), []).append(run)
    out = []
    for (H, v0), members in sorted(groups.items()):
        point = as_points([(H, v0, [m["result"] for m in members])])[0]
        r_d = destroyed_zone(point, n_boot=0)["r_d"]
        split = {"inside": {k: 0.0 for k in LEDGER}, "outside": {k: 0.0 for k in LEDGER}}
        for m in members:
            diag = m["diagnosis"]
            inside = np.asarray(diag["r"]) < (r_d if r_d is not None else np.inf)
            for k in LEDGER:
                values = np.asarray(diag["final"][k])
                split["inside"][k] += float(values[inside].sum()) / len(members)
                split["outside"][k] += float(values[~inside].sum()) / len(members)
        out.append(
            {
                "H": H,
                "v0": v0,
                "r_d": r_d,
                "ledger": split,
                "realisations": [{k: v for k, v in m.items() if k != "result"} for m in members],
            }
        )
    return out
