"""The grid of a sweep on the command line, shared by ``fraglab sweep`` and ``fraglab submit``:
the spec file, the flags ``--H --v0 -r/--realisations --seed --L --sound-speed`` and the
``--set`` overrides (:func:`fraglab.engine.run.sweepgrid.grid_from_flags` makes the grid).  A grid
value out of range is refused naming its flag (or the spec file's key) before anything is computed."""

from __future__ import annotations

from fraglab.engine import SpecError

#: The flag of each grid field (fraglab.engine.run.sweepgrid.GRID_FIELDS); ``args`` holds it without "--".
GRID_FLAGS = {"thicknesses": "--H", "velocities": "--v0", "realisations": "--realisations", "seed": "--seed"}


def load_spec_file(path) -> dict:
    """The sweep file of ``--spec``, its errors naming the flag."""
    from fraglab.engine.run.sweepgrid import SweepFileError, load_sweep_toml

    try:
        return load_sweep_toml(path)
    except SweepFileError as exc:
        raise SpecError(f"--spec {exc}") from None


def apply_set_options(d: dict, texts, parts=None) -> dict:
    """``--set SECTION.KEY=VALUE`` options applied to ``d``, their errors naming the flag."""
    from fraglab.engine.run.sweepgrid import SPEC_PARTS, apply_overrides

    try:
        return apply_overrides(d, texts, parts or SPEC_PARTS)
    except SpecError as exc:
        raise SpecError(f"--set {exc}") from None


def add_grid_flags(p) -> None:
    """The grid flags of a sweep command's parser."""
    p.add_argument("--H", nargs="+", metavar="RANGE", help="plate thicknesses [<d>]: a:b:n, a,b,c or values")
    p.add_argument("--v0", nargs="+", metavar="RANGE", help="impact speeds [c]: a:b:n, a,b,c or values")
    p.add_argument("--realisations", "-r", type=int, metavar="N", help="realisations per (H, v0) point")
    p.add_argument("--seed", type=int, help="sweep seed (realisation seeds derive from it, H, v0 and r; default 0)")
    p.add_argument("--L", type=float, help="side of the square base [<d>] (default 30)")
    p.add_argument(
        "--sound-speed", type=float, metavar="C", help="sound speed c in sqrt(E_b/rho_p) (default: measured and cached)"
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="SECTION.KEY=VALUE",
        help="override a spec field, the value read as TOML, e.g. --set control.n_quiet=500 (repeatable)",
    )


def grid_from_args(body: dict, args) -> dict:
    """``body`` (a spec file's sweep, or {}) with the grid flags of ``args`` and their ``--set``
    overrides applied; errors are SpecErrors naming the flag."""
    from fraglab.engine.run.sweepgrid import check_grid_field, grid_from_flags

    body = grid_from_flags(
        body,
        H=args.H or (),
        v0=args.v0 or (),
        realisations=args.realisations,
        seed=args.seed,
        L=args.L,
        sound_speed=args.sound_speed,
    )
    for name, flag in GRID_FLAGS.items():
        if getattr(args, flag[2:]) is not None:
            check_grid_field(name, body[name], flag)
    apply_set_options(body, args.set)
    return body
