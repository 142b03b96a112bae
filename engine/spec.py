"""Specification of one impact realisation (its result: :mod:`fraglab.engine.result`).

``RealisationSpec`` is the unit of work that the CLI, the service workers and a
Dask cluster all hand to :func:`fraglab.engine.run_realisation`.  It is a frozen
dataclass made of four parts (sample, material, impact, control) plus a seed;
its canonical JSON (sorted keys, floats in ``repr``) is hashed with SHA-256 to
address results in the shared store.

Units are those of docs/model.md 1: lengths in the mean diameter <d>,
particle density rho_p = 1, beam modulus E_b = 1, time t0 = <d> sqrt(rho_p/E_b).
At this surface the impact velocity ``v0`` is in units of the measured sound
speed c (docs/model.md 8).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Any

from .version import MODEL_VERSION

#: Fragment class codes stored in ``RealisationResult.fragment_class``.
CLASS_BULK, CLASS_SURFACE, CLASS_SPANNING = 0, 1, 2
CLASS_NAMES = ("bulk", "surface", "spanning")


class SpecError(ValueError):
    """A specification field is outside its allowed range.

    The message names the field and the allowed range, e.g.
    ``"sample.H = -1 is out of range: must be > 0 and <= sample.L (30)"``; ``field`` holds the
    field's dotted name (``"sample.H"``), or None where the error is about no single field.
    """

    def __init__(self, message: str, field: str | None = None):
        super().__init__(message)
        self.field = field


class RunCancelled(Exception):
    """Raised from a progress callback to stop a realisation cleanly (nothing is returned)."""


class SimulationDiverged(RuntimeError):
    """The integration blew up (non-finite state or energy growth); the message names
    the step and the likely cause."""


def _check(cond: bool, name: str, value: Any, allowed: str) -> None:
    if not cond:
        raise SpecError(f"{name} = {value!r} is out of range: must be {allowed}", name)


def _coerce_numbers(obj) -> None:
    """Store integral values of float fields as floats (so 6 and 6.0 give one spec hash)."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if f.type in ("float", "float | None") and isinstance(v, int) and not isinstance(v, bool):
            object.__setattr__(obj, f.name, float(v))


def _finite(x: float) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@dataclass(frozen=True)
class Bound:
    """An allowed interval of one spec field, written once here and read by the API (its
    request model) and the CLI (its argument checks) as well as by ``validate``.

    ``lo_open`` / ``hi_open``: the end is excluded.  ``unit`` follows the range in messages."""

    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False
    unit: str = ""

    def contains(self, x) -> bool:
        if not _finite(x):
            return False
        above = x > self.lo if self.lo_open else x >= self.lo
        below = x < self.hi if self.hi_open else x <= self.hi
        return above and below

    def text(self, unit: bool = True) -> str:
        """``"in [2, 200] <d>"``: the allowed range as the error messages write it."""
        lo, hi = ("(" if self.lo_open else "["), (")" if self.hi_open else "]")
        return f"in {lo}{self.lo:g}, {self.hi:g}{hi}" + (f" {self.unit}" if unit and self.unit else "")


#: The bounds that the service's request model and the CLI check too (sample.H is also <= sample.L).
L_BOUND = Bound(2.0, 200.0, unit="<d>")
H_BOUND = Bound(2.0, 200.0, unit="<d>")
V0_BOUND = Bound(0.0, 5.0, lo_open=True, unit="c")
SEED_LIMIT = 2**63  # seeds are integers in [0, SEED_LIMIT)


@dataclass(frozen=True)
class SampleSpec:
    """Geometry of the plate and of its packing (docs/model.md 2).

    L, H:      side of the square base and thickness [<d>].
    dd:        relative width of the uniform diameter distribution, Delta d/<d>.
    mu_sed:    friction coefficient during sedimentation (docs/model.md 2.2, default 0.1).
    l_cut:     longest Delaunay edge kept as a beam [<d>] (docs/model.md 3.1).
    """

    L: float = 30.0
    H: float = 3.0
    dd: float = 0.05
    mu_sed: float = 0.1
    l_cut: float = 1.6

    def __post_init__(self):
        _coerce_numbers(self)

    def validate(self) -> None:
        _check(L_BOUND.contains(self.L), "sample.L", self.L, L_BOUND.text())
        _check(
            H_BOUND.contains(self.H) and self.H <= self.L,
            "sample.H",
            self.H,
            f"in [{H_BOUND.lo:g}, sample.L = {self.L}] <d>",
        )
        _check(_finite(self.dd) and 0.0 <= self.dd <= 0.5, "sample.dd", self.dd, "in [0, 0.5]")
        _check(_finite(self.mu_sed) and 0.0 <= self.mu_sed <= 2.0, "sample.mu_sed", self.mu_sed, "in [0, 2]")
        _check(_finite(self.l_cut) and 1.0 <= self.l_cut <= 3.0, "sample.l_cut", self.l_cut, "in [1, 3] <d>")


#: the tangential contact laws of MaterialSpec.friction (docs/model.md 5.4)
FRICTION_LAWS = ("viscous", "spring")


@dataclass(frozen=True)
class MaterialSpec:
    """Material constants in units of E_b, rho_p, <d> (docs/model.md 1.2).

    ``rb_rule`` selects the beam radius (docs/model.md 3.2): ``"mean"`` r_b = (R_i+R_j)/2
    (default), ``"min"`` r_b = min(R_i, R_j), ``"harmonic"`` 2 R_i R_j/(R_i+R_j);
    ``rb_scale`` multiplies it.  ``tension_only`` replaces eps by max(eps, 0) in the
    breaking rule (docs/model.md 4, default); False gives the literal eps^2 form.
    ``rest_contact`` (default True, docs/model.md 5.5): a pair whose beam broke touches at
    min(R_i + R_j, l_0) instead of R_i + R_j.  Sedimentation leaves overlaps of up
    to a few 1e-3 <d> between bonded neighbours; the beams take that geometry as
    stress free (docs/model.md 2.4), and so, with this choice, do the contacts
    that replace broken beams.  Otherwise a broken pair inside an intact fragment
    pushes against it for ever, a self-stress that the relaxation criterion
    E_el < 1e-4 E_imp cannot get below.  False gives the plain Hertz overlap.
    ``friction`` (docs/model.md 5.4): ``"viscous"`` (default) the viscous-Coulomb force
    min(gamma_t m_eff |v_t|, mu F_n) against v_t, no tangential spring; ``"spring"`` a
    Hertz-Mindlin tangential spring with the contact's history (stiffness k_t = 2 (1 - nu_p)
    / (2 - nu_p) k_n, a dashpot of damping ratio zeta_n, Coulomb cap mu F_n), gamma_t unused.
    """

    E_b: float = 1.0
    nu_b: float = -0.5  # G_b = E_b / (2 (1 + nu_b)): G_b = E_b as in [C08] Table I (model 5)
    rho_p: float = 1.0
    E_p: float = 2.0  # particle Young's modulus (Hertz): 2 E_b makes the standard E* = E_p/(2(1 - nu^2)) equal [C08]'s printed E_b/(1 - nu^2) (model 5)
    nu_p: float = 0.25
    mu: float = 1.0  # contact Coulomb friction
    zeta_n: float = 0.1  # normal contact damping ratio
    gamma_t: float = 1.0  # tangential viscous coefficient [1/t0], times m_eff
    eps_th: float = 0.002
    theta_th_deg: float = 2.0
    rb_rule: str = "mean"
    rb_scale: float = 1.0
    tension_only: bool = True
    rest_contact: bool = True
    friction: str = "viscous"

    @property
    def G_b(self) -> float:
        return self.E_b / (2.0 * (1.0 + self.nu_b))

    @property
    def theta_th(self) -> float:
        return math.radians(self.theta_th_deg)

    @property
    def E_star(self) -> float:
        """Effective Hertz modulus of two identical spheres, E_p / (2 (1 - nu_p^2))."""
        return self.E_p / (2.0 * (1.0 - self.nu_p**2))

    def __post_init__(self):
        _coerce_numbers(self)

    def validate(self) -> None:
        for name in ("E_b", "rho_p", "E_p", "eps_th", "theta_th_deg", "rb_scale"):
            v = getattr(self, name)
            _check(_finite(v) and v > 0, f"material.{name}", v, "> 0")
        _check(_finite(self.nu_b) and -1.0 < self.nu_b < 0.5, "material.nu_b", self.nu_b, "in (-1, 0.5)")
        _check(_finite(self.nu_p) and -1.0 < self.nu_p < 0.5, "material.nu_p", self.nu_p, "in (-1, 0.5)")
        for name in ("mu", "zeta_n", "gamma_t"):
            v = getattr(self, name)
            _check(_finite(v) and v >= 0, f"material.{name}", v, ">= 0")
        _check(
            self.rb_rule in ("mean", "min", "harmonic"),
            "material.rb_rule",
            self.rb_rule,
            "one of 'mean', 'min', 'harmonic'",
        )
        _check(isinstance(self.tension_only, bool), "material.tension_only", self.tension_only, "true or false")
        _check(isinstance(self.rest_contact, bool), "material.rest_contact", self.rest_contact, "true or false")
        _check(self.friction in FRICTION_LAWS, "material.friction", self.friction, "'viscous' or 'spring'")

    def hashed(self) -> dict:
        """The fields that can change a result: ``friction`` only when it is not the default
        (a field added with the law it selects must not change the keys stored before it)."""
        d = dataclasses.asdict(self)
        if self.friction == "viscous":
            del d["friction"]
        return d


@dataclass(frozen=True)
class ImpactSpec:
    """The impact (docs/model.md 7).

    v0:           impact speed in units of the measured sound speed c.
    face:         impacted side face, one of ``"x0"`` (default), ``"x1"``, ``"y0"``, ``"y1"``.
    neighbours:   ``"beam"`` (the spheres bonded to the selected one, default),
                  ``"contact"`` (surface gap <= 0.05 <d>) or ``"radius"`` (centres
                  within ``group_radius``); docs/model.md 7 and docs/calibration.md 4.
    group_radius: reach of the ``"radius"`` group [<d>], centre to centre (default
                  1.6, the default beam cutoff l_cut; it does not follow sample.l_cut);
                  unused by the other groups.
    direction:    ``"common"`` (one direction s -> centre of mass, default) or
                  ``"each"`` (each particle toward the centre of mass).
    sound_speed:  c in sqrt(E_b/rho_p); None means the value measured for the
                  material (cached, see :mod:`fraglab.engine.run.soundspeed`).
    """

    v0: float = 0.2
    face: str = "x0"
    neighbours: str = "beam"
    group_radius: float = 1.6
    direction: str = "common"
    sound_speed: float | None = None

    def __post_init__(self):
        _coerce_numbers(self)

    def hashed(self) -> dict:
        """The fields that can change a result: ``group_radius`` only for the ``"radius"``
        group (a field without effect must not split one result into two keys, nor change
        the keys stored before it existed)."""
        d = dataclasses.asdict(self)
        if self.neighbours != "radius":
            del d["group_radius"]
        return d

    def validate(self) -> None:
        _check(V0_BOUND.contains(self.v0), "impact.v0", self.v0, V0_BOUND.text())
        _check(self.face in ("x0", "x1", "y0", "y1"), "impact.face", self.face, "one of 'x0', 'x1', 'y0', 'y1'")
        _check(
            self.neighbours in ("contact", "beam", "radius"),
            "impact.neighbours",
            self.neighbours,
            "'contact', 'beam' or 'radius'",
        )
        _check(
            _finite(self.group_radius) and 0.5 <= self.group_radius <= 5.0,
            "impact.group_radius",
            self.group_radius,
            "in [0.5, 5] <d>",
        )
        _check(self.direction in ("common", "each"), "impact.direction", self.direction, "'common' or 'each'")
        if self.sound_speed is not None:
            _check(
                _finite(self.sound_speed) and self.sound_speed > 0,
                "impact.sound_speed",
                self.sound_speed,
                "> 0 or null",
            )


@dataclass(frozen=True)
class ControlSpec:
    """Integration and stopping (docs/model.md 6 and 9).

    dt:            time step [t0].
    zeta_b:        beam dashpot damping ratio in the dynamic phase.
    zeta_b_relax:  beam dashpot damping ratio in the relaxation phase.
    gamma_relax:   fragment-frame damping rate of the relaxation phase [1/t0]
                   (0: off; :mod:`fraglab.engine.model.relaxation`).
    n_quiet:       steps without a break needed to switch phase and to stop.
    e_el_rel:      stop when E_el < e_el_rel * E_imp.
    fb_max:        stop when max f_b over intact beams < fb_max.
    t_max_crossings: longest dynamic phase, t_max_crossings * L / c: a run still
                   breaking then is switched to the relaxation phase (a forced
                   switch, named in stop_reason; docs/model.md 9.2).
    t_relax_max:   longest relaxation phase [t0], counted from the switch: a run not
                   relaxed by then ends "not relaxed" (docs/model.md 9.6).
    skin:          Verlet-list skin [<d>].
    energy_interval: steps between energy samples (history and stop checks).
    max_steps:     optional explicit hard step cap on the whole run (None: the two
                   phase limits alone).
    delta_bb:      bounding-box surface tolerance of the classification [<d>] (docs/model.md 10.6).
    class_rule:    ``"axis"`` (default) or ``"corners"`` spanning rule (docs/model.md 10.6).
    """

    dt: float = 0.02
    zeta_b: float = 0.0
    zeta_b_relax: float = 0.5
    gamma_relax: float = 0.1
    n_quiet: int = 1000
    e_el_rel: float = 1e-4
    fb_max: float = 0.5
    t_max_crossings: float = 20.0
    t_relax_max: float = 300.0
    skin: float = 0.15
    energy_interval: int = 50
    max_steps: int | None = None
    delta_bb: float = 0.2
    class_rule: str = "axis"

    def __post_init__(self):
        _coerce_numbers(self)

    def step_caps(self, L: float, c: float) -> tuple[int, int, int]:
        """``(dynamic, relaxation, whole run)`` step caps (docs/model.md 9.6): the dynamic
        phase ceil(t_max_crossings L / c / dt), the relaxation phase ceil(t_relax_max / dt)
        from the switch, the whole run control.max_steps (or the sum of the two)."""
        dynamic = int(math.ceil(self.t_max_crossings * L / c / self.dt))
        relax = int(math.ceil(self.t_relax_max / self.dt))
        return dynamic, relax, self.max_steps if self.max_steps is not None else dynamic + relax

    def validate(self) -> None:
        _check(_finite(self.dt) and 1e-4 <= self.dt <= 1.0, "control.dt", self.dt, "in [1e-4, 1] t0")
        _check(_finite(self.zeta_b) and self.zeta_b >= 0, "control.zeta_b", self.zeta_b, ">= 0")
        _check(_finite(self.zeta_b_relax) and self.zeta_b_relax >= 0, "control.zeta_b_relax", self.zeta_b_relax, ">= 0")
        _check(
            _finite(self.gamma_relax) and 0 <= self.gamma_relax <= 10,
            "control.gamma_relax",
            self.gamma_relax,
            "in [0, 10] 1/t0",
        )
        _check(
            isinstance(self.n_quiet, int) and 1 <= self.n_quiet <= 10**6,
            "control.n_quiet",
            self.n_quiet,
            "an integer in [1, 10^6]",
        )
        _check(_finite(self.e_el_rel) and self.e_el_rel > 0, "control.e_el_rel", self.e_el_rel, "> 0")
        _check(_finite(self.fb_max) and 0 < self.fb_max <= 1, "control.fb_max", self.fb_max, "in (0, 1]")
        _check(
            _finite(self.t_max_crossings) and 0 < self.t_max_crossings <= 1000,
            "control.t_max_crossings",
            self.t_max_crossings,
            "in (0, 1000]",
        )
        _check(
            _finite(self.t_relax_max) and 0 < self.t_relax_max <= 10**4,
            "control.t_relax_max",
            self.t_relax_max,
            "in (0, 10^4] t0",
        )
        _check(_finite(self.skin) and 0.01 <= self.skin <= 1.0, "control.skin", self.skin, "in [0.01, 1] <d>")
        _check(
            isinstance(self.energy_interval, int) and 1 <= self.energy_interval <= 10000,
            "control.energy_interval",
            self.energy_interval,
            "an integer in [1, 10000]",
        )
        _check(_finite(self.delta_bb) and 0 <= self.delta_bb <= 5, "control.delta_bb", self.delta_bb, "in [0, 5] <d>")
        _check(self.class_rule in ("axis", "corners"), "control.class_rule", self.class_rule, "'axis' or 'corners'")
        if self.max_steps is not None:
            _check(
                isinstance(self.max_steps, int) and 1 <= self.max_steps <= 10**9,
                "control.max_steps",
                self.max_steps,
                "an integer in [1, 10^9] or null",
            )


_PARTS = {"sample": SampleSpec, "material": MaterialSpec, "impact": ImpactSpec, "control": ControlSpec}


@dataclass(frozen=True)
class RealisationSpec:
    """Everything that determines one realisation; ``run_realisation`` is a pure function of it."""

    sample: SampleSpec = field(default_factory=SampleSpec)
    material: MaterialSpec = field(default_factory=MaterialSpec)
    impact: ImpactSpec = field(default_factory=ImpactSpec)
    control: ControlSpec = field(default_factory=ControlSpec)
    seed: int = 0

    def validate(self) -> "RealisationSpec":
        _check(
            isinstance(self.seed, int) and not isinstance(self.seed, bool) and 0 <= self.seed < SEED_LIMIT,
            "seed",
            self.seed,
            "an integer in [0, 2^63)",
        )
        for part in _PARTS:
            getattr(self, part).validate()
        return self

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "RealisationSpec":
        """Build from a (possibly partial) nested dict; unknown keys raise SpecError."""
        unknown = set(d) - set(_PARTS) - {"seed"}
        if unknown:
            raise SpecError(f"unknown field(s) {sorted(unknown)}: allowed are {sorted(_PARTS) + ['seed']}")
        parts = {}
        for name, klass in _PARTS.items():
            sub = d.get(name) or {}
            allowed = {f.name for f in dataclasses.fields(klass)}
            bad = set(sub) - allowed
            if bad:
                raise SpecError(
                    f"unknown field(s) {sorted(name + '.' + b for b in bad)}: allowed are {sorted(allowed)}"
                )
            parts[name] = klass(**sub)
        return cls(seed=int(d.get("seed", 0)), **parts).validate()

    def canonical_json(self) -> str:
        """The spec as hashed: every field, the material's and the impact's as their ``hashed``
        gives them."""
        d = {**self.to_dict(), "material": self.material.hashed(), "impact": self.impact.hashed()}
        return json.dumps({"model_version": MODEL_VERSION, "spec": d}, sort_keys=True, separators=(",", ":"))

    def spec_hash(self) -> str:
        """SHA-256 of the canonical JSON of the spec and the engine's model version."""
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()

    def replace(self, **parts) -> "RealisationSpec":
        """Copy with some top-level parts or sub-fields replaced, e.g.
        ``spec.replace(impact={"v0": 0.3}, seed=2)``."""
        kw = {}
        for name, value in parts.items():
            if name in _PARTS and isinstance(value, dict):
                kw[name] = dataclasses.replace(getattr(self, name), **value)
            else:
                kw[name] = value
        return dataclasses.replace(self, **kw).validate()
