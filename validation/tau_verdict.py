"""Coverage of the tau verdict (issue 20, docs/analysis.md "Verdict"): every synthetic case
of ``VERDICT_CASES`` over many seeds; per case the fraction of right verdicts, of runs
with a quoted tau, and of quoted taus whose 2-error interval holds the truth.

    .venv/bin/python validation/tau_verdict.py --seeds 40
"""
import argparse
import logging

import numpy as np

from fraglab.engine.analysis.options import AnalysisOptions
from fraglab.engine.analysis.synthetic import VERDICT_CASES
from fraglab.engine.analysis.taureport import tau_report

log = logging.getLogger("tau_verdict")


def coverage(name: str, seeds: int) -> dict:
    """Right verdicts, quoted taus and 2-error coverage of one case over ``seeds`` seeds
    (the seeds of tests/test_analysis_verdict.py, continued)."""
    desc, kind, tau, build = VERDICT_CASES[name]
    right = quoted = covered = 0
    for k in range(seeds):
        v = tau_report(build(np.random.default_rng([k, len(name)])), options=AnalysisOptions(n_boot=100, n_gof=0, compare=False))["verdict"]
        right += v["kind"] == kind
        if v["tau"] is not None:
            quoted += 1
            covered += tau is not None and abs(v["tau"] - tau) < 2 * v["err"]
    return {"case": name, "description": desc, "expected": kind, "right": right, "quoted": quoted,
            "covered": covered, "seeds": seeds}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=40)
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    log.info("| case | expected verdict | right | tau quoted | 2-error coverage of the quoted tau |")
    log.info("|---|---|---|---|---|")
    for name in VERDICT_CASES:
        r = coverage(name, args.seeds)
        cov = f"{r['covered']}/{r['quoted']}" if VERDICT_CASES[name][2] is not None else "-"
        log.info(f"| {name}: {r['description']} | {r['expected']} | {r['right']}/{r['seeds']} | "
                 f"{r['quoted']}/{r['seeds']} | {cov} |")


if __name__ == "__main__":
    main()
