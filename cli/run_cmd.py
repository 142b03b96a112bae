"""``fraglab run`` (one realisation) and ``fraglab soundspeed``."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

from fraglab.engine.spec import H_BOUND, L_BOUND, V0_BOUND, RealisationSpec, RunCancelled, SimulationDiverged, SpecError

from .text import output_refused, usage_error


def _number(name, kind=float, minimum=0.0, strict=True):
    """argparse type: a ``kind`` number above (or, not strict, at least) ``minimum``."""

    def conv(text):
        try:
            v = kind(text)
        except ValueError:
            what = "a number" if kind is float else "an integer"
            raise argparse.ArgumentTypeError(f"--{name} = {text!r} is not {what}") from None
        if (v <= minimum) if strict else (v < minimum):
            bound = ">" if strict else ">="
            raise argparse.ArgumentTypeError(f"--{name} = {text} is out of range: must be {bound} {minimum:g}")
        return v

    return conv


def _bounded(name, bound):
    """argparse type: a number inside the spec's ``bound`` (fraglab.engine.spec.Bound), with
    the message the spec itself gives for that field."""

    def conv(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"--{name} = {text!r} is not a number") from None
        if not bound.contains(v):
            raise argparse.ArgumentTypeError(f"--{name} = {text} is out of range: must be {bound.text()}")
        return v

    return conv


def register(sub) -> None:
    p = sub.add_parser(
        "run",
        help="run one impact realisation locally",
        description="Run one impact realisation (docs/model.md) and print its fragment statistics.",
    )
    p.add_argument("--L", type=_bounded("L", L_BOUND), default=30.0, help="side of the square base [<d>] (default 30)")
    p.add_argument("--H", type=_bounded("H", H_BOUND), default=3.0, help="plate thickness [<d>] (default 3)")
    p.add_argument("--v0", type=_bounded("v0", V0_BOUND), default=0.2, help="impact speed [c] (default 0.2)")
    p.add_argument("--seed", type=_number("seed", int, 0, strict=False), default=1, help="realisation seed (default 1)")
    p.add_argument(
        "--sound-speed",
        type=_number("sound-speed"),
        default=None,
        help="use this c [sqrt(E_b/rho_p)] instead of the measured one",
    )
    p.add_argument("--dt", type=_number("dt"), default=None, help="time step [t0] (default 0.02)")
    p.add_argument("--max-steps", type=int, default=None, help="hard step cap (default from 20 L/c)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--out", metavar="FILE.h5", help="write the realisation as HDF5 (results format)")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    p.add_argument("--vtk", metavar="DIR", help="write ParaView snapshots (.vtu + .pvd) to DIR")
    p.add_argument("--vtk-every", type=int, default=500, help="steps between VTK snapshots (default 500)")
    p.add_argument(
        "--pictures",
        metavar="DIR",
        help="draw the pictures of the fragments into DIR: plate.png, "
        "regions.png, classes.png (docs/python-api.md, Pictures)",
    )
    p.add_argument(
        "--animate",
        action="store_true",
        help="with --pictures: also the breakup in time (animation.gif and the print panel frames.png)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)

    s = sub.add_parser(
        "soundspeed",
        help="measure the sound speed c of the model material",
        description="Measure c by a plane longitudinal pulse (docs/model.md 8); cached per material.",
    )
    s.add_argument("--L", type=_number("L"), default=30.0, help="sample side [<d>] (default 30)")
    s.add_argument("--H", type=_number("H"), default=15.0, help="sample thickness [<d>] (default 15)")
    s.add_argument("--samples", type=int, default=3, help="number of packings (default 3)")
    s.add_argument(
        "--set",
        action="append",
        metavar="SECTION.KEY=VALUE",
        help="override a material or sample field, the value read as TOML, e.g. material.mu=0.5 "
        "or sample.dd=0.1 (repeatable; as for `fraglab sweep`)",
    )
    s.add_argument("--json", action="store_true", help="print as JSON")
    s.set_defaults(func=cmd_soundspeed)


def _spec(args) -> RealisationSpec:
    d = {"sample": {"L": args.L, "H": args.H}, "impact": {"v0": args.v0}, "control": {}, "seed": args.seed}
    if args.sound_speed:
        d["impact"]["sound_speed"] = args.sound_speed
    if args.dt:
        d["control"]["dt"] = args.dt
    if args.max_steps:
        d["control"]["max_steps"] = args.max_steps
    return RealisationSpec.from_dict(d)


def summary(result) -> dict:
    return {
        "particles": result.n_particles,
        "beams": result.n_beams,
        "broken_beams": result.n_broken,
        "fragments": result.n_fragments,
        "largest_fragment_fraction": result.largest_fraction,
        "M2_over_M1": result.m2_over_m1,
        "steps": result.steps,
        "relaxed": result.relaxed,
        "stop_reason": result.stop_reason,
        "wall_time_s": result.wall_time,
        "sound_speed": result.sound_speed,
        "packing_fraction": result.packing_fraction,
        "impacted": result.n_impacted,
        "seed": result.seed,
        "spec_hash": result.spec_hash,
        "model_version": result.model_version,
    }


def _refusal(args) -> str | None:
    """What is wrong with ``fraglab run``'s flags before anything runs, or None."""
    if args.H > args.L:
        return f"--H = {args.H} is out of range: must be <= --L ({args.L})"
    if args.animate and not args.pictures:
        return "--animate needs --pictures DIR"
    if args.vtk and args.pictures:
        return "--vtk and --pictures cannot be combined: run twice"
    return None


def _run(spec, args, progress):
    """``(result, plate, frames)`` of the run ``args`` asks for: plain, with VTK snapshots, or
    with the pictures' plate (and the animation's frames)."""
    if args.vtk:
        return _run_with_vtk(spec, args.vtk, args.vtk_every, progress), None, None
    if args.pictures:
        from fraglab.engine.figures.pictures import recompute

        plate, result, frames = recompute(spec, frames=args.animate, progress=progress)
        return result, plate, frames
    from fraglab.engine.run.realisation import run_realisation

    return run_realisation(spec, progress=progress), None, None


def _progress_bar(quiet: bool):
    """A counter on stderr with the phase as its label (the step count is open-ended: the run
    ends when the body has relaxed), and its callback; (None, no-op) when ``quiet``."""
    if quiet:
        return None, lambda d: None
    from tqdm import tqdm

    bar = tqdm(total=None, unit="step", desc="impact", file=sys.stderr)

    def progress(d):
        bar.set_description_str(PHASES[d["phase"]], refresh=False)
        bar.update(d["step"] - bar.n)
        bar.set_postfix(broken=d["n_broken"], E_el=f"{d['e_el']:.2e}")

    return bar, progress


def _print_summary(out: dict, c_seconds) -> None:
    print(f"particles            {out['particles']}")
    print(f"beams                {out['beams']}")
    print(f"broken beams         {out['broken_beams']}")
    print(f"fragments            {out['fragments']}")
    print(f"largest fragment     {out['largest_fragment_fraction']:.4f} of the mass")
    print(f"M2/M1                {out['M2_over_M1']:.4g} (largest removed, rho_p <d>^3)")
    print(f"steps                {out['steps']} ({out['stop_reason']})")
    print(f"wall time            {out['wall_time_s']:.2f} s")
    if c_seconds is not None:
        print(
            f"sound speed c        {out['sound_speed']:.4g} sqrt(E_b/rho_p), measured first in {c_seconds:.0f} s "
            "(once: cached for later runs)"
        )
    if "out" in out:
        print(f"written              {out['out']}")
    for kind, path in out.get("pictures", {}).items():
        print(f"picture {kind:<12} {path}")


def cmd_run(args) -> int:
    refusal = _refusal(args)
    if refusal:
        print(f"fraglab: error: {refusal}", file=sys.stderr)
        return 2
    if args.out and os.path.isdir(args.out):
        return usage_error(f"--out {args.out} is a directory: give the name of a file")
    if args.out and os.path.exists(args.out) and not args.overwrite:
        return output_refused(args.out, "exists")
    try:
        spec = _spec(args)
    except SpecError as e:
        print(f"fraglab: error: {e}", file=sys.stderr)
        return 2
    quiet = args.no_progress or args.json
    c_seconds = measure_sound_speed_first(spec, show=not quiet)
    bar, progress = _progress_bar(quiet)
    try:
        result, plate, frames = _run(spec, args, progress)
    except (SimulationDiverged, RunCancelled) as e:
        print(f"fraglab: error: {e}", file=sys.stderr)
        return 1
    finally:
        if bar is not None:
            bar.close()
    out = summary(result)
    if c_seconds is not None:
        out["sound_speed_measurement_s"] = c_seconds
    if args.out:
        from fraglab.engine.run.results_file import write_results

        write_results(
            args.out,
            [(spec.sample.H, spec.impact.v0, [result])],
            attrs={"kind": "realisation", "spec_json": json.dumps(spec.to_dict(), sort_keys=True)},
            labels={result.spec_hash: plate.labels} if plate is not None else None,
        )
        out["out"] = os.path.abspath(args.out)
    if plate is not None:
        from fraglab.engine.figures.pictures import write_pictures

        out["pictures"] = {k: os.path.abspath(v) for k, v in write_pictures(args.pictures, plate, frames).items()}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        _print_summary(out, c_seconds)
    return 0


PHASES = {0: "impact", 1: "relaxation"}  # the run's phases (docs/model.md 9.4)


def measure_sound_speed_first(spec, show: bool = True, bar: bool = True) -> float | None:
    """Measure the sound speed c of ``spec``'s material now, with a message and a bar
    on stderr, when the run will need it and it is not cached (docs/model.md 8: three
    30 x 30 x 15 packings and a pulse through each, minutes, once per material);
    ``show``: the messages, ``bar``: the bar as well.  Returns the seconds it took, or
    None when nothing was measured."""
    from fraglab.engine.run.soundspeed import PROTOCOL_SAMPLES, sound_speed, sound_speed_cached

    if spec.impact.sound_speed is not None or sound_speed_cached(spec.material, spec.sample):
        return None
    t0 = time.perf_counter()
    if show:
        print(
            "fraglab: measuring the sound speed c of this material first, once (a pulse through "
            f"{PROTOCOL_SAMPLES} packings of 30 x 30 x 15 <d>: several minutes; cached for every later run)",
            file=sys.stderr,
        )
    meter = None
    if show and bar:
        from tqdm import tqdm

        meter = tqdm(total=2 * PROTOCOL_SAMPLES, unit="stage", desc="sound speed", file=sys.stderr)

    def progress(done, total, stage):
        if meter is not None:
            meter.update(done - meter.n)
            meter.set_postfix_str(stage)

    try:
        c = sound_speed(spec.material, spec.sample, progress=progress)
    finally:
        if meter is not None:
            meter.close()
    seconds = time.perf_counter() - t0
    if show:
        print(f"fraglab: c = {c:.4g} sqrt(E_b/rho_p), measured in {seconds:.0f} s", file=sys.stderr)
    return seconds


def _run_with_vtk(spec, directory, every, progress):
    from fraglab.engine.io.vtk_snapshots import snapshot_callback
    from fraglab.engine.run.realisation import run_realisation

    return run_realisation(spec, progress=progress, snapshot=snapshot_callback(directory), snapshot_every=every)


SOUNDSPEED_PARTS = ("material", "sample")


def soundspeed_specs(args):
    """``(MaterialSpec, SampleSpec)`` of ``fraglab soundspeed``: the defaults, --L and --H,
    then the --set overrides (material.* and sample.*)."""
    from fraglab.engine.spec import MaterialSpec, SampleSpec

    from .grid_flags import apply_set_options

    d = apply_set_options({"material": {}, "sample": {"L": args.L, "H": args.H}}, args.set, SOUNDSPEED_PARTS)
    for part, klass in (("material", MaterialSpec), ("sample", SampleSpec)):
        allowed = {f.name for f in dataclasses.fields(klass)}
        bad = sorted(f"{part}.{k}" for k in d[part] if k not in allowed)
        if bad:
            raise SpecError(f"--set: unknown field(s) {bad}: allowed are {sorted(allowed)}")
    material, sample = MaterialSpec(**d["material"]), SampleSpec(**d["sample"])
    material.validate()
    sample.validate()
    return material, sample


def cmd_soundspeed(args) -> int:
    from fraglab.engine.run.soundspeed import measure_sound_speed

    if args.H > args.L or args.samples < 1:
        print("fraglab: error: need --H <= --L and --samples >= 1", file=sys.stderr)
        return 2
    try:
        material, sample = soundspeed_specs(args)
    except SpecError as e:
        print(f"fraglab: error: {e}", file=sys.stderr)
        return 2
    r = measure_sound_speed(
        material, L=sample.L, H=sample.H, samples=args.samples, dd=sample.dd, mu_sed=sample.mu_sed, l_cut=sample.l_cut
    )
    if args.json:
        print(json.dumps(r, indent=2))
    else:
        print(
            f"measured c    {r['c']:.4f} +- {r['c_std']:.4f} sqrt(E_b/rho_p)  ({r['samples']} samples, "
            f"{r['L']:g} x {r['L']:g} x {r['H']:g})"
        )
        if r.get("c_peak") is not None:
            print(
                f"peak speed    {r['c_peak']:.4f} +- {r['c_peak_std']:.4f} sqrt(E_b/rho_p)  "
                f"(arrival of the first peak, docs/model.md 8.3; not used to scale v0)"
            )
        print(f"analytical    {r['c_analytical']:.4f} sqrt(E_b/rho_p)  (affine axial estimate, docs/model.md 8.2)")
    return 0
