"""Fuzz suite (issue 9): schemathesis against the live OpenAPI schema of a real
``fraglab serve`` on loopback, with the write token; 0 answers 5xx.

Every operation gets positive cases and, where it has a query or a body, negative ones;
the operations on one sweep are also called on sweeps that hold results (so the HDF5
export, the summary and cancel run on real data).  Bounded: ``FRAGLAB_FUZZ_EXAMPLES``
cases per operation and mode (default 250, about 2 000 requests), at most
``FRAGLAB_FUZZ_BUDGET_S`` seconds (default 300; it takes about 20).  The seed is ``FRAGLAB_FUZZ_SEED`` (default
random, printed on failure).  The longer profile is ``scripts/fuzz_service.py``.
"""

from __future__ import annotations

import logging
import os
import random

import httpx
import pytest

pytest.importorskip("schemathesis")

from tests.service_helpers import LiveServer, claim_loop, fuzz_api, run_jobs  # noqa: E402

log = logging.getLogger(__name__)

API = "/api/v1"
EXAMPLES = int(os.environ.get("FRAGLAB_FUZZ_EXAMPLES", "250"))
BUDGET_S = float(os.environ.get("FRAGLAB_FUZZ_BUDGET_S", "300"))  # a safety net: ~20 s here
BODY = {
    "thicknesses": [3.0],
    "velocities": [0.2, 0.3],
    "realisations": 2,
    "sample": {"L": 6.0},
    "impact": {"sound_speed": 1.5},
}


@pytest.mark.timeout(600)
def test_fuzzing_the_live_schema_gives_no_5xx(tmp_path):
    seed = int(os.environ.get("FRAGLAB_FUZZ_SEED", str(random.SystemRandom().randrange(10**6))))
    data = tmp_path / "data"
    with LiveServer(
        data,
        args=["--max-tasks", "200", "--max-realisations", "50"],
        env={"FRAGLAB_EXPORT_WAIT_S": "0"},
        log_path=tmp_path / "serve.log",
    ) as svc:
        ids = []
        for s in (1, 2):
            r = httpx.post(svc.url + API + "/sweeps", json={**BODY, "seed": s}, headers=svc.auth, timeout=30)
            assert r.status_code == 201, r.text
            ids.append(r.json()["id"])
        assert len(claim_loop(str(data), "fuzz-setup", 0.0)) == 8  # results, synthetic (no workers)
        for sid in ids:  # their summaries asked for and made by a worker here: then served at once
            assert httpx.get(f"{svc.url}{API}/sweeps/{sid}/summary", headers=svc.auth, timeout=30).status_code == 503
        assert run_jobs(data) == 2
        out = fuzz_api(svc.url, svc.token, examples=EXAMPLES, time_budget_s=BUDGET_S, seed=seed, sweep_ids=ids)
        log.info(
            "fuzz (seed %d): %d requests over %d operations, statuses %s, %d unsendable, seconds %s",
            seed,
            out["requests"],
            out["operations"],
            dict(out["by_status"]),
            out["unsendable"],
            out.get("seconds"),
        )
        assert not out["server_errors"], f"seed {seed}: 5xx answers: {out['server_errors'][:5]}"
        assert not out["transport_errors"], f"seed {seed}: no answer: {out['transport_errors'][:5]}"
        assert out["operations"] == 10, out
        # every case was sent, unless the time budget cut the run short (then it ran for minutes)
        assert out["requests"] >= (100 if out["stopped_early"] else min(1000, 4 * EXAMPLES)), out
        # the server is still whole: it answers, and the sweeps with results are intact
        h = httpx.get(svc.url + API + "/health", timeout=10)  # degraded (503) only for the queued work:
        assert h.json()["problems"] == [p for p in h.json()["problems"] if p.startswith("no live worker")], h.text
        for sid in ids:
            v = httpx.get(f"{svc.url}{API}/sweeps/{sid}", timeout=10).json()
            assert v["counts"]["succeeded"] == 4, v
        assert svc.proc.poll() is None
