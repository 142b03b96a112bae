"""The data of one sweep point (H, v0): the pooled fragments of all its realisations.

:class:`PointData` is what :func:`fraglab.engine.io.results_io.read_sweep_h5` returns and
what every analysis routine consumes.  It holds plain numpy arrays, so it can be built
from engine results (:meth:`PointData.from_results`), from an HDF5 file, or from
synthetic arrays in tests (:meth:`PointData.from_arrays`).

Layout: the fragments of realisation ``r`` are ``fragment_*[offsets[r]:offsets[r+1]]``.
Masses are in the engine's unit rho_p <d>^3; ``total_mass`` and ``mean_particle_mass``
per realisation convert them to M_tot and particle-mass units.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..result import HISTORY_COLUMNS, RealisationResult

#: Per-realisation scalar fields, with dtype, stored beside the fragment arrays.
REALISATION_FIELDS = {
    "seed": np.int64,
    "spec_hash": str,
    "model_version": str,
    "n_particles": np.int64,
    "n_beams": np.int64,
    "n_broken": np.int64,
    "n_impacted": np.int64,
    "total_mass": np.float64,
    "mean_particle_mass": np.float64,
    "packing_fraction": np.float64,
    "sound_speed": np.float64,
    "steps": np.int64,
    "relaxed": np.bool_,
    "stop_reason": str,
    "wall_time": np.float64,
    "cpu_time": np.float64,
    "broken_in_relaxation": np.int64,
    "e_imp": np.float64,
    "e_kin_final": np.float64,
    "e_el_final": np.float64,
    "e_beam_dashpots": np.float64,
    "e_contact_normal": np.float64,
    "e_contact_friction": np.float64,
    "e_relax_damping": np.float64,
    "e_broken_beams": np.float64,
    "impact_face": str,
    "engine_digest": str,
}


def _empty_realisations(n: int = 0) -> dict:
    out = {}
    for name, dt in REALISATION_FIELDS.items():
        out[name] = np.array([""] * n, dtype=object) if dt is str else np.zeros(n, dtype=dt)
    return out


@dataclass
class PointData:
    """Fragments and per-realisation records of one point (H [<d>], v0 [c])."""

    H: float
    v0: float
    fragment_mass: np.ndarray  # float64 [rho_p <d>^3]
    fragment_size: np.ndarray  # int64 [particles]
    fragment_class: np.ndarray  # int8, 0 bulk 1 surface 2 spanning
    fragment_bbox: np.ndarray  # float64 (n, 6) [<d>]
    realisation_offsets: np.ndarray  # int64, length R + 1
    realisations: dict = field(default_factory=_empty_realisations)  # name -> array (R,)
    sample_bbox: np.ndarray | None = None  # float64 (R, 6) [<d>]
    fragment_com: np.ndarray | None = None  # float64 (n, 3) [<d>]; None: not recorded
    impact_site: np.ndarray | None = None  # float64 (R, 3) [<d>]; None: not recorded

    # ------------------------------------------------------------------ build
    @classmethod
    def from_results(cls, H: float, v0: float, results) -> "PointData":
        """Pool a list of :class:`RealisationResult` of one point."""
        results = list(results)
        sizes = [r.n_fragments for r in results]
        offsets = np.zeros(len(results) + 1, dtype=np.int64)
        offsets[1:] = np.cumsum(sizes)
        cat = lambda name, dt, shape=(0,): (
            np.concatenate([np.asarray(getattr(r, name), dtype=dt).reshape((-1,) + shape[1:]) for r in results])
            if results
            else np.zeros(shape, dtype=dt)
        )
        recs = {}
        for name, dt in REALISATION_FIELDS.items():
            vals = [getattr(r, name) for r in results]
            recs[name] = np.array(vals, dtype=object) if dt is str else np.array(vals, dtype=dt).reshape(-1)
        sb = np.array([tuple(r.sample_bbox) for r in results], dtype=np.float64).reshape(-1, 6)
        # the region fields count only where every realisation recorded them (one source per point)
        com = cat("fragment_com", np.float64, (0, 3)) if all(r.fragment_com is not None for r in results) else None
        site = (
            np.array([tuple(r.impact_site) for r in results], dtype=np.float64).reshape(-1, 3)
            if all(r.impact_site is not None for r in results)
            else None
        )
        return cls(
            H=float(H),
            v0=float(v0),
            fragment_mass=cat("fragment_mass", np.float64),
            fragment_size=cat("fragment_size", np.int64),
            fragment_class=cat("fragment_class", np.int8),
            fragment_bbox=cat("fragment_bbox", np.float64, (0, 6)),
            realisation_offsets=offsets,
            realisations=recs,
            sample_bbox=sb,
            fragment_com=com,
            impact_site=site,
        )

    @classmethod
    def from_arrays(
        cls, H: float, v0: float, masses: list, *, sizes=None, classes=None, total_mass=None, mean_particle_mass=None
    ) -> "PointData":
        """Build from one mass array per realisation (synthetic data, tests).

        ``total_mass`` defaults to the sum of each realisation's masses; ``sizes``
        default to ``round(m / mean_particle_mass)`` when that is given, else 1;
        ``classes`` default to bulk.
        """
        masses = [np.asarray(m, dtype=np.float64) for m in masses]
        R = len(masses)
        offsets = np.zeros(R + 1, dtype=np.int64)
        offsets[1:] = np.cumsum([m.size for m in masses])
        fm = np.concatenate(masses) if R else np.zeros(0)
        recs = _empty_realisations(R)
        recs["total_mass"] = (
            np.array([m.sum() for m in masses])
            if total_mass is None
            else np.broadcast_to(np.asarray(total_mass, dtype=np.float64), (R,)).copy()
        )
        if mean_particle_mass is not None:
            recs["mean_particle_mass"] = np.broadcast_to(np.asarray(mean_particle_mass, float), (R,)).copy()
            recs["n_particles"] = np.rint(recs["total_mass"] / recs["mean_particle_mass"]).astype(np.int64)
        else:
            recs["mean_particle_mass"] = np.full(R, np.nan)
        recs["relaxed"][:] = True
        if sizes is None:
            fs = (
                np.maximum(1, np.rint(fm / mean_particle_mass)).astype(np.int64)
                if mean_particle_mass is not None
                else np.ones(fm.size, dtype=np.int64)
            )
        else:
            fs = np.concatenate([np.asarray(s, dtype=np.int64) for s in sizes]) if R else np.zeros(0, np.int64)
        fc = (
            np.zeros(fm.size, dtype=np.int8)
            if classes is None
            else np.concatenate([np.asarray(c, dtype=np.int8) for c in classes])
        )
        return cls(
            H=float(H),
            v0=float(v0),
            fragment_mass=fm,
            fragment_size=fs,
            fragment_class=fc,
            fragment_bbox=np.zeros((fm.size, 6)),
            realisation_offsets=offsets,
            realisations=recs,
            sample_bbox=np.zeros((R, 6)),
        )

    # ------------------------------------------------------------ accessors
    @property
    def n_realisations(self) -> int:
        return int(self.realisation_offsets.size - 1)

    @property
    def n_fragments(self) -> int:
        return int(self.fragment_mass.size)

    @property
    def realisation_index(self) -> np.ndarray:
        """Realisation index of every fragment, int64 (n_fragments,)."""
        counts = np.diff(self.realisation_offsets)
        return np.repeat(np.arange(self.n_realisations, dtype=np.int64), counts)

    def fragment_total_mass(self) -> np.ndarray:
        """M_tot of each fragment's own realisation, float64 (n_fragments,)."""
        return self.realisations["total_mass"][self.realisation_index]

    def realisation(self, r: int) -> RealisationResult:
        """Rebuild realisation ``r`` as a RealisationResult (energy and break logs empty)."""
        a, b = int(self.realisation_offsets[r]), int(self.realisation_offsets[r + 1])
        kw: dict[str, Any] = {}
        for name, dt in REALISATION_FIELDS.items():
            v = self.realisations[name][r]
            kw[name] = (
                str(v)
                if dt is str
                else (bool(v) if dt is np.bool_ else (int(v) if np.issubdtype(dt, np.integer) else float(v)))
            )
        sb = tuple(float(x) for x in self.sample_bbox[r]) if self.sample_bbox is not None else (0.0,) * 6
        kw["impact_site"] = tuple(float(x) for x in self.impact_site[r]) if self.impact_site is not None else None
        return RealisationResult(
            **self._fragments(np.arange(a, b)),
            energy_history=np.zeros((0, len(HISTORY_COLUMNS))),
            break_step=np.zeros(0, np.int64),
            break_beam=np.zeros(0, np.int64),
            break_mode=np.zeros(0, np.int8),
            sample_bbox=sb,
            **kw,
        )

    def to_results(self) -> list[RealisationResult]:
        return [self.realisation(r) for r in range(self.n_realisations)]

    def select(self, idx) -> "PointData":
        """A new PointData made of realisations ``idx`` (in that order; repeats allowed)."""
        idx = np.asarray(idx, dtype=np.int64)
        off = self.realisation_offsets
        counts = off[idx + 1] - off[idx]
        new_off = np.zeros(idx.size + 1, dtype=np.int64)
        new_off[1:] = np.cumsum(counts)
        # fragment indices of the selected realisations, vectorised
        starts = np.repeat(off[idx] - new_off[:-1], counts)
        fidx = np.arange(new_off[-1], dtype=np.int64) + starts
        recs = {k: v[idx] for k, v in self.realisations.items()}
        sb = self.sample_bbox[idx] if self.sample_bbox is not None else None
        return dataclasses.replace(
            self,
            **self._fragments(fidx),
            realisation_offsets=new_off,
            realisations=recs,
            sample_bbox=sb,
            impact_site=self.impact_site[idx] if self.impact_site is not None else None,
        )

    def subset(self, keep) -> "PointData":
        """The fragments where the boolean mask ``keep`` is true, with every realisation, its
        records (M_tot, m_p) and the offsets kept: ``m/M_tot`` stays each fragment's fraction
        of its whole sample, so the fit windows (s_hi = 0.1 N) are those of the whole point."""
        keep = np.asarray(keep, dtype=bool)
        off = np.zeros(self.n_realisations + 1, dtype=np.int64)
        off[1:] = np.cumsum(np.bincount(self.realisation_index[keep], minlength=self.n_realisations))
        return dataclasses.replace(self, **self._fragments(keep), realisation_offsets=off)

    def _fragments(self, sel) -> dict[str, Any]:
        """The per-fragment arrays taken at ``sel`` (an index array or a boolean mask: copies)."""
        com = self.fragment_com[sel] if self.fragment_com is not None else None
        return {
            "fragment_mass": self.fragment_mass[sel],
            "fragment_size": self.fragment_size[sel],
            "fragment_class": self.fragment_class[sel],
            "fragment_bbox": self.fragment_bbox[sel],
            "fragment_com": com,
        }

    @classmethod
    def concat(cls, parts: list["PointData"]) -> "PointData":
        """One PointData holding the realisations of ``parts`` (points of one (H, v0)), in order."""
        if len(parts) == 1:
            return parts[0]
        first = parts[0]
        sizes = np.concatenate([np.diff(p.realisation_offsets) for p in parts])
        offsets = np.zeros(sizes.size + 1, dtype=np.int64)
        offsets[1:] = np.cumsum(sizes)
        recs = {k: np.concatenate([p.realisations[k] for p in parts]) for k in first.realisations}
        boxes = [p.sample_bbox if p.sample_bbox is not None else np.zeros((p.n_realisations, 6)) for p in parts]
        cat = lambda name: np.concatenate([getattr(p, name) for p in parts])
        whole = lambda name: all(getattr(p, name) is not None for p in parts)  # one source per point
        return cls(
            H=first.H,
            v0=first.v0,
            fragment_mass=cat("fragment_mass"),
            fragment_size=cat("fragment_size"),
            fragment_class=cat("fragment_class"),
            fragment_bbox=cat("fragment_bbox").reshape(-1, 6),
            realisation_offsets=offsets,
            realisations=recs,
            sample_bbox=np.concatenate(boxes).reshape(-1, 6),
            fragment_com=cat("fragment_com").reshape(-1, 3) if whole("fragment_com") else None,
            impact_site=cat("impact_site").reshape(-1, 3) if whole("impact_site") else None,
        )


def as_points(points) -> list[PointData]:
    """Normalise a sweep: PointData objects, or ``(H, v0, list[RealisationResult])`` triples,
    or the ``(points, attrs)`` pair that :func:`read_sweep_h5` returns."""
    if isinstance(points, tuple) and len(points) == 2 and isinstance(points[1], dict):
        points = points[0]
    out = []
    for p in points:
        if isinstance(p, PointData):
            out.append(p)
        else:
            H, v0, results = p
            if isinstance(results, PointData):
                out.append(results)
            else:
                out.append(PointData.from_results(H, v0, results))
    return out
