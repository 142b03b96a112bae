"""``fraglab picture``: the pictures of one stored realisation (docs/python-api.md, Pictures)."""

from __future__ import annotations

import argparse
import os
import sys

from .run_cmd import PHASES
from .text import fail, usage_error

KINDS = ("plate", "regions", "classes", "animation", "frames")


def _point(text: str) -> tuple[float, float]:
    try:
        H, v0 = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--point = {text!r}: must be H,v0 (two numbers, e.g. 3,0.22)") from None
    return H, v0


def register(sub) -> None:
    p = sub.add_parser(
        "picture",
        help="draw a stored realisation's fragments (plate, regions, classes, animation)",
        description="Draw the pictures of one realisation of a results file: the reassembled "
        "plate, the mass ranges of p(m), the classes with their boxes, or the "
        "breakup in time. Uses the file's fragment labels where it kept them, "
        "otherwise runs the realisation again (deterministic: the same fragments).",
    )
    p.add_argument("file", metavar="FILE.h5", help="a results file (fraglab run --out, sweep, fetch)")
    p.add_argument("--point", type=_point, required=True, metavar="H,v0", help="the grid point, e.g. 3,0.22")
    p.add_argument("--realisation", type=int, default=0, metavar="K", help="realisation index at the point (default 0)")
    p.add_argument("--kind", choices=KINDS, default="plate", help="which picture (default plate)")
    p.add_argument(
        "--pooled",
        action="store_true",
        help="regions: p(m) of the whole point (all its realisations) instead of this realisation's",
    )
    p.add_argument("-o", "--out", required=True, metavar="OUT", help="output file: .png (.gif or .mp4 for animation)")
    p.set_defaults(func=cmd_picture)


def _within_limits(spec) -> None:
    """The service's size limits (and their settings, FRAGLAB_MAX_PARTICLES, ...) on the plate
    a file's spec describes, before it is rebuilt here."""
    from fraglab.engine.spec import SpecError
    from fraglab.service.config import Settings
    from fraglab.service.limits import LimitExceeded, check_realisation

    s = Settings.from_env()
    try:
        check_realisation(
            spec, max_particles=s.max_particles, max_task_steps=s.max_task_steps, max_n_quiet=s.max_n_quiet
        )
    except LimitExceeded as e:
        raise SpecError(f"the file's spec is too large to rebuild here: {e}", e.field) from None


def cmd_picture(args) -> int:
    from fraglab.engine.figures.pictures import DPI, NotTheStoredResult, stored_plate, write_picture
    from fraglab.engine.spec import SpecError

    H, v0 = args.point
    bar = {}

    def progress(d):  # called only when the realisation runs again
        if "bar" not in bar:
            from tqdm import tqdm

            bar["bar"] = tqdm(total=None, unit="step", desc="recomputing", file=sys.stderr)
        bar["bar"].set_description_str(f"recomputing ({PHASES[d['phase']]})", refresh=False)
        bar["bar"].update(d["step"] - bar["bar"].n)

    try:
        plate, frames = stored_plate(
            args.file,
            H,
            v0,
            args.realisation,
            frames=args.kind in ("animation", "frames"),
            progress=progress,
            check=_within_limits,
        )
        if args.pooled and args.kind == "regions":
            from fraglab.engine.analysis.options import AnalysisOptions
            from fraglab.engine.analysis.regions import region_boundaries
            from fraglab.engine.figures.pictures import regions_figure
            from fraglab.engine.figures.pictures.stored import find_point
            from fraglab.engine.io.results_io import read_sweep_h5

            points, _ = read_sweep_h5(args.file)
            point = points[find_point(points, H, v0)]
            # the destroyed zone of the point (docs/analysis.md, "Regions of the plate") as a circle
            zone = region_boundaries(point, AnalysisOptions(n_boot=0))[0][1:]
            regions_figure(plate, point=point, region_radii=zone).savefig(args.out, dpi=DPI)
            path = args.out
        else:
            path = write_picture(args.kind, plate, args.out, frames)
    except (SpecError, ValueError, OSError) as e:  # SpecError: LimitExceeded, ResultsFileError: a ValueError
        return usage_error(str(e))
    except NotTheStoredResult as e:
        return fail(str(e))
    finally:
        if "bar" in bar:
            bar["bar"].close()
    print(os.path.abspath(path))
    return 0
