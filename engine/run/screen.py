"""A screen: one sweep grid run for several variants of the model's open choices, each into its
own sweep file, with the same seeds (paired realisations: the same packings and impact sites),
resumable like a sweep (issue 33, docs/calibration.md).

The file (examples/screen_contacts.toml)::

    [sweep]                      # the grid every variant runs: the keys of a sweep file
    H = [3, 11]
    v0 = "0.1:1:6"
    realisations = 5
    seed = 42
    sample = { L = 30 }

    [variants.model-6]           # no overrides: the defaults of this engine

    [variants.no-contact-losses]
    material = { zeta_n = 0.0, gamma_t = 0.0 }

A variant gives partial ``sample`` / ``material`` / ``impact`` / ``control`` tables, laid over
the grid's own; ``fraglab screen FILE -o DIR`` writes ``DIR/<variant>.h5`` for each, and
``fraglab report DIR`` compares them (:mod:`fraglab.engine.report.screen`).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass

from ..spec import SpecError
from .sweepgrid import SPEC_PARTS, SweepFileError, SweepSpec, read_toml, sweep_fields, unknown_key

#: a variant's name is its file's name
VARIANT_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
#: the attributes a screen's sweep file carries beside the sweep's own
ATTR_SCREEN, ATTR_VARIANT, ATTR_OVERRIDES = "screen", "screen_variant", "screen_overrides"
MAX_VARIANTS = 100


@dataclass(frozen=True)
class Variant:
    """One variant: its name and its overrides (part -> {field: value})."""

    name: str
    overrides: dict

    def sweep(self, grid: SweepSpec) -> SweepSpec:
        """The grid with this variant's overrides laid over its parts, validated."""
        parts = {p: {**getattr(grid, p), **self.overrides.get(p, {})} for p in SPEC_PARTS}
        try:
            return SweepSpec(
                thicknesses=grid.thicknesses,
                velocities=grid.velocities,
                realisations=grid.realisations,
                seed=grid.seed,
                **parts,
            ).validate()
        except SpecError as e:
            raise SpecError(f"variant {self.name!r}: {e}", e.field) from None


@dataclass(frozen=True)
class ScreenSpec:
    """The grid and its variants (in the file's order)."""

    name: str
    grid: SweepSpec
    variants: tuple[Variant, ...]

    def sweeps(self) -> list[tuple[Variant, SweepSpec]]:
        return [(v, v.sweep(self.grid)) for v in self.variants]

    def path(self, out_dir, variant: Variant) -> str:
        return os.path.join(os.fspath(out_dir), f"{variant.name}.h5")

    def attrs(self, variant: Variant) -> dict:
        """What each variant's file records of the screen."""
        return {
            ATTR_SCREEN: self.name,
            ATTR_VARIANT: variant.name,
            ATTR_OVERRIDES: json.dumps(variant.overrides, sort_keys=True),
        }


def _variant(path, name, table) -> Variant:
    if not VARIANT_NAME.match(str(name)):
        raise SweepFileError(path, f"variant name {name!r} is not valid: letters, digits, '_', '-', '.' (a file name)")
    if not isinstance(table, dict):
        raise SweepFileError(path, f"[variants.{name}] must be a table")
    for part, value in table.items():
        if part not in SPEC_PARTS:
            raise SweepFileError(path, f"[variants.{name}]: {unknown_key(part, SPEC_PARTS)}")
        if not isinstance(value, dict):
            raise SweepFileError(path, f"[variants.{name}]: {part} must be a table ({part} = {{ ... }})")
    return Variant(str(name), {p: dict(v) for p, v in table.items()})


def load_screen_toml(path) -> ScreenSpec:
    """Read a screen file (see the module); every variant's sweep is validated, and an unknown
    key, a bad value or a variant that breaks a bound is refused naming it
    (:class:`~fraglab.engine.run.sweepgrid.SweepFileError`)."""
    doc = read_toml(path)
    extra = [k for k in doc if k not in ("sweep", "variants")]
    if extra:
        raise SweepFileError(path, unknown_key(extra[0], ("sweep", "variants")))
    if "sweep" not in doc or "variants" not in doc:
        raise SweepFileError(path, "a screen needs a [sweep] table (the grid) and at least one [variants.NAME]")
    fields = sweep_fields(doc["sweep"], path)
    runner = [k for k in fields if k not in ("thicknesses", "velocities", "realisations", "seed", *SPEC_PARTS)]
    if runner:
        raise SweepFileError(path, f"[sweep] {runner[0]!r} is not a key of a screen's grid (give -o DIR, -j N)")
    for key in ("thicknesses", "velocities", "realisations"):
        if key not in fields:
            raise SweepFileError(path, f"[sweep] needs {key}")
    if not isinstance(doc["variants"], dict) or not doc["variants"]:
        raise SweepFileError(path, "[variants] needs at least one [variants.NAME] table")
    if len(doc["variants"]) > MAX_VARIANTS:
        raise SweepFileError(path, f"{len(doc['variants'])} variants: at most {MAX_VARIANTS} are allowed")
    try:
        grid = SweepSpec.from_dict(fields).validate()
    except SpecError as e:
        raise SweepFileError(path, str(e), e.field) from None
    screen = ScreenSpec(
        os.path.splitext(os.path.basename(os.fspath(path)))[0],
        grid,
        tuple(_variant(path, n, t) for n, t in doc["variants"].items()),
    )
    try:
        screen.sweeps()
    except SpecError as e:
        raise SweepFileError(path, str(e), e.field) from None
    return screen


def run_screen(screen: ScreenSpec, out_dir, only=None, **sweep_kw) -> list:
    """Run every variant (or those named in ``only``) into ``out_dir/<variant>.h5`` through
    :func:`fraglab.engine.run.sweep.run_local_sweep` (``sweep_kw``: jobs, progress, scheduler,
    max_tasks); a rerun resumes each file.  Returns ``[(variant, SweepReport)]``."""
    from .sweep import run_local_sweep

    os.makedirs(out_dir, exist_ok=True)
    out = []
    for variant, sweep in screen.sweeps():
        if only and variant.name not in only:
            continue
        report = run_local_sweep(sweep, screen.path(out_dir, variant), attrs=screen.attrs(variant), **sweep_kw)
        out.append((variant, report))
    return out
