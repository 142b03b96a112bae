"""Helpers for the service's tests and benchmarks (never used by the production path)."""
from __future__ import annotations

import numpy as np

from fraglab.engine.spec import HISTORY_COLUMNS, RealisationResult
from fraglab.engine.version import MODEL_VERSION


def synthetic_result(spec_hash: str, seed: int = 0, n_fragments: int = 3) -> RealisationResult:
    """A small, valid RealisationResult with deterministic contents (for queue/store tests)."""
    rng = np.random.default_rng(seed)
    masses = np.sort(rng.uniform(0.5, 10.0, n_fragments))[::-1].copy()
    return RealisationResult(
        spec_hash=spec_hash, model_version=MODEL_VERSION, seed=seed, n_particles=10 * n_fragments,
        n_beams=40 * n_fragments, n_broken=5, n_impacted=2, total_mass=float(masses.sum()),
        mean_particle_mass=0.5, packing_fraction=0.6, sound_speed=1.5, steps=100, relaxed=True,
        stop_reason="relaxed", wall_time=0.01, fragment_mass=masses,
        fragment_size=np.arange(n_fragments, 0, -1, dtype=np.int64),
        fragment_class=np.zeros(n_fragments, dtype=np.int8),
        fragment_bbox=np.zeros((n_fragments, 6)), energy_history=np.zeros((2, len(HISTORY_COLUMNS))),
        break_step=np.arange(5, dtype=np.int64), break_beam=np.arange(5, dtype=np.int64),
        break_mode=np.zeros(5, dtype=np.int8))


def claim_loop(data_dir: str, worker_id: str, start_at: float, lease_s: float = 30.0,
               complete: bool = True, max_claims: int | None = None) -> list[int]:
    """Claim (and complete with a synthetic result) until the queue is empty; returns the
    claimed task ids.  Runs in a separate process in the concurrency test and the benchmark;
    ``start_at`` (a time.time() value) lines the processes up."""
    import time

    from .queue import Queue
    q = Queue(data_dir)
    q.register_worker(worker_id)
    while time.time() < start_at:
        time.sleep(0.001)
    got: list[int] = []
    while max_claims is None or len(got) < max_claims:
        t = q.claim(worker_id, lease_s)
        if t is None:
            break
        got.append(t.id)
        if complete:
            q.complete(t, synthetic_result(t.spec_hash, seed=t.id % 1000, n_fragments=2))
    q.close()
    return got


def tiny_sweep(n_v0: int = 2, realisations: int = 2, seed: int = 1, thicknesses=(3.0,), **kw):
    """A SweepSpec of tiny plates with a fixed sound speed (no sound-speed measurement)."""
    from fraglab.engine.sweepgrid import SweepSpec
    velocities = [round(0.1 + 0.05 * i, 6) for i in range(n_v0)]
    return SweepSpec(thicknesses=list(thicknesses), velocities=velocities, realisations=realisations, seed=seed,
                     sample={"L": 6.0}, impact={"sound_speed": 1.5}, **kw).validate()
