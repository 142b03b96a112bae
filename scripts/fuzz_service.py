"""The long fuzz profile of the service (issue 9): schemathesis against the live OpenAPI
schema of a real ``fraglab serve`` on loopback, with the write token, for 10^4+ requests.

    .venv/bin/python scripts/fuzz_service.py [--examples 1500] [--budget 1800] [--seed N]

Same cases as ``tests/test_fuzz.py`` (``tests.service_helpers.fuzz_api``), six times as
many per operation (about 12 000 requests, some 2 minutes here).  Exit status 1 if any
request got a 5xx or no answer.  All traffic stays on 127.0.0.1; the data directory is a
temporary one unless ``--data`` is given.
"""

from __future__ import annotations

import argparse
import json
import logging
import random
import sys
import tempfile
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout: the test helpers
from tests.service_helpers import LiveServer, claim_loop, fuzz_api  # noqa: E402

log = logging.getLogger("fuzz_service")
BODY = {
    "thicknesses": [3.0],
    "velocities": [0.2, 0.3],
    "realisations": 2,
    "sample": {"L": 6.0},
    "impact": {"sound_speed": 1.5},
}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--examples", type=int, default=1500, help="cases per operation and mode (default 1500)")
    p.add_argument("--budget", type=float, default=1800.0, help="seconds at most (default 1800)")
    p.add_argument("--seed", type=int, default=None, help="hypothesis seed (default random)")
    p.add_argument("--data", type=Path, default=None, help="data directory (default a temporary one)")
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)
    seed = a.seed if a.seed is not None else random.SystemRandom().randrange(10**6)
    root = Path(tempfile.mkdtemp(prefix="fraglab-fuzz-"))
    data = a.data or root / "data"
    with LiveServer(data, args=["--max-tasks", "200", "--max-realisations", "50"], log_path=root / "serve.log") as svc:
        ids = [
            httpx.post(svc.url + "/api/v1/sweeps", json={**BODY, "seed": s}, headers=svc.auth, timeout=30).json()["id"]
            for s in (1, 2)
        ]
        claim_loop(str(data), "fuzz-setup", 0.0)
        t0 = time.monotonic()
        out = fuzz_api(svc.url, svc.token, examples=a.examples, time_budget_s=a.budget, seed=seed, sweep_ids=ids)
        alive = svc.proc.poll() is None and httpx.get(svc.url + "/api/v1/health", timeout=10).status_code == 200
    out["by_status"] = dict(out["by_status"])
    log.info(
        "seed %d: %d requests in %.0f s, %s",
        seed,
        out["requests"],
        time.monotonic() - t0,
        json.dumps({k: v for k, v in out.items() if k != "requests"}, default=str),
    )
    bad = out["server_errors"] or out["transport_errors"] or not alive
    if bad:
        log.error(
            "FAILED: %d 5xx, %d without an answer, server alive: %s (log %s)",
            len(out["server_errors"]),
            len(out["transport_errors"]),
            alive,
            root / "serve.log",
        )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
