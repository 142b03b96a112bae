"""fraglab against LAMMPS on the plate benchmark, interleaved in one run, and a campaign estimate.

One command runs, round by round, fraglab's ``step-H3`` / ``step-H15`` cases of
``bench/engine_throughput.py`` (L = 30, impact at 0.2 c, 2000 steps, one thread) and the
same plates in LAMMPS through the project's own harness, ``bench/lammps/run.py`` (the same
spheres, the same Delaunay bonds and the same impact, as bpm/rotational bonds plus granular
Hertz, one thread), and prints LAMMPS's bond-steps/s, fraglab's beam-steps/s, their ratio
and the bonds each code broke.  Then it times whole realisations on one thread (packing
built inside the timed call, as in a sweep) at H = 3, 7, 11 and 15 (--realisation-thicknesses)
for v0 = 0.2 c and 0.5 c, and estimates the core-hours of the paper's campaign, 2000
realisations x 10 velocities x H = 3, 5, ..., 15, interpolating the time per realisation
linearly in H between the measured thicknesses.

Usage:
    python bench/compare_peers.py [--rounds 2] [--skip-peers] [--skip-realisations] [--json]
The harness installs LAMMPS's PyPI wheel into $PEERS_OUT (default /tmp/fraglab-peers) on
first use (bench/README.md).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
log = logging.getLogger("compare_peers")

CAMPAIGN_H = (3, 5, 7, 9, 11, 13, 15)
CAMPAIGN_REALISATIONS = 2000
CAMPAIGN_VELOCITIES = 10
#: issue 34's study: `fraglab sweep --H 3 5 7 9 11 13 15 --v0 0.05:1:14 --realisations 2000`
STUDY_VELOCITIES = 14


def run_fraglab_case(case: str, steps: int, extra=()) -> list[dict]:
    """One case of bench/engine_throughput.py in its own process (its JSON records).  All cases
    share one cache directory (main sets FRAGLAB_CACHE): kernels compile once, packings of
    the step cases are built once."""
    env = dict(os.environ)
    cmd = [
        sys.executable,
        os.path.join(HERE, "engine_throughput.py"),
        "--json",
        "--cases",
        case,
        "--steps",
        str(steps),
        *extra,
    ]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")]


def run_lammps_case(H: int, steps: int) -> dict:
    """The step case's plate in LAMMPS (bench/lammps/run.py, its own process): its JSON record.
    It shares the step cases' packing cache (FRAGLAB_CACHE)."""
    cmd = [sys.executable, os.path.join(HERE, "lammps", "run.py"), "--H", str(H), "--steps", str(steps)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")][-1]


def campaign_core_hours(seconds_at: dict[int, float], velocities: int = CAMPAIGN_VELOCITIES) -> float:
    """Core-hours of 2000 x ``velocities`` x H = 3..15 from measured seconds per realisation
    at some H (linear interpolation in H, constant extrapolation outside the measured range)."""
    import numpy as np

    hs = sorted(seconds_at)
    t = np.interp(CAMPAIGN_H, hs, [seconds_at[h] for h in hs])
    return float(t.sum() * CAMPAIGN_REALISATIONS * velocities / 3600.0)


def dry_run_core_hours() -> float:
    """What `fraglab sweep --dry-run` predicts for issue 34's study (its cost model)."""
    from fraglab.engine.run.sweepgrid import SweepSpec, parse_range

    spec = SweepSpec(CAMPAIGN_H, parse_range("0.05:1:14"), CAMPAIGN_REALISATIONS)
    return spec.core_seconds() / 3600.0


def _mean(xs) -> float:
    return sum(xs) / len(xs) if xs else float("nan")


def print_table(records: list[dict]) -> None:
    """The table of issue 34: per H, the stepping of both codes and their ratio, the whole
    realisation (packing built in the timed call), its packing share and its steps; then the
    study's core-hours from the measured times beside the dry run's cost model."""
    steps = [r for r in records if "fraglab_beam_steps_per_s" in r]
    real = [r for r in records if r.get("case") == "realisation"]
    print(
        "| H | fraglab beam-steps/s | LAMMPS bond-steps/s | ratio | whole realisation s (0.2 c, 0.5 c) | of which packing s | steps |"
    )
    print("|---|---|---|---|---|---|---|")
    for H in sorted({r["H"] for r in steps} | {r["H"] for r in real}):
        st = [r for r in steps if r["H"] == H]
        fl = _mean([r["fraglab_beam_steps_per_s"] for r in st])
        lm = _mean([r["lammps_bond_steps_per_s"] for r in st if "lammps_bond_steps_per_s" in r])
        rr = [r for r in real if r["H"] == H]
        whole = ", ".join(f"{r['wall_s']:.1f}" for r in rr)
        pack = ", ".join(f"{r['timings']['packing_and_beams']:.1f}" for r in rr)
        nsteps = ", ".join(str(r["steps"]) for r in rr)
        cell = lambda x, f: "" if x != x else format(x, f)  # noqa: E731 - NaN: not measured
        print(f"| {H} | {cell(fl, '.3g')} | {cell(lm, '.3g')} | {cell(fl / lm, '.2f')} | {whole} | {pack} | {nsteps} |")
    camp = [r for r in records if r.get("case") == "campaign"]
    if camp:
        print()
        print(
            f"issue 34's study (7 H x 14 v0 x 2000): {camp[0]['study_core_hours']:.0f} core-hours from the measured "
            f"times, {dry_run_core_hours():.0f} by the dry run's cost model"
        )


def main():
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument(
        "--thicknesses", type=int, nargs="+", default=[3, 15], choices=[3, 15], help="plates stepped in both codes"
    )
    ap.add_argument(
        "--realisation-thicknesses",
        type=int,
        nargs="+",
        default=[3, 7, 11, 15],
        choices=[3, 7, 11, 15],
        help="plates of the whole-realisation timings and the campaign estimate",
    )
    ap.add_argument(
        "--sound-speed",
        type=float,
        default=1.91,
        help="c [sqrt(E_b/rho_p)] of the realisation cases (default: the measured c of the default material)",
    )
    ap.add_argument("--skip-peers", action="store_true")
    ap.add_argument("--skip-realisations", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    os.environ.setdefault("FRAGLAB_CACHE", tempfile.mkdtemp(prefix="fraglab-bench-"))
    records = []
    for rnd in range(1, args.rounds + 1):
        for H in args.thicknesses:
            peer = None if args.skip_peers else run_lammps_case(H, args.steps)
            fl = [r for r in run_fraglab_case(f"step-H{H}", args.steps) if r["threads"] == 1][0]
            rec = {
                "round": rnd,
                "H": H,
                "fraglab_beam_steps_per_s": fl["beam_steps_per_s"],
                "fraglab_particles": fl["particles"],
                "fraglab_beams": fl["beams"],
                "fraglab_broken": fl["broken"],
            }
            if peer is not None:
                rec.update(
                    lammps_bond_steps_per_s=peer["bond_steps_per_s"],
                    lammps_particles=peer["particles"],
                    lammps_bonds=peer["bonds"],
                    lammps_broken=peer["bonds"] - peer["bonds_intact_end"],
                    ratio=fl["beam_steps_per_s"] / peer["bond_steps_per_s"],
                )
            records.append(rec)
            log.info(
                "round %d H=%2d  fraglab %.3g beam-steps/s (%d beams, %d broken)%s",
                rnd,
                H,
                rec["fraglab_beam_steps_per_s"],
                rec["fraglab_beams"],
                rec["fraglab_broken"],
                ""
                if peer is None
                else f"  LAMMPS {rec['lammps_bond_steps_per_s']:.3g} bond-steps/s ({rec['lammps_bonds']} bonds, "
                f"{rec['lammps_broken']} broken)  ratio {rec['ratio']:.2f}",
            )
    if not args.skip_realisations:
        seconds: dict[int, list[float]] = {}
        for H in args.realisation_thicknesses:
            for v0 in (0.2, 0.5):
                r = run_fraglab_case(
                    f"realisation-H{H}",
                    args.steps,
                    ["--v0", str(v0), "--uncached-packing", "--sound-speed", str(args.sound_speed)],
                )[0]
                seconds.setdefault(H, []).append(r["wall_s"])
                records.append({"case": "realisation", **r})
                log.info(
                    "realisation H=%2d v0=%.1f c: %.1f s (%.1f s CPU; %d steps, %s; packing %.1f s, dynamics %.1f s)",
                    H,
                    v0,
                    r["wall_s"],
                    r["cpu_s"],
                    r["steps"],
                    r["stop_reason"],
                    r["timings"]["packing_and_beams"],
                    r["timings"]["dynamics"],
                )
        mean = {H: sum(v) / len(v) for H, v in seconds.items()}
        ch = campaign_core_hours(mean)
        study = campaign_core_hours(mean, STUDY_VELOCITIES)
        records.append(
            {"case": "campaign", "core_hours": ch, "study_core_hours": study, "seconds_per_realisation": mean}
        )
        log.info("campaign estimate (2000 x 10 v0 x H = 3..15): %.0f core-hours", ch)
    if args.json:
        for r in records:
            print(json.dumps(r))
    else:
        print_table(records)


if __name__ == "__main__":
    main()
