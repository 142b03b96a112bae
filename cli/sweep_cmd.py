"""``fraglab sweep``: a local parameter sweep with one progress bar, into an HDF5 file."""

from __future__ import annotations

import logging
import os
import sys

from fraglab.engine import SpecError

from .grid_flags import GRID_FLAGS, add_grid_flags, grid_from_args, load_spec_file
from .text import output_refused, plural

log = logging.getLogger(__name__)


def build_sweep_spec(args):
    """SweepSpec from a TOML file (``--spec``) with command-line values taking precedence."""
    from fraglab.engine.run.sweepgrid import SERVICE_KEYS, SweepSpec

    d = load_spec_file(args.spec) if args.spec else {}
    out = d.pop("out", None)
    jobs = d.pop("jobs", None)
    for key in SERVICE_KEYS:  # the service's keys of a file that `fraglab submit` reads too
        if d.pop(key, None) is not None:
            log.info("--spec %s: %s is for `fraglab submit`; a local sweep ignores it", args.spec, key)
    d = grid_from_args(d, args)
    for key in ("thicknesses", "velocities", "realisations"):
        if key not in d:
            raise SpecError(f"{GRID_FLAGS[key]} is required (or give it in the --spec file)")
    spec = SweepSpec.from_dict(d).validate()
    return spec, (args.out or out), (args.jobs if args.jobs is not None else jobs)


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.2g} h" if seconds >= 5400 else f"{max(1, round(seconds / 60))} min"


def dry_run_text(spec, out: str, jobs) -> str:
    """What ``--dry-run`` prints: the grid, what the output file already holds, and the
    expected cost (fraglab.engine.run.sweepgrid.realisation_seconds)."""
    from fraglab.engine.run.sweep import load_existing

    tasks = [(H, v0, r, t, t.spec_hash()) for H, v0, r, t in spec.tasks()]
    stored = len(load_existing(out, tasks))
    todo = spec.n_tasks - stored
    procs = jobs or os.cpu_count() or 1
    per_task = spec.core_seconds() / spec.n_tasks
    hs = ", ".join(f"{h:g}" for h in spec.thicknesses)
    vs = ", ".join(f"{v:g}" for v in spec.velocities)
    n = spec.n_tasks
    lines = [
        f"{plural(n, 'realisation')}: H = [{hs}], v0 = [{vs}] c, {spec.realisations} per point, "
        f"seed {spec.seed} -> {out}"
    ]
    if stored:
        lines.append(f"{stored} already in {out}, {todo} to compute")
    lines.append(
        f"expected cost: about {_hours(todo * per_task)} of one core, {_hours(todo * per_task / procs)} "
        f"on {plural(procs, 'process', 'processes')} (quiet cores as in bench/README.md; "
        f"a loaded machine or low velocities can take 2-3x longer)"
    )
    return "\n".join(lines)


def run_refusing(args, run):
    """``run()`` (a sweep or a screen), its refusals as the CLI's one line: an output file it
    cannot use, a bad spec (exit 2), no Dask or no scheduler at ``--scheduler`` (exit 1)."""
    from fraglab.engine.run.sweep import OutputFileError

    try:
        return run()
    except OutputFileError as exc:
        return output_refused(exc.path, exc.reason)
    except SpecError as exc:
        print(f"fraglab: error: {exc}", file=sys.stderr)
        return 2
    except (ImportError, OSError) as exc:
        if not getattr(args, "scheduler", None):  # a command without --scheduler: not the cluster's
            raise
        # no dask installed, or no scheduler answering at the address
        print(f"fraglab: error: --scheduler {args.scheduler}: {exc}", file=sys.stderr)
        return 1


def cmd_sweep(args) -> int:
    return run_refusing(args, lambda: _sweep(args))


def _sweep(args) -> int:
    from fraglab.engine.run.sweep import run_local_sweep

    spec, out, jobs = build_sweep_spec(args)
    if not out:
        raise SpecError('--out is required (or give out = "file.h5" in the --spec file)')
    if jobs is not None and not (isinstance(jobs, int) and 1 <= jobs <= 4096):
        raise SpecError(f"--jobs = {jobs!r} is out of range: must be an integer in [1, 4096]")
    if args.scheduler and args.jobs is not None:
        raise SpecError("--jobs sets local processes: with --scheduler the cluster's workers run the sweep")
    if args.dry_run:
        print(dry_run_text(spec, out, jobs))
        return 0
    if not args.scheduler:  # a cluster's workers measure c where they run
        from fraglab.cli.run_cmd import measure_sound_speed_first

        measure_sound_speed_first(next(spec.tasks())[3], bar=not args.no_progress)
    report = run_local_sweep(
        spec, out, jobs=jobs, progress=not args.no_progress, overwrite=args.overwrite, scheduler=args.scheduler
    )
    msg = (
        f"{plural(report.done, 'realisation')} computed, {report.skipped} already in {out}, "
        f"{len(report.failed)} failed, {report.wall_time:.1f} s"
    )
    print(msg, file=sys.stderr)
    for H, v0, r, err in report.failed[:10]:
        print(f"  failed: H={H} v0={v0} r={r}: {err}", file=sys.stderr)
    return 1 if report.failed else 0


def register(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a local parameter sweep (H x v0 x realisations) into an HDF5 file",
        description="Run every realisation of a grid of thicknesses and velocities on local "
        "worker processes, with one progress bar; resumes from --out if it exists.",
    )
    p.add_argument(
        "--spec",
        metavar="FILE.toml",
        help="sweep spec file (see examples/sweep_small.toml); command-line options override its values",
    )
    add_grid_flags(p)
    p.add_argument("--out", help="output HDF5 file (resumed if it exists)")
    p.add_argument("--jobs", type=int, help=f"worker processes (default: all {os.cpu_count()} cores)")
    p.add_argument(
        "--scheduler",
        metavar="ADDR",
        default=None,
        help="run on the workers of the Dask cluster whose scheduler is at ADDR (tcp://HOST:PORT; "
        "needs fraglab[dask]) instead of local processes",
    )
    p.add_argument("--overwrite", action="store_true", help="start over instead of resuming --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--dry-run", action="store_true", help="print the grid and exit")
    p.set_defaults(func=cmd_sweep)
