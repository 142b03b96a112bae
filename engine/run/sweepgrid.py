"""A parameter sweep: a grid of thicknesses H and velocities v0, with realisations.

``SweepSpec`` is shared by the local sweep runner (``fraglab sweep``) and the
service (``POST /api/v1/sweeps``): both expand it with :meth:`SweepSpec.tasks`
into one :class:`RealisationSpec` per realisation.

Seeds: the seed of realisation ``r`` at point (H, v0) is
drawn from ``numpy.random.SeedSequence(sweep_seed, spawn_key=(H_milli, v0_micro, r))``
where ``H_milli = round(1000 H)`` and ``v0_micro = round(1e6 v0)``.  Choice: the
key uses the *values* of H and v0 rather than their grid indices, so that two
sweeps that share a point (same seed, H, v0, overrides) share the realisations in
the lab store, and any single task can be recomputed alone.

Sweep files and overrides are read here, once, for every client (``fraglab sweep``,
``fraglab submit``, ``fraglab soundspeed``, the Python API): :func:`load_sweep_toml`
(a TOML file, with the ``H`` / ``v0`` aliases and ``"a:b:n"`` ranges) and
:func:`parse_override` / :func:`apply_overrides` (``SECTION.KEY=VALUE``, the value read
as TOML).  Their errors are :class:`SpecError` messages that name the file or the
override, never a command-line flag: the CLI adds the flag.

The grid's fields (:data:`GRID_FIELDS`) are checked by :func:`check_grid_field` against the
spec's bounds (``H_BOUND``, ``V0_BOUND``, ``SEED_LIMIT``) before a seed is derived or a spec is
made of them: by :meth:`SweepSpec.validate`, by :func:`load_sweep_toml` (naming the file's key)
and by the CLI (naming its flag).
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..spec import (
    H_BOUND,
    SEED_LIMIT,
    V0_BOUND,
    ControlSpec,
    ImpactSpec,
    MaterialSpec,
    RealisationSpec,
    SampleSpec,
    SpecError,
)

#: The parts of a RealisationSpec that a sweep overrides (SweepSpec fields of the same names).
SPEC_PARTS = ("sample", "material", "impact", "control")
#: Short names a sweep file may use for the grid fields.
GRID_ALIASES = {"H": "thicknesses", "v0": "velocities"}
#: Keys of a sweep file that configure the local runner, not the sweep itself.
RUNNER_KEYS = ("out", "jobs")
#: Keys of a sweep file that the service takes beside the sweep (the REST body's), not a local run.
SERVICE_KEYS = ("name", "priority")
#: The most values a sweep's thicknesses, or its velocities, may list (a range a:b:n gives n):
#: the one limit of every path (the REST schema, the web form, sweep files, the CLI's flags).
MAX_GRID_VALUES = 1000
#: The fields of a sweep that set its grid: the values of H and v0, the realisations per point, the seed.
GRID_FIELDS = ("thicknesses", "velocities", "realisations", "seed")
#: The bounds of each value of a grid list: the spec's own.
GRID_BOUNDS = {"thicknesses": H_BOUND, "velocities": V0_BOUND}
#: The most realisations per point of a sweep (the service sets its own limit, Settings.max_realisations).
MAX_REALISATIONS = 100_000


def point_key(H: float, v0: float) -> tuple[int, int]:
    """A sweep point (H, v0) as the seeds key it: (round(1000 H), round(1e6 v0)); two points
    with one key share their realisations."""
    return int(round(1000 * H)), int(round(1e6 * v0))


def realisation_seed(sweep_seed: int, H: float, v0: float, realisation: int) -> int:
    """Seed of one realisation of a sweep point, an integer in [0, 2^63)."""
    ss = np.random.SeedSequence(int(sweep_seed), spawn_key=(*point_key(H, v0), int(realisation)))
    hi, lo = ss.generate_state(2, dtype=np.uint32)
    return int((int(hi) << 32 | int(lo)) & ((1 << 63) - 1))


def refuse_repeated(values, field: str, label: str | None = None) -> None:
    """A grid value given twice is refused: a sweep point is one (H, v0) pair (3 and 3.0 are
    one value); ``label`` names where the values came from (default: the field)."""
    seen: set[float] = set()
    for v in values:
        if v in seen:
            raise SpecError(f"value {v!r} is repeated in {label or field}: each value must be given once", field)
        seen.add(v)


def _shown(value) -> str:
    """A value as a message writes it: a float as typed where that is exact (-3, 0.25), else repr."""
    if isinstance(value, float) and float(f"{value:g}") == value:
        return f"{value:g}"
    return repr(value)


def check_grid_field(name: str, value, label: str | None = None, max_realisations: int = MAX_REALISATIONS) -> None:
    """Refuse ``value`` of the grid field ``name`` (one of :data:`GRID_FIELDS`) outside its range:
    a SpecError whose message names ``label`` (the field, or the key or flag that gave it) and
    the allowed range, and whose ``field`` is ``name``."""
    label = label or name
    if name in GRID_BOUNDS:
        bound = GRID_BOUNDS[name]
        if not isinstance(value, (list, tuple)):
            raise SpecError(f"{label} = {_shown(value)} is not valid: must be a list of values {bound.text()}", name)
        if not value:
            symbol = {v: k for k, v in GRID_ALIASES.items()}[name]
            raise SpecError(f"{label} = [] is out of range: must list at least one {symbol}", name)
        refuse_too_many(len(value), label, name)
        for v in value:
            if not bound.contains(v):
                raise SpecError(f"{label} = {_shown(v)} is out of range: must be {bound.text()}", name)
        refuse_repeated(value, name, label)
        return
    if name == "realisations":
        lo, hi, text = 1, max_realisations, f"[1, {max_realisations}]"
    else:
        lo, hi, text = 0, SEED_LIMIT - 1, f"[0, 2^{SEED_LIMIT.bit_length() - 1})"
    if not (isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi):
        raise SpecError(f"{label} = {_shown(value)} is out of range: must be an integer in {text}", name)


def grid_from_flags(
    base: dict | None = None, *, H=(), v0=(), realisations=None, seed=None, L=None, sound_speed=None, overrides=()
) -> dict:
    """A sweep dict (:meth:`SweepSpec.from_dict`) from ``base`` (a spec file's dict) and the values
    the CLI's flags and the web form give, which take precedence: range texts for ``H`` and ``v0``
    (:func:`parse_range`), ``SECTION.KEY=VALUE`` texts for ``overrides``.  Values are passed on as
    given, so that the validation names a field that is not a number."""
    d = {k: (dict(v) if k in SPEC_PARTS and v else v) for k, v in (base or {}).items()}
    for name, texts in (("thicknesses", H), ("velocities", v0)):
        if texts:
            values: list[float] = []
            try:
                for t in texts:  # the texts together: at most MAX_GRID_VALUES values
                    values += parse_range(str(t), before=len(values))
            except SpecError as e:
                raise SpecError(f"{name}: {e}", name) from None
            d[name] = values
    for key, value in (("realisations", realisations), ("seed", seed)):
        if value is not None:
            d[key] = value
    for part, key, value in (("sample", "L", L), ("impact", "sound_speed", sound_speed)):
        if value is not None:
            d[part] = {**(d.get(part) or {}), key: value}
    return apply_overrides(d, overrides)


def refuse_too_many(n: int, what: str, field: str, before: int = 0) -> None:
    """Refuse ``what`` (a grid field, or a range text) of ``n`` values, with ``before`` values
    of the same field given already, if they are more than :data:`MAX_GRID_VALUES` in all."""
    if before + n <= MAX_GRID_VALUES:
        return
    room = MAX_GRID_VALUES - before
    why = f"{before} are given before it and {room} more fit" if before else f"n in [1, {MAX_GRID_VALUES}] for a:b:n"
    raise SpecError(f"{what} gives {n} values: at most {MAX_GRID_VALUES} are allowed ({why})", field)


def parse_range(text: str, before: int = 0) -> list[float]:
    """Parse ``"a:b:n"`` (n values from a to b inclusive) or ``"a,b,c"`` or ``"a"``, with the
    ``before`` values of the same field given already (:func:`refuse_too_many`).  The count is
    checked before a value is made: a huge n is refused at no cost."""
    text = text.strip()
    shown = repr(text if len(text) <= 60 else text[:57] + "...")
    try:
        if ":" in text:
            a, b, count = text.split(":")
            start, stop, n = float(a), float(b), int(count)
            if n < 1:
                raise ValueError
            refuse_too_many(n, f"range {shown}", "range", before)
            return [float(x) for x in np.linspace(start, stop, n)]
        values = [float(x) for x in text.split(",") if x.strip()]
    except SpecError:
        raise
    except ValueError:
        raise SpecError(f"range {shown} is not valid: use a:b:n (n >= 1) or a,b,c", "range") from None
    refuse_too_many(len(values), f"range {shown}", "range", before)
    return values


#: one whole realisation on a quiet core (packing included), bench/README.md 2026-12-17:
#: 15 s at L = 30, H = 3 (2530 particles) and 0.2 c, where a run takes 8,600 steps; below
#: v_c runs take up to 14,000 (validation/model5), so 20 s is the average over a grid of
#: 0.05-1 c; 195 s at H = 15 (15240 particles) gives t ~ N^1.43
COST_REF_S, COST_REF_N, COST_EXPONENT = 20.0, 2530.0, 1.43
PARTICLES_PER_VOLUME = 2530.0 / (30.0 * 30.0 * 3.0)  # spheres per <d>^3 of plate
#: the packing's share of a realisation at the default dt (issue 34's table on the EPYC:
#: 2.8 of 17.7 s at H = 3, 33 of 191 s at H = 15); the rest is stepping, whose step count
#: goes as 1 / dt (the caps and the quiet windows are times)
PACKING_SHARE = 0.16


def realisation_seconds(L: float, H: float, dt: float = ControlSpec.dt) -> float:
    """Expected wall time of one realisation of an L x L x H plate on a quiet core: the
    time at L = 30, H = 3 and the default dt (COST_REF_S) scaled by (N / 2530)^1.43,
    N = 0.937 L^2 H spheres (the exponent fits the measured H = 15 time), its stepping share
    by ControlSpec.dt / dt.  A guide for planning, not a promise: velocities and a loaded
    machine move it by a factor of up to 2-3."""
    n = PARTICLES_PER_VOLUME * L * L * H
    steps = (1.0 - PACKING_SHARE) * ControlSpec.dt / float(dt)
    return COST_REF_S * (n / COST_REF_N) ** COST_EXPONENT * (PACKING_SHARE + steps)


@dataclass(frozen=True)
class SweepSpec:
    """A grid (thicknesses x velocities) with ``realisations`` per point.

    ``sample``, ``material``, ``impact`` and ``control`` are partial overrides of the
    corresponding RealisationSpec parts (dicts of field -> value), e.g. ``{"L": 12}``.
    """

    thicknesses: Sequence[float]  # stored as tuples of floats
    velocities: Sequence[float]
    realisations: int
    seed: int = 0
    sample: dict = field(default_factory=dict)
    material: dict = field(default_factory=dict)
    impact: dict = field(default_factory=dict)
    control: dict = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "thicknesses", tuple(float(h) for h in self.thicknesses))
        object.__setattr__(self, "velocities", tuple(float(v) for v in self.velocities))

    def validate(self, max_realisations: int = MAX_REALISATIONS, max_tasks: int = 10**6) -> "SweepSpec":
        for name in GRID_FIELDS:  # before a seed is derived from them
            check_grid_field(name, getattr(self, name), max_realisations=max_realisations)
        n = self.n_tasks
        if n > max_tasks:
            raise SpecError(f"total tasks = {n} is out of range: must be <= {max_tasks}", "realisations")
        if "H" in self.sample or "v0" in self.impact:
            raise SpecError(
                "sample.H and impact.v0 come from thicknesses and velocities, not overrides",
                "sample" if "H" in self.sample else "impact",
            )
        for H in self.thicknesses:  # validates every point's full spec once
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

    def core_seconds(self) -> float:
        """Expected cost in core-seconds on a quiet core (:func:`realisation_seconds` per task)."""
        L = float(self.sample.get("L", 30.0))
        dt = float(self.control.get("dt", ControlSpec.dt))
        return self.realisations * len(self.velocities) * sum(realisation_seconds(L, H, dt) for H in self.thicknesses)

    def sweep_hash(self) -> str:
        """Hash of the canonical sweep spec (an idempotency key for resubmission)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()


class SweepFileError(SpecError):
    """A sweep file cannot be read or parsed, or gives a bad value (of the sweep's ``field``);
    ``path`` and ``reason`` are kept apart so that a caller can name the file its own way (the
    CLI: ``--spec PATH``)."""

    def __init__(self, path, reason: str, field: str | None = None):
        self.path, self.reason = str(path), reason
        super().__init__(f"{self.path}: {reason}", field)


#: The keys a sweep file may give (SweepSpec's fields, their aliases, the runner's and the service's).
FILE_KEYS = tuple(
    sorted({f.name for f in dataclasses.fields(SweepSpec)} | set(GRID_ALIASES) | set(RUNNER_KEYS) | set(SERVICE_KEYS))
)


def unknown_key(key: str, allowed) -> str:
    """The refusal of an unknown ``key``, with the allowed key it may misspell (difflib)."""
    close = difflib.get_close_matches(key, allowed, n=1)
    hint = f"did you mean {close[0]!r}?" if close else f"allowed are {', '.join(sorted(allowed))}"
    return f"unknown key {key!r}: {hint}"


def _file_value(key: str, name: str, value):
    """The value of ``key`` (field ``name``) in a sweep file, read and checked: a range text
    expanded, a grid field in its range, a part of the spec a table, ``out`` a file name."""
    if name in GRID_BOUNDS and isinstance(value, str):
        try:
            value = parse_range(value)
        except SpecError as e:
            raise SpecError(f"{key}: {e}", name) from None
    if name in GRID_FIELDS:
        check_grid_field(name, value, key)
    elif name in SPEC_PARTS and not isinstance(value, dict):
        raise SpecError(f"{key} = {_shown(value)} is not valid: must be a table ([{key}])", name)
    elif name == "out" and not (isinstance(value, str) and value):
        raise SpecError(f"out = {_shown(value)} is not valid: must be a file name", name)
    return value


def load_sweep_toml(path) -> dict:
    """Read a sweep spec TOML file (examples/sweep_small.toml) into SweepSpec fields plus
    the optional runner keys ``out`` and ``jobs`` (:data:`RUNNER_KEYS`) and the service's
    ``name`` and ``priority`` (:data:`SERVICE_KEYS`).

    The fields may sit at the top level or under ``[sweep]``; ``H`` and ``v0`` are
    accepted for ``thicknesses`` and ``velocities``, and either may be a list or a range
    string ``"a:b:n"`` (:func:`parse_range`).  An unknown key, or a grid value out of its
    range, is refused naming the key.  Raises :class:`SweepFileError`."""
    doc = read_toml(path)
    if "sweep" in doc:
        outside = [k for k in doc if k != "sweep"]
        if outside:
            raise SweepFileError(
                path, f"{outside[0]!r} is outside [sweep]: with a [sweep] table every key goes under it"
            )
        doc = doc["sweep"]
    return sweep_fields(doc, path)


def read_toml(path) -> dict:
    """The TOML document at ``path`` (:class:`SweepFileError` when it cannot be read or parsed)."""
    import tomllib

    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise SweepFileError(path, f"cannot be read (cannot read the file: {exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepFileError(path, f"is not valid TOML ({exc})") from None


def sweep_fields(doc, path) -> dict:
    """The sweep of the table ``doc`` of the file ``path``, each key read and checked (see
    :func:`load_sweep_toml`)."""
    if not isinstance(doc, dict):
        raise SweepFileError(path, "[sweep] must be a table")
    d: dict = {}
    for key, value in doc.items():
        name = GRID_ALIASES.get(key, key)
        if name not in FILE_KEYS:
            raise SweepFileError(path, unknown_key(key, FILE_KEYS))
        if name in d:
            raise SweepFileError(path, f"gives {name} twice (as {key!r} and as its alias)")
        try:
            d[name] = _file_value(key, name, value)
        except SpecError as e:
            raise SweepFileError(path, str(e), e.field) from None
    return d


def parse_value(text: str):
    """An override value read as TOML (``1.5``, ``500``, ``true``, ``"x1"``); ``null`` or
    ``none`` is None; anything else that is not TOML is the plain string (``x1``)."""
    import tomllib

    text = text.strip()
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        pass
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("null", "none"):
        return None
    return text


def parse_override(text: str, parts=SPEC_PARTS) -> tuple[str, str, object]:
    """``"SECTION.KEY=VALUE"`` -> ``(section, key, value)``; ``parts``: the sections allowed."""
    key, eq, value = text.partition("=")
    section, dot, name = key.strip().partition(".")
    if not eq or not dot or not name.strip():
        raise SpecError(
            f"{text!r} is not valid: use SECTION.KEY=VALUE (PART.FIELD=VALUE with PART one of "
            f"{', '.join(parts)}), e.g. impact.sound_speed=1.5"
        )
    if section not in parts:
        raise SpecError(f"{text!r}: section {section!r} is not one of {', '.join(parts)}")
    return section, name.strip(), parse_value(value)


def apply_overrides(d: dict, overrides, parts=SPEC_PARTS) -> dict:
    """Apply ``SECTION.KEY=VALUE`` texts to the nested dict ``d`` (in place; returned)."""
    for text in overrides or ():
        section, name, value = parse_override(text, parts)
        sub = d.get(section)
        d[section] = sub = dict(sub or {})
        sub[name] = value
    return d


__all__ = [
    "SweepSpec",
    "realisation_seed",
    "point_key",
    "realisation_seconds",
    "parse_range",
    "SampleSpec",
    "MaterialSpec",
    "ImpactSpec",
    "ControlSpec",
    "SPEC_PARTS",
    "GRID_ALIASES",
    "RUNNER_KEYS",
    "SERVICE_KEYS",
    "FILE_KEYS",
    "GRID_FIELDS",
    "GRID_BOUNDS",
    "MAX_REALISATIONS",
    "check_grid_field",
    "unknown_key",
    "SweepFileError",
    "load_sweep_toml",
    "read_toml",
    "sweep_fields",
    "parse_value",
    "parse_override",
    "apply_overrides",
    "grid_from_flags",
    "refuse_repeated",
    "refuse_too_many",
    "MAX_GRID_VALUES",
]
