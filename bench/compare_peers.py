"""fraglab against LAMMPS on the plate benchmark, interleaved in one run, and a campaign estimate.

One command runs, round by round, LAMMPS's ``plate3dl:hertz`` and ``plate15:hertz`` cases
(``../shared/peers/run_lammps.sh``: bpm/rotational bonds on Delaunay edges plus granular
Hertz, one thread, 2000 steps) and fraglab's ``step-H3`` / ``step-H15`` cases of
``bench/engine_throughput.py`` (same steps, one thread), and prints bond-steps/s,
fraglab's beam-steps/s and their ratio per round.  Then it times whole realisations on
one thread (packing built inside the timed call, as in a sweep) at H = 3 and H = 15 for
v0 = 0.2 c and 0.5 c, and estimates the core-hours of the paper's campaign, 2000
realisations x 10 velocities x H = 3, 5, ..., 15, interpolating the time per realisation
linearly in H between the measured thicknesses.

Usage:
    python bench/compare_peers.py [--rounds 2] [--peers DIR] [--skip-peers] [--skip-realisations] [--json]
The LAMMPS script installs its wheel into $PEERS_OUT (default /tmp/fraglab-peers) on first use.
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

PEER_CASES = {3: "plate3dl:hertz", 15: "plate15:hertz"}
CAMPAIGN_H = (3, 5, 7, 9, 11, 13, 15)
CAMPAIGN_REALISATIONS = 2000
CAMPAIGN_VELOCITIES = 10


def run_fraglab_case(case: str, steps: int, extra=()) -> list[dict]:
    """One case of bench/engine_throughput.py in its own process (its JSON records).  All cases
    share one cache directory (main sets FRAGLAB_CACHE): kernels compile once, packings of
    the step cases are built once."""
    env = dict(os.environ)
    cmd = [sys.executable, os.path.join(HERE, "engine_throughput.py"), "--json", "--cases", case,
           "--steps", str(steps), *extra]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")]


def run_lammps_case(peers: str, case: str, steps: int) -> dict:
    cmd = ["bash", os.path.join(peers, "run_lammps.sh"), "--repeats", "1", "--steps", str(steps), "--cases", case]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=peers).stdout
    recs = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    return recs[-1]


def campaign_core_hours(seconds_at: dict[int, float]) -> float:
    """Core-hours of 2000 x 10 x H = 3..15 from measured seconds per realisation at some H
    (linear interpolation in H, constant extrapolation outside the measured range)."""
    import numpy as np
    hs = sorted(seconds_at)
    t = np.interp(CAMPAIGN_H, hs, [seconds_at[h] for h in hs])
    return float(t.sum() * CAMPAIGN_REALISATIONS * CAMPAIGN_VELOCITIES / 3600.0)


def main():
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--peers", default=os.environ.get("FRAGLAB_PEERS",
                                                      os.path.join(HERE, "..", "..", "shared", "peers")))
    ap.add_argument("--thicknesses", type=int, nargs="+", default=[3, 15], choices=[3, 15])
    ap.add_argument("--sound-speed", type=float, default=1.91,
                    help="c [sqrt(E_b/rho_p)] of the realisation cases (default: the measured c of the default material)")
    ap.add_argument("--skip-peers", action="store_true")
    ap.add_argument("--skip-realisations", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    os.environ.setdefault("FRAGLAB_CACHE", tempfile.mkdtemp(prefix="fraglab-bench-"))
    records = []
    if not args.skip_peers and not os.path.exists(os.path.join(args.peers, "run_lammps.sh")):
        ap.error(f"--peers {args.peers}: run_lammps.sh not found (give the peers folder or --skip-peers)")
    for rnd in range(1, args.rounds + 1):
        for H in args.thicknesses:
            peer = None if args.skip_peers else run_lammps_case(args.peers, PEER_CASES[H], args.steps)
            fl = [r for r in run_fraglab_case(f"step-H{H}", args.steps) if r["threads"] == 1][0]
            rec = {"round": rnd, "H": H, "fraglab_beam_steps_per_s": fl["beam_steps_per_s"],
                   "fraglab_particles": fl["particles"], "fraglab_beams": fl["beams"]}
            if peer is not None:
                rec.update(lammps_bond_steps_per_s=peer["bond_steps_per_s"], lammps_particles=peer["particles"],
                           lammps_bonds=peer["bonds"],
                           ratio=fl["beam_steps_per_s"] / peer["bond_steps_per_s"])
            records.append(rec)
            log.info("round %d H=%2d  fraglab %.3g beam-steps/s (%d beams)%s", rnd, H, rec["fraglab_beam_steps_per_s"],
                     rec["fraglab_beams"], "" if peer is None else
                     f"  LAMMPS {rec['lammps_bond_steps_per_s']:.3g} bond-steps/s ({rec['lammps_bonds']} bonds)"
                     f"  ratio {rec['ratio']:.2f}")
    if not args.skip_realisations:
        seconds: dict[int, list[float]] = {}
        for H in args.thicknesses:
            for v0 in (0.2, 0.5):
                r = run_fraglab_case(f"realisation-H{H}", args.steps, ["--v0", str(v0), "--uncached-packing",
                                                                        "--sound-speed", str(args.sound_speed)])[0]
                seconds.setdefault(H, []).append(r["wall_s"])
                records.append({"case": "realisation", **r})
                log.info("realisation H=%2d v0=%.1f c: %.1f s (%d steps, %s; packing %.1f s, dynamics %.1f s)", H, v0,
                         r["wall_s"], r["steps"], r["stop_reason"], r["timings"]["packing_and_beams"],
                         r["timings"]["dynamics"])
        mean = {H: sum(v) / len(v) for H, v in seconds.items()}
        ch = campaign_core_hours(mean)
        records.append({"case": "campaign", "core_hours": ch, "seconds_per_realisation": mean})
        log.info("campaign estimate (2000 x 10 v0 x H = 3..15): %.0f core-hours", ch)
    if args.json:
        for r in records:
            print(json.dumps(r))


if __name__ == "__main__":
    main()
