"""A parameter sweep: a grid of thicknesses H and velocities v0, with realisations.

``SweepSpec`` is shared by the local sweep runner (``fraglab sweep``) and the
service (``POST /api/v1/sweeps``): both expand it with :meth:`SweepSpec.tasks`
into one :class:`RealisationSpec` per realisation.

Seeds (DESIGN.md, randomness): the seed of realisation ``r`` at point (H, v0) is
drawn from ``numpy.random.SeedSequence(sweep_seed, spawn_key=(H_milli, v0_micro, r))``
where ``H_milli = round(1000 H)`` and ``v0_micro = round(1e6 v0)``.  Choice: the
key uses the *values* of H and v0 rather than their grid indices, so that two
sweeps that share a point (same seed, H, v0, overrides) share the realisations in
the lab store, and any single task can be recomputed alone.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field

import numpy as np

from .spec import ControlSpec, ImpactSpec, MaterialSpec, RealisationSpec, SampleSpec, SpecError


def realisation_seed(sweep_seed: int, H: float, v0: float, realisation: int) -> int:
    """Seed of one realisation of a sweep point, an integer in [0, 2^63)."""
    ss = np.random.SeedSequence(int(sweep_seed), spawn_key=(int(round(1000 * H)), int(round(1e6 * v0)),
                                                            int(realisation)))
    hi, lo = ss.generate_state(2, dtype=np.uint32)
    return int((int(hi) << 32 | int(lo)) & ((1 << 63) - 1))


def parse_range(text: str) -> list[float]:
    """Parse ``"a:b:n"`` (n values from a to b inclusive) or ``"a,b,c"`` or ``"a"``."""
    text = text.strip()
    try:
        if ":" in text:
            a, b, n = text.split(":")
            n = int(n)
            if n < 1:
                raise ValueError
            return [float(x) for x in np.linspace(float(a), float(b), n)]
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise SpecError(f"range {text!r} is not valid: use a:b:n (n >= 1) or a,b,c") from None


@dataclass(frozen=True)
class SweepSpec:
    """A grid (thicknesses x velocities) with ``realisations`` per point.

    ``sample``, ``material``, ``impact`` and ``control`` are partial overrides of the
    corresponding RealisationSpec parts (dicts of field -> value), e.g. ``{"L": 12}``.
    """

    thicknesses: tuple[float, ...]
    velocities: tuple[float, ...]
    realisations: int
    seed: int = 0
    sample: dict = field(default_factory=dict)
    material: dict = field(default_factory=dict)
    impact: dict = field(default_factory=dict)
    control: dict = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "thicknesses", tuple(float(h) for h in self.thicknesses))
        object.__setattr__(self, "velocities", tuple(float(v) for v in self.velocities))

    def validate(self, max_realisations: int = 100000, max_tasks: int = 10 ** 6) -> "SweepSpec":
        if not self.thicknesses:
            raise SpecError("thicknesses = [] is out of range: must list at least one H")
        if not self.velocities:
            raise SpecError("velocities = [] is out of range: must list at least one v0")
        if not (isinstance(self.realisations, int) and 1 <= self.realisations <= max_realisations):
            raise SpecError(f"realisations = {self.realisations!r} is out of range: "
                            f"must be an integer in [1, {max_realisations}]")
        n = self.n_tasks
        if n > max_tasks:
            raise SpecError(f"total tasks = {n} is out of range: must be <= {max_tasks}")
        if "H" in self.sample or "seed" in self.impact or "v0" in self.impact:
            raise SpecError("sample.H and impact.v0 come from thicknesses and velocities, not overrides")
        for H in self.thicknesses:          # validates every point's full spec once
            for v0 in self.velocities:
                self.point_spec(H, v0, 0)
        return self

    @property
    def n_tasks(self) -> int:
        return len(self.thicknesses) * len(self.velocities) * self.realisations

    def point_spec(self, H: float, v0: float, realisation: int) -> RealisationSpec:
        spec_dict = {
            "sample": {**self.sample, "H": float(H)},
            "material": dict(self.material),
            "impact": {**self.impact, "v0": float(v0)},
            "control": dict(self.control),
            "seed": realisation_seed(self.seed, H, v0, realisation),
        }
        return RealisationSpec.from_dict(spec_dict)

    def tasks(self):
        """Yield ``(H, v0, realisation, RealisationSpec)`` in grid order."""
        for H in self.thicknesses:
            for v0 in self.velocities:
                for r in range(self.realisations):
                    yield H, v0, r, self.point_spec(H, v0, r)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["thicknesses"] = list(self.thicknesses)
        d["velocities"] = list(self.velocities)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "SweepSpec":
        allowed = {f.name for f in dataclasses.fields(cls)}
        bad = set(d) - allowed
        if bad:
            raise SpecError(f"unknown sweep field(s) {sorted(bad)}: allowed are {sorted(allowed)}")
        return cls(**d)

    def sweep_hash(self) -> str:
        """Hash of the canonical sweep spec (an idempotency key for resubmission)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()


__all__ = ["SweepSpec", "realisation_seed", "parse_range", "SampleSpec", "MaterialSpec", "ImpactSpec",
           "ControlSpec"]
