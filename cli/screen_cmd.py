"""``fraglab screen``: one sweep grid for several variants of the model's choices, each into its
own sweep file in a directory, resumable (:mod:`fraglab.engine.run.screen`); ``fraglab report DIR``
compares them."""

from __future__ import annotations

import os
import sys

from fraglab.engine import SpecError

from .sweep_cmd import dry_run_text, run_refusing
from .text import plural


def cmd_screen(args) -> int:
    return run_refusing(args, lambda: _screen(args))


def _screen(args) -> int:
    from fraglab.engine.run.screen import load_screen_toml, run_screen

    screen = load_screen_toml(args.file)
    names = [v.name for v in screen.variants]
    unknown = [n for n in args.variants or () if n not in names]
    if unknown:
        raise SpecError(f"--variants {unknown[0]!r} is not a variant of {args.file}: it has {', '.join(names)}")
    if args.jobs is not None and not 1 <= args.jobs <= 4096:
        raise SpecError(f"--jobs = {args.jobs} is out of range: must be an integer in [1, 4096]")
    if args.scheduler and args.jobs is not None:
        raise SpecError("--jobs sets local processes: with --scheduler the cluster's workers run the screen")
    chosen = [(v, s) for v, s in screen.sweeps() if not args.variants or v.name in args.variants]
    if args.dry_run:
        for v, s in chosen:
            print(f"variant {v.name} ({v.overrides or 'the defaults'}):")
            print("  " + dry_run_text(s, screen.path(args.out, v), args.jobs).replace("\n", "\n  "))
        return 0
    if not args.scheduler:  # each variant's material measures its own c first
        from fraglab.cli.run_cmd import measure_sound_speed_first

        for _, s in chosen:
            measure_sound_speed_first(next(s.tasks())[3], bar=not args.no_progress)
    reports = run_screen(
        screen, args.out, only=args.variants, jobs=args.jobs, progress=not args.no_progress, scheduler=args.scheduler
    )
    failed = 0
    for v, r in reports:
        failed += len(r.failed)
        print(
            f"{v.name}: {plural(r.done, 'realisation')} computed, {r.skipped} already in {r.path}, "
            f"{len(r.failed)} failed, {r.wall_time:.1f} s",
            file=sys.stderr,
        )
    print(f"compare them: fraglab report {args.out} -o {os.path.join(args.out, 'report')}", file=sys.stderr)
    return 1 if failed else 0


def register(sub) -> None:
    p = sub.add_parser(
        "screen",
        help="run one sweep grid for several variants of the model's choices (a screen)",
        description="Run the grid of FILE's [sweep] table once for every [variants.NAME] table (partial "
        "sample/material/impact/control overrides), with the same seeds, into OUT/NAME.h5 each; "
        "resumes every file. `fraglab report OUT` compares the variants (v_c, v_split, alpha).",
    )
    p.add_argument("file", help="screen file (see examples/screen_contacts.toml)")
    p.add_argument("-o", "--out", required=True, help="directory of the variants' sweep files (created)")
    p.add_argument("--variants", nargs="+", metavar="NAME", help="run only these variants")
    p.add_argument("--jobs", type=int, help=f"worker processes (default: all {os.cpu_count()} cores)")
    p.add_argument(
        "--scheduler",
        metavar="ADDR",
        default=None,
        help="run on the workers of the Dask cluster whose scheduler is at ADDR (needs fraglab[dask])",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--dry-run", action="store_true", help="print each variant's grid and cost, and exit")
    p.set_defaults(func=cmd_screen)
