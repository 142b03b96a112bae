"""Issue 34 lever 1: is a larger time step the same model?  Reads the variants of a screen run
on the same seeds (validation/screen/timestep.toml), compares each with the reference variant
point by point (fraglab.engine.analysis.paired: paired differences, Wilcoxon signed-rank, a
paired permutation KS test on p(m), Bonferroni; equivalence within 5 %) and prints the cost
per realisation beside it; with ``--energy`` also the energy error of tests/test_integrator.py
at each variant's dt (the bound is 1e-3).

    .venv/bin/python bench/dt_equivalence.py validation/screen/timestep --ref dt-0.02 --energy
    .venv/bin/python bench/dt_equivalence.py validation/screen/timestep --json
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np
from fraglab.engine.analysis.paired import paired_comparison
from fraglab.engine.io.results_io import read_sweep_h5

log = logging.getLogger("bench.dt_equivalence")


def variant_dt(attrs: dict) -> float:
    """The dt of a screen variant's file (its control override, else the default)."""
    from fraglab.engine.spec import ControlSpec

    over = attrs.get("screen_overrides") or {}
    if isinstance(over, str):
        over = json.loads(over)
    return float((over.get("control") or {}).get("dt", ControlSpec().dt))


def energy_error(dt: float) -> float:
    """Largest |dE/E| of tests/test_integrator.py's undamped block over 200 t0 at ``dt``."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests.test_integrator import energy_error as block_energy_error

    err, _ = block_energy_error(dt)
    return float(np.abs(err).max())


def compare(folder: Path, ref: str) -> list[dict]:
    """One row per (variant, point): the paired comparison with the reference and the costs."""
    files = {p.stem: p for p in sorted(folder.glob("*.h5"))}
    if ref not in files:
        raise SystemExit(f"no {ref}.h5 in {folder} (there are: {', '.join(files) or 'none'})")
    ref_points, ref_attrs = read_sweep_h5(files[ref])
    by_point = {(p.H, p.v0): p for p in ref_points}
    rows = []
    for name, path in files.items():
        points, attrs = read_sweep_h5(path)
        for p in points:
            r = by_point.get((p.H, p.v0))
            if r is None or p.n_realisations < 2:
                continue
            cmp = paired_comparison(r, p)
            cpu = float(np.mean(p.realisations["cpu_time"]))
            cpu_ref = float(np.mean(r.realisations["cpu_time"]))
            rows.append(
                {
                    "variant": name,
                    "dt": variant_dt(attrs),
                    "H": p.H,
                    "v0": p.v0,
                    "steps": float(np.mean(p.realisations["steps"])),
                    "cpu_s": cpu,
                    "speedup": cpu_ref / cpu if cpu > 0 else float("nan"),
                    "not_relaxed": int(np.sum(~p.realisations["relaxed"].astype(bool))),
                    "comparison": cmp,
                }
            )
    return rows


def _verdict(v: bool | None, why: list[str]) -> str:
    return "inconclusive" if v is None else "yes" if v else "no" + (": " + ", ".join(why) if why else "")


def _cell(o: dict) -> str:
    return f"{o['mean_ref']:.3g} → {o['mean_test']:.3g} (p {o['p']:.2g})"


def print_table(rows: list[dict], energies: dict[float, float]) -> None:
    head = (
        "| variant | dt | H | v0/c | pairs | <M2/M1> [m_p] | m_max/M_tot | fragments | broken | KS p(m) | same | "
        "equivalent (5 %) | steps | cpu s | speed-up |"
    )
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for row in rows:
        c = row["comparison"]
        obs = c["observables"]
        print(
            f"| {row['variant']} | {row['dt']:g} | {row['H']:g} | {row['v0']:g} | {c['n_pairs']} | {_cell(obs['ratio_mp'])} | "
            f"{_cell(obs['largest_fraction'])} | {_cell(obs['n_fragments'])} | {_cell(obs['broken_fraction'])} | {c['ks_p']:.2g} | "
            f"{_verdict(c['same'], c['rejected'])} | {_verdict(c['equivalent'], [])} | {row['steps']:.0f} | {row['cpu_s']:.1f} | "
            f"{row['speedup']:.2f} |"
        )
    if energies:
        print()
        print("| dt [t0] | energy error (tests/test_integrator.py, bound 1e-3) |")
        print("|---|---|")
        for dt, e in sorted(energies.items()):
            print(f"| {dt:g} | {e:.2e} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folder", type=Path, help="the screen's output directory (one sweep file per variant)")
    ap.add_argument("--ref", default="dt-0.02", help="the reference variant (default dt-0.02)")
    ap.add_argument("--energy", action="store_true", help="also the integrator's energy error at each dt")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    rows = compare(args.folder, args.ref)
    energies = {dt: energy_error(dt) for dt in sorted({r["dt"] for r in rows})} if args.energy else {}
    if args.json:
        print(json.dumps({"rows": rows, "energy_error": {str(k): v for k, v in energies.items()}}, indent=1))
    else:
        print_table(rows, energies)


if __name__ == "__main__":
    main()
