"""Sound speed c of the model material (docs/model.md 8), measured and cached per material.

Protocol (docs/model.md 8.1, a plane wave):
1. A sample (default L = 30, H = 15) with breaking disabled and all damping off.
2. The slab x < 1 <d> gets a uniform kick v_p = 1e-4 sqrt(E_b/rho_p) along +x.
3. For slabs of width 1 <d> centred at x_k = 3, 6, 9, ... <= 0.6 L, the arrival time
   t_k is the first time the slab-averaged v_x exceeds 10 % of its peak in the
   recording window, 1.2 L/c_an (every slab's front and first peak arrive in it; the
   wave reflected at the far face reaches the farthest slabs shortly before it ends).
4. c is the least-squares slope of x_k against t_k; the mean over ``samples``
   packings is used (default 3).
The same recording gives the speed of the peak, ``c_peak`` (docs/model.md 8.3): the slope of
x_k against the time of each slab's first peak. It is reported beside c, never used to scale v0.
The analytical estimate (affine, axial stiffness only) is
  c_P = sqrt(C11 / rho_macro) = sqrt(sum_b E_b A_b l_0 / (5 M)),
since C11 = (1/(5V)) sum_b E_b A_b l_0 and rho_macro = M/V.

Values are cached as JSON in ``cache_dir()/soundspeed`` by a hash of the elastic
material constants, the packing parameters, the protocol and the engine's source digest.
A spec that leaves c to the measured value is therefore tied to the c of its own code:
the spec hash holds MODEL_VERSION and the material, and the cache never serves a c
measured by other code (the c used is stored in every result, ``sound_speed``).
"""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import json
import math
import os
from typing import NamedTuple

import numpy as np

from ..model.beams import make_beams
from ..model.dynamics import Simulation
from ..model.state import Particles
from ..spec import MaterialSpec, SampleSpec
from ..version import source_digest
from .packing import cache_dir, make_packing

PROTOCOL = "plane-kick-1"
_ELASTIC = ("E_b", "nu_b", "rho_p", "E_p", "nu_p", "rb_rule", "rb_scale")


def analytical_estimate(beams, mass, E_b=1.0) -> float:
    """c_P = sqrt(sum_b E_b A_b l_0 / (5 M)) (docs/model.md 8.2, affine estimate)."""
    area = math.pi * beams.r_b**2
    return math.sqrt(E_b * float((area * beams.l0).sum()) / (5.0 * float(mass.sum())))


def arrival_times(times, signals, fraction=0.1):
    """First time each signal (columns) exceeds ``fraction`` of its maximum; NaN if never."""
    signals = np.asarray(signals)
    out = np.full(signals.shape[1], np.nan)
    for k in range(signals.shape[1]):
        s = signals[:, k]
        peak = s.max()
        if peak <= 0:
            continue
        idx = np.flatnonzero(s >= fraction * peak)
        if idx.size:
            i = idx[0]
            if i == 0:
                out[k] = times[0]
            else:  # linear interpolation between the bracketing samples
                t0, t1, s0, s1 = times[i - 1], times[i], s[i - 1], s[i]
                out[k] = t0 + (fraction * peak - s0) * (t1 - t0) / (s1 - s0)
    return out


def peak_times(times, signals, fraction=0.5):
    """Time of each signal's first peak: the first local maximum at or above ``fraction`` of
    the signal's maximum, refined by the parabola through it and its two neighbours; NaN if none
    (or if it is the first or last sample).  A ripple on the rising edge above ``fraction``
    would count as the peak: the slab averages of a plane pulse are smooth."""
    signals = np.asarray(signals)
    out = np.full(signals.shape[1], np.nan)
    for k in range(signals.shape[1]):
        s = signals[:, k]
        if s.size < 3 or s.max() <= 0:
            continue
        inner = s[1:-1]
        idx = np.flatnonzero((inner >= s[:-2]) & (inner > s[2:]) & (inner >= fraction * s.max())) + 1
        if idx.size == 0:
            continue
        i = idx[0]
        y0, y1, y2 = s[i - 1], s[i], s[i + 1]
        shift = 0.5 * (y0 - y2) / (y0 - 2.0 * y1 + y2)  # y1 >= y0, y1 > y2: the curvature is < 0
        out[k] = times[i] + shift * (times[i + 1] - times[i - 1]) / 2.0
    return out


class PulseSpeed(NamedTuple):
    """One plane-pulse measurement: front and peak speeds, the affine estimate, the slab
    positions x_k and their front and peak arrival times."""

    c: float
    c_peak: float
    c_analytical: float
    x: np.ndarray
    t_front: np.ndarray
    t_peak: np.ndarray


def exact_mean(v) -> float:
    """Mean by a correctly rounded sum (math.fsum): the same bits on every CPU and library."""
    v = [float(a) for a in v]
    return math.fsum(v) / len(v)


def _slope(t, x):
    """Least-squares slope of x against t over the finite t; NaN with fewer than two.

    slope = sum (t - <t>)(x - <x>) / sum (t - <t>)^2, every sum correctly rounded
    (math.fsum): c scales v0 in every spec that leaves it to the material, so it must be
    the same bits on every machine, which LAPACK's least squares (np.polyfit) is not."""
    ok = np.isfinite(t)
    if ok.sum() < 2:
        return math.nan
    t, x = [float(a) for a in t[ok]], [float(a) for a in x[ok]]
    tm, xm = exact_mean(t), exact_mean(x)
    return math.fsum((a - tm) * (b - xm) for a, b in zip(t, x)) / math.fsum((a - tm) ** 2 for a in t)


def measure_pulse_speed(
    pos,
    radius,
    material,
    l_cut=1.6,
    dt=0.02,
    amplitude=1e-4,
    spacing=3.0,
    record_every=5,
    edges=None,
    x_max_fraction=0.6,
):
    """Front and peak speeds of a plane longitudinal pulse along x in one sample
    (docs/model.md 8.1 steps 2-5, 8.3).  Beams on the Delaunay edges (or on ``edges``)."""
    part = Particles.at_rest(pos, radius, material.rho_p)
    beams = make_beams(part.pos, part.radius, part.mass, part.inertia, part.quat, material, l_cut, edges=edges)
    c_an = analytical_estimate(beams, part.mass, material.E_b) * math.sqrt(1.0 / material.rho_p)
    L = float(pos[:, 0].max() - pos[:, 0].min())
    x = pos[:, 0] - pos[:, 0].min()
    part.vel[x < 1.0, 0] = amplitude
    xk = np.arange(spacing, x_max_fraction * L + 1e-9, spacing)
    slabs = [np.flatnonzero(np.abs(x - xc) < 0.5) for xc in xk]
    sim = Simulation(
        part,
        beams,
        dataclasses.replace(material, zeta_n=0.0, gamma_t=0.0, friction="viscous"),
        dt=dt,
        zeta_b=0.0,
        breaking=False,
    )
    # window: the reflection from the far face reaches x_max at (2L - x_max)/c
    t_end = 1.2 * L / c_an
    nrec = int(t_end / (dt * record_every)) + 1
    times = np.empty(nrec)
    sig = np.empty((nrec, xk.size))
    for r in range(nrec):
        times[r] = sim.t
        for k, idx in enumerate(slabs):
            sig[r, k] = part.vel[idx, 0].mean()
        sim.run(record_every)
    tk = arrival_times(times, sig)
    tp = peak_times(times, sig)
    return PulseSpeed(_slope(tk, xk), _slope(tp, xk), c_an, xk, tk, tp)


def _key(material: MaterialSpec, sample: SampleSpec, samples: int) -> str:
    d = {k: getattr(material, k) for k in _ELASTIC}
    d.update(
        L=sample.L,
        H=sample.H,
        dd=sample.dd,
        mu_sed=sample.mu_sed,
        l_cut=sample.l_cut,
        samples=samples,
        protocol=PROTOCOL,
        engine=source_digest("run.soundspeed"),
    )
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:32]


#: the default protocol's samples: three packings of L x L x H (docs/model.md 8.1)
PROTOCOL_L, PROTOCOL_H, PROTOCOL_SAMPLES = 30.0, 15.0, 3


def _cache_path(material: MaterialSpec, sample: SampleSpec, samples: int) -> str:
    return os.path.join(cache_dir(), "soundspeed", _key(material, sample, samples) + ".json")


def measure_sound_speed(
    material: MaterialSpec,
    L=PROTOCOL_L,
    H=PROTOCOL_H,
    samples=PROTOCOL_SAMPLES,
    dd=0.05,
    mu_sed=0.1,
    l_cut=1.6,
    seed=0,
    use_cache=True,
    progress=None,
) -> dict:
    """Measured c (mean over ``samples`` packings) with its spread and the analytical estimate.

    Returns a dict (cached on disk): c, c_std, c_peak, c_peak_std (None where a sample had
    no measurable peak), c_analytical, samples, values, peak_values, L, H, protocol.
    ``progress(done, total, stage)``, if given, is called after each packing and each pulse
    (2 ``samples`` stages) of a measurement (not for a cached value)."""
    sample = SampleSpec(L=L, H=H, dd=dd, mu_sed=mu_sed, l_cut=l_cut)
    path = _cache_path(material, sample, samples)
    if not use_cache:
        return _measure(material, sample, samples, seed, path, write=False, progress=progress)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    # one process measures, the others (e.g. sweep workers) wait for its result
    with open(path + ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if os.path.exists(path):
            with open(path) as f:
                return json.load(f)
        return _measure(material, sample, samples, seed, path, write=True, progress=progress)


def _measure(material, sample, samples, seed, path, write, progress=None):
    L, H, l_cut = sample.L, sample.H, sample.l_cut
    report = progress or (lambda done, total, stage: None)
    res = []
    for s in range(samples):
        pk = make_packing(sample, 10_000 + seed + s, material)
        report(2 * s + 1, 2 * samples, f"sample {s + 1}/{samples}: packing built")
        res.append(measure_pulse_speed(pk.pos, pk.radius, material, l_cut=l_cut))
        report(2 * s + 2, 2 * samples, f"sample {s + 1}/{samples}: pulse measured")
    vals, peaks = [r.c for r in res], [r.c_peak for r in res]

    def std(v):
        return float(np.std(v, ddof=1)) if samples > 1 else 0.0

    # the peak speed is reported only; a sample without a measurable peak must not cost c
    peak_ok = all(math.isfinite(p) for p in peaks)
    out = {
        "c": exact_mean(vals),
        "c_std": std(vals),
        "c_peak": float(np.mean(peaks)) if peak_ok else None,
        "c_peak_std": std(peaks) if peak_ok else None,
        "c_analytical": float(np.mean([r.c_analytical for r in res])),
        "samples": samples,
        "values": vals,
        "peak_values": [p if math.isfinite(p) else None for p in peaks],
        "L": L,
        "H": H,
        "protocol": PROTOCOL,
    }
    if write:
        tmp = f"{path}.{os.getpid()}.tmp"
        with open(tmp, "w") as f:
            json.dump(out, f)
        os.replace(tmp, path)
    return out


def sound_speed(material: MaterialSpec, sample: SampleSpec | None = None, progress=None) -> float:
    """The c used to scale v0: measured with the default protocol for ``material`` (cached;
    ``progress`` as in :func:`measure_sound_speed`)."""
    sample = sample or SampleSpec()
    return measure_sound_speed(material, dd=sample.dd, mu_sed=sample.mu_sed, l_cut=sample.l_cut, progress=progress)["c"]


def spec_sound_speed(spec) -> float:
    """The c of a RealisationSpec: its ``impact.sound_speed`` if set, else :func:`sound_speed` of
    its material (the one rule of every caller that scales v0)."""
    c = spec.impact.sound_speed
    return float(c) if c is not None else sound_speed(spec.material, spec.sample)


def sound_speed_cached(material: MaterialSpec, sample: SampleSpec | None = None) -> bool:
    """Whether :func:`sound_speed` of ``material`` would answer from the cache (no measurement)."""
    sample = sample or SampleSpec()
    protocol = SampleSpec(L=PROTOCOL_L, H=PROTOCOL_H, dd=sample.dd, mu_sed=sample.mu_sed, l_cut=sample.l_cut)
    return os.path.exists(_cache_path(material, protocol, PROTOCOL_SAMPLES))
