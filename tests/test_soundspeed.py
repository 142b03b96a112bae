"""Sound speed (docs/model.md 8): arrival detection, a bonded chain against its analytical wave
speed, and the plane-pulse measurement on packed samples."""

import json
import math

import numpy as np
import pytest
from fraglab.engine.run import golden
from fraglab.engine.run.soundspeed import arrival_times, measure_pulse_speed, peak_times
from fraglab.engine.spec import MaterialSpec


def test_arrival_times_of_synthetic_fronts():
    """Fronts s_k(t) = ramp(t - x_k/c) give arrivals x_k/c + 0.1 * rise (10 % threshold)."""
    t = np.linspace(0, 50, 5001)
    c, rise = 1.7, 2.0
    xk = np.array([3.0, 6.0, 9.0, 12.0])
    sig = np.clip((t[:, None] - xk / c) / rise, 0, 1)
    tk = arrival_times(t, sig)
    assert np.allclose(tk, xk / c + 0.1 * rise, atol=1e-3)
    assert np.polyfit(tk, xk, 1)[0] == pytest.approx(c, rel=1e-4)


def test_peak_times_of_synthetic_pulses():
    """Gaussian pulses exp(-(t - x_k/c)^2 / (2 w^2)), sampled coarsely (dt = w/4), peak at
    x_k/c: the parabolic refinement recovers it to better than dt/10.  A later, larger lobe
    does not count while the first one reaches half the maximum (docs/model.md 8.3)."""
    dt, w, c = 0.5, 2.0, 1.3
    t = np.arange(0, 60, dt)
    xk = np.array([3.1, 6.2, 9.7, 12.4])
    sig = np.exp(-((t[:, None] - xk / c) ** 2) / (2 * w * w))
    assert np.allclose(peak_times(t, sig), xk / c, atol=dt / 10)
    assert np.polyfit(peak_times(t, sig), xk, 1)[0] == pytest.approx(c, rel=1e-3)
    later = sig + 1.5 * np.exp(-((t[:, None] - xk / c - 20.0) ** 2) / (2 * w * w))
    assert np.allclose(peak_times(t, later), xk / c, atol=dt / 10)
    small_first = 0.4 * sig + np.exp(-((t[:, None] - xk / c - 20.0) ** 2) / (2 * w * w))
    assert np.allclose(peak_times(t, small_first), xk / c + 20.0, atol=dt / 10)


def test_chain_pulse_speed_matches_lattice_wave_speed():
    """A straight chain of equal spheres (spacing l_0, mass m) bonded by axial beams carries
    longitudinal waves at c_0 = l_0 sqrt(k_ax/m), k_ax = E_b A/l_0 (long-wavelength limit of the
    monatomic chain, omega = 2 sqrt(k/m) sin(q l_0/2)); the measured front speed is within 5 %.
    Every group velocity of the chain, c_0 cos(q l_0/2), is below c_0, so the peak of the
    spreading pulse travels a little slower than c_0 (within 5 %)."""
    n = 100
    pos = np.zeros((n, 3))
    pos[:, 0] = np.arange(n, dtype=float)
    edges = np.stack([np.arange(n - 1), np.arange(1, n)], 1)
    r = measure_pulse_speed(pos, np.full(n, 0.5), MaterialSpec(), edges=edges, spacing=5.0)
    c0 = math.sqrt((math.pi * 0.25) / (math.pi / 6))
    assert r.c == pytest.approx(c0, rel=0.05)
    assert 0.95 * c0 < r.c_peak < c0


@pytest.fixture(scope="module")
def bars():
    return golden.bar_packings()


@pytest.fixture(scope="module")
def bar_pulses():
    return golden.bar_pulses()


def test_pulse_speed_of_packed_bars(bar_pulses):
    """The plane pulse travels at one speed in two independent packed samples (within 5 %),
    and that speed is of the order of the affine estimate c_P = sqrt(sum E A l_0 /(5 M))
    (docs/model.md 8.2: bending and non-affinity move it by some tens of percent)."""
    res = bar_pulses
    c1, c2 = res[0].c, res[1].c
    assert c1 == pytest.approx(c2, rel=0.05)
    for r in res:
        assert 0.6 < r.c / r.c_analytical < 1.6
        # arrival times increase along the bar: a travelling front, its peak behind it
        assert np.all(np.diff(r.t_front) > 0) and np.all(np.diff(r.t_peak) > 0)
        assert np.all(r.t_peak > r.t_front)


def test_pulse_speeds_unchanged_without_a_model_version_bump(bar_pulses):
    """The measured c scales v0 in every spec that leaves it to the material, and the spec hash
    cannot see it: the bars' front arrival times must match engine/run/golden.json bit for bit
    while MODEL_VERSION stays (a change of the packing or of the pulse run moves them)."""
    with open(golden.PATH) as f:
        recorded = json.load(f)["pulse_speeds"]
    assert golden.pulse_digest(bar_pulses) == recorded, (
        "the measured sound speed changed: a change that can change a result must bump MODEL_VERSION "
        "in engine/version.py (then run `python -m tests.golden`)"
    )


def test_measured_sound_speed_is_cached(bars, cache_dir, monkeypatch):
    """measure_sound_speed stores its result per material and protocol; the second call reads it
    back unchanged without measuring again (a spy on the measurement: a recomputation would
    pass an equality check as well as a cache hit).  Seed -9999 reuses the bars fixture's
    packing of seed 1."""
    import os

    from fraglab.engine.run import soundspeed
    from fraglab.engine.run.soundspeed import measure_sound_speed

    mat, _ = bars
    measured = []
    real = soundspeed._measure
    monkeypatch.setattr(soundspeed, "_measure", lambda *a, **k: measured.append(a) or real(*a, **k))
    stages = []
    first = measure_sound_speed(
        mat, L=14, H=6, samples=1, seed=-9999, progress=lambda done, total, stage: stages.append((done, total))
    )
    assert stages == [(1, 2), (2, 2)]  # packing built, pulse measured
    files = os.listdir(os.path.join(cache_dir, "soundspeed"))
    assert any(f.endswith(".json") for f in files)
    n_first = len(measured)
    assert n_first <= 1
    again = measure_sound_speed(
        mat, L=14, H=6, samples=1, seed=-9999, progress=lambda done, total, stage: stages.append((done, total))
    )
    assert again == first and len(stages) == 2  # a cached value reports no stages
    assert len(measured) == n_first, "the second call measured again instead of reading the cache"
    assert 0.6 < first["c"] / first["c_analytical"] < 1.6


def test_slope_is_exact_least_squares_and_order_free():
    """The front-speed slope (engine.soundspeed._slope) is the least-squares slope
    sum (t - <t>)(x - <x>) / sum (t - <t>)^2 with correctly rounded sums: it agrees with
    np.polyfit to rounding, and its bits do not depend on the order of the points (what makes
    c, and so every v0 = (v0/c) c, the same on every CPU and LAPACK; model 6)."""
    from fraglab.engine.run.soundspeed import _slope

    rng = np.random.default_rng(4)
    t = np.sort(rng.uniform(0, 30, 40))
    x = 1.9 * t + 0.3 + rng.normal(0, 0.05, t.size)
    s = _slope(t, x)
    assert s == pytest.approx(np.polyfit(t, x, 1)[0], rel=1e-12)
    for _ in range(5):
        k = rng.permutation(t.size)
        assert _slope(t[k], x[k]) == s  # bit for bit
    t_nan = t.copy()
    t_nan[3] = np.nan
    assert np.isfinite(_slope(t_nan, x)) and np.isnan(_slope(t[:1], x[:1]))
