"""The result of one impact realisation: what :func:`fraglab.engine.run_realisation` returns,
the service stores and the results format writes (docs/results-format.md)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

#: Columns of ``RealisationResult.energy_history`` (energies in rho_p <d>^3 E_b/rho_p units):
#: time [t0], kinetic and elastic energy, beams broken so far, phase (0 dynamic, 1 relaxation),
#: then the energy booked so far by each sink of the ledger (docs/model.md 9.7).
HISTORY_COLUMNS = (
    "t",
    "E_kin",
    "E_el",
    "n_broken",
    "phase",
    "W_beam_dashpots",
    "W_contact_normal",
    "W_contact_friction",
    "W_relax_damping",
    "E_broken_beams",
)


#: The fields of a result that depend on the machine and its load, not on the spec: two runs of
#: one spec agree on everything else, bit for bit.
MACHINE_FIELDS = frozenset({"wall_time", "cpu_time", "timings"})


@dataclass(frozen=True)
class RealisationResult:
    """Outcome of one realisation (docs/model.md 9 and 10).

    Fragment arrays have one entry per fragment, sorted by decreasing mass
    (ties by smallest particle index):
      fragment_mass   float64 [rho_p <d>^3], real masses
      fragment_size   int64, number of particles
      fragment_class  int8, CLASS_BULK / CLASS_SURFACE / CLASS_SPANNING
      fragment_bbox   float64 (n, 6): x0, x1, y0, y1, z0, z1 of particle centres
                      in the reassembled (t = 0) sample [<d>]
      fragment_com    float64 (n, 3): centre of mass in the reassembled sample [<d>]
                      (None in results made before it was recorded)
    impact_site: the t = 0 centre of the selected particle s (docs/model.md 7, step 3) [<d>],
      impact_face: the impacted face (None / "" where not recorded).
    energy_history: float64 (k, len(HISTORY_COLUMNS)), sampled every control.energy_interval steps.
    Energy budget (docs/model.md 9.7), final values: e_imp (kinetic energy given at t = 0),
      e_kin_final, e_el_final, and the energy dissipated by e_beam_dashpots, e_contact_normal
      (normal damping), e_contact_friction, e_relax_damping (fragment-frame damping) and held by
      the beams when they broke (e_broken_beams).  Their sum equals e_imp to the integration error.
    break_step, break_beam, break_mode: the beam-breaking log in order of step;
      mode 0 = stretching dominated ((eps/eps_th)^2 >= Theta/Theta_th), 1 = bending.
    stop_reason: "relaxed" or "not relaxed: step cap ..." (relaxed is False then).
    """

    spec_hash: str
    model_version: str
    seed: int
    n_particles: int
    n_beams: int
    n_broken: int
    n_impacted: int
    total_mass: float
    mean_particle_mass: float
    packing_fraction: float
    sound_speed: float
    steps: int
    relaxed: bool
    stop_reason: str
    wall_time: float
    fragment_mass: np.ndarray
    fragment_size: np.ndarray
    fragment_class: np.ndarray
    fragment_bbox: np.ndarray
    energy_history: np.ndarray
    break_step: np.ndarray
    break_beam: np.ndarray
    break_mode: np.ndarray
    sample_bbox: tuple = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    broken_in_relaxation: int = 0
    timings: dict = field(default_factory=dict)
    e_imp: float = 0.0
    e_kin_final: float = 0.0
    e_el_final: float = 0.0
    e_beam_dashpots: float = 0.0
    e_contact_normal: float = 0.0
    e_contact_friction: float = 0.0
    e_relax_damping: float = 0.0
    e_broken_beams: float = 0.0
    fragment_com: np.ndarray | None = None
    impact_site: tuple | None = None
    impact_face: str = ""
    cpu_time: float = 0.0  # CPU seconds of the process over the realisation, all its threads (0: not recorded)
    engine_digest: str = ""  # engine_source_digest() of the code that computed it ("": not recorded)

    _ARRAYS = {
        "fragment_mass": np.float64,
        "fragment_size": np.int64,
        "fragment_class": np.int8,
        "fragment_bbox": np.float64,
        "energy_history": np.float64,
        "break_step": np.int64,
        "break_beam": np.int64,
        "break_mode": np.int8,
    }

    @property
    def n_fragments(self) -> int:
        return int(self.fragment_mass.size)

    @property
    def largest_fraction(self) -> float:
        return float(self.fragment_mass[0] / self.total_mass) if self.n_fragments else 0.0

    @property
    def m2_over_m1(self) -> float:
        """M2/M1 with the largest fragment removed (docs/model.md 10.2); 0 for one fragment."""
        m = self.fragment_mass[1:]
        m1 = float(m.sum())
        return float((m**2).sum() / m1) if m1 > 0 else 0.0

    def to_dict(self) -> dict:
        """JSON-serialisable dict (arrays as nested lists); inverse of ``from_dict``."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else (list(v) if isinstance(v, tuple) else v)
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "RealisationResult":
        kw = dict(d)
        for name, dtype in cls._ARRAYS.items():
            arr = np.asarray(kw[name], dtype=dtype)
            if name == "fragment_bbox":
                arr = arr.reshape(-1, 6)
            elif name == "energy_history" and arr.ndim != 2:
                arr = arr.reshape(-1, len(HISTORY_COLUMNS))
            kw[name] = arr
        kw["sample_bbox"] = tuple(kw.get("sample_bbox", (0.0,) * 6))
        if kw.get("fragment_com") is not None:
            kw["fragment_com"] = np.asarray(kw["fragment_com"], dtype=np.float64).reshape(-1, 3)
        if kw.get("impact_site") is not None:
            kw["impact_site"] = tuple(float(v) for v in kw["impact_site"])
        return cls(**kw)
