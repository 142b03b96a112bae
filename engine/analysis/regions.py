"""Where the fragments come from: each fragment's place in the plate and p(m) by region
(docs/analysis.md, "Regions of the plate").

A fragment's place is its centre of mass in the reassembled (t = 0) sample, measured from
the impact site (docs/model.md 7, step 3: the t = 0 centre of the selected sphere s):

* ``r_plane``: the distance in the plane of the plate (x, y; the thickness is along z),
* ``r_3d``: the distance in 3D,
* ``depth``: the distance from the plane of the impact face (x - X0 for the face x0, X1 - x
  for x1, likewise in y), X0 ... Y1 the sample box of the particle centres.

Files and results made before the centre of mass and the site were recorded fall back on
the centre of each fragment's bounding box and on the centre of the impact face of the
sample box (the face read from the record, else the spec's default ``x0``); ``source``
says which was used.  For single spheres the box centre is the sphere's centre, so the
fallback is exact there.

Regions are intervals of one of these variables: given boundaries ``0 < b1 < b2 ...``
(the last region open above), or ``"auto"``: the destroyed zone ``[0, r_d)`` and the rest,
with r_d from the single-sphere fraction (:func:`destroyed_zone`).  The issue-22 pictures
import :func:`fragment_places`, :func:`region_index` and :func:`region_names` to draw them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..spec import ImpactSpec

if TYPE_CHECKING:  # options.py imports this module (parse_regions, VARIABLES)
    from .options import AnalysisOptions

#: the region variables, in <d>
VARIABLES = ("r_plane", "r_3d", "depth")
#: the side faces (docs/model.md 7, step 1) and the spec's default
FACES = ("x0", "x1", "y0", "y1")
DEFAULT_FACE = ImpactSpec.face
#: destroyed zone rule (docs/analysis.md): rings of RING <d>; the zone ends where the fraction of
#: single spheres among a ring's fragments first falls below THRESHOLD; rings with fewer than
#: MIN_RING fragments (pooled over realisations) are skipped
RING, THRESHOLD, MIN_RING = 2.0, 0.75, 10
SOURCE_COM = "centre of mass"
SOURCE_BBOX = "bounding-box centre (centre of mass not recorded)"


def parse_regions(text) -> str | tuple[float, ...] | None:
    """``"auto"``, ``"none"`` (None) or boundaries ``"0,8,16"`` -> ``(0.0, 8.0, 16.0)``: increasing,
    finite and >= 0, 0 added in front when missing, at most 20.  Raises ValueError naming
    ``regions``."""
    if text is None or isinstance(text, tuple):
        return text
    t = str(text).strip().lower()
    if t in ("auto", "none"):
        return None if t == "none" else "auto"
    try:
        vals = [float(v) for v in t.split(",") if v.strip()]
    except ValueError:
        raise ValueError(
            f"regions = {text!r}: must be 'auto', 'none' or increasing boundaries in <d>, e.g. 0,8,16"
        ) from None
    if not vals or len(vals) > 20 or not all(math.isfinite(v) and v >= 0 for v in vals):
        raise ValueError(f"regions = {text!r}: 1 to 20 finite boundaries >= 0 in <d>, e.g. 0,8,16")
    if vals[0] > 0:
        vals.insert(0, 0.0)
    if any(b <= a for a, b in zip(vals, vals[1:])):
        raise ValueError(f"regions = {text!r}: the boundaries must increase")
    return tuple(vals)


def bbox_centres(bbox) -> np.ndarray:
    """(n, 3) centre of each box (x0, x1, y0, y1, z0, z1)."""
    b = np.asarray(bbox, dtype=float).reshape(-1, 6)
    return 0.5 * (b[:, 0::2] + b[:, 1::2])


def face_centre(sample_bbox, face: str) -> np.ndarray:
    """The centre of the impact face ``face`` of each sample box (R, 6) -> (R, 3): the site's
    fallback (the selected sphere is the surface sphere nearest the face centre)."""
    b = np.asarray(sample_bbox, dtype=float).reshape(-1, 6)
    site = bbox_centres(b)
    axis, side = "xy".index(face[0]), int(face[1])
    site[:, axis] = b[:, 2 * axis + side]
    return site


def _faces(point) -> tuple[list[str], bool]:
    """The impact face of each realisation, and whether every one was recorded."""
    raw = [str(f) for f in point.realisations.get("impact_face", [""] * point.n_realisations)]
    return [f if f in FACES else DEFAULT_FACE for f in raw], all(f in FACES for f in raw)


def fragment_places(point) -> dict:
    """Each fragment's ``r_plane``, ``r_3d`` and ``depth`` [<d>] from the impact site (module
    docstring), with ``source`` (centre of mass or the bounding-box fallback) and ``site_source``."""
    faces, faces_known = _faces(point)
    rid = point.realisation_index
    recorded = point.fragment_com is not None and point.impact_site is not None
    centre = point.fragment_com if recorded else bbox_centres(point.fragment_bbox)
    sb = point.sample_bbox if point.sample_bbox is not None else np.zeros((point.n_realisations, 6))
    if recorded:
        site = np.asarray(point.impact_site, dtype=float).reshape(-1, 3)
        site_source = "the selected sphere's t = 0 centre"
    else:
        site = np.zeros((point.n_realisations, 3))
        for f in set(faces):
            sel = np.array([x == f for x in faces], dtype=bool)
            site[sel] = face_centre(sb[sel], f)
        site_source = "the centre of the impact face of the sample box" + (
            "" if faces_known else f" (face not recorded: {DEFAULT_FACE}, the default, assumed)"
        )
    d = centre - site[rid]
    depth = np.empty(point.n_fragments)
    for f in set(faces):
        sel = np.array([x == f for x in faces], dtype=bool)[rid]
        axis, side = "xy".index(f[0]), int(f[1])
        plane = sb[rid[sel], 2 * axis + side]
        depth[sel] = (centre[sel, axis] - plane) * (1 - 2 * side)
    return {
        "r_plane": np.hypot(d[:, 0], d[:, 1]),
        "r_3d": np.linalg.norm(d, axis=1),
        "depth": depth,
        "source": SOURCE_COM if recorded else SOURCE_BBOX,
        "site_source": site_source,
    }


def region_index(values, boundaries) -> np.ndarray:
    """Region of each value: k where ``boundaries[k] <= v < boundaries[k+1]``, the last region
    open above (values below the first boundary go to region 0)."""
    k = np.searchsorted(np.asarray(boundaries, dtype=float), np.asarray(values, dtype=float), side="right") - 1
    return np.clip(k, 0, len(boundaries) - 1)


def region_names(boundaries, variable: str = "r_plane") -> list[str]:
    """``["r_plane in [0, 8)", "r_plane >= 8"]`` (in <d>)."""
    b = list(boundaries)
    names = [f"{variable} in [{lo:g}, {hi:.3g})" for lo, hi in zip(b, b[1:])]
    return names + [f"{variable} >= {b[-1]:.3g}" if b[-1] > 0 else f"{variable} >= 0"]


def _crossing(n: np.ndarray, n1: np.ndarray, ring: float, threshold: float, min_ring: int) -> float:
    """The rule of :func:`destroyed_zone` on ring counts ``n`` (fragments) and ``n1`` (single
    spheres): linear interpolation between ring centres; 0 when the first ring is already
    below, NaN when no ring falls below."""
    ok = np.flatnonzero(n >= min_ring)
    if ok.size == 0:
        return float("nan")
    f = n1[ok] / n[ok]
    centre = (ok + 0.5) * ring
    below = np.flatnonzero(f < threshold)
    if below.size == 0:
        return float("nan")
    j = int(below[0])
    if j == 0:
        return 0.0
    f0, f1 = f[j - 1], f[j]
    return float(centre[j - 1] + (f0 - threshold) / (f0 - f1) * (centre[j] - centre[j - 1]))


def destroyed_zone(
    point,
    values=None,
    *,
    ring: float = RING,
    threshold: float = THRESHOLD,
    min_ring: int = MIN_RING,
    n_boot: int = 200,
    seed: int = 0,
) -> dict:
    """The radius r_d of the destroyed zone (docs/analysis.md, "Regions of the plate"): fragments
    pooled over realisations in rings ``[k ring, (k+1) ring)`` of ``values`` (default r_plane);
    f_k = single spheres / fragments of ring k, over rings with at least ``min_ring``
    fragments; r_d is where f first falls below ``threshold``, interpolated linearly between
    the ring centres (0: already below in the first ring; None: never below).  ``err``: the
    standard deviation of r_d over ``n_boot`` resamples of the realisations."""
    v = fragment_places(point)["r_plane"] if values is None else np.asarray(values, dtype=float)
    R = point.n_realisations
    K = int(np.floor(v.max() / ring)) + 1 if v.size else 1
    cell = point.realisation_index * K + np.floor(v / ring).astype(np.int64)
    n = np.bincount(cell, minlength=R * K).reshape(R, K)
    n1 = np.bincount(cell, weights=(point.fragment_size == 1), minlength=R * K).reshape(R, K)
    r_d = _crossing(n.sum(0), n1.sum(0), ring, threshold, min_ring)
    boots = []
    if n_boot > 0 and R > 1:
        rng = np.random.default_rng(seed)
        w = np.stack([np.bincount(rng.integers(0, R, R), minlength=R) for _ in range(n_boot)])
        nb, n1b = w @ n, w @ n1
        boots = [_crossing(nb[b], n1b[b], ring, threshold, min_ring) for b in range(n_boot)]
    fin = [b for b in boots if math.isfinite(b)]
    tot = n.sum(0)
    return {
        "r_d": r_d if math.isfinite(r_d) else None,
        "err": float(np.std(fin, ddof=1)) if len(fin) > 1 else None,
        "n_boot": len(boots),
        "n_boot_determined": len(fin),
        "ring": ring,
        "threshold": threshold,
        "min_ring": min_ring,
        "rule": (
            f"single spheres / fragments in rings of {ring:g} <d> first below {threshold:g} (rings with at "
            f"least {min_ring} fragments; linear between ring centres)"
        ),
        "profile": {
            "r": ((np.arange(K) + 0.5) * ring).tolist(),
            "n": tot.tolist(),
            "single_fraction": [float(a / b) if b else None for a, b in zip(n1.sum(0), tot)],
        },
    }


def _largest_mask(point) -> np.ndarray:
    """True at the largest fragment of each realisation (the first of equal ones)."""
    out = np.zeros(point.n_fragments, dtype=bool)
    off = point.realisation_offsets
    for a, b in zip(off[:-1], off[1:]):
        if b > a:
            out[a + int(np.argmax(point.fragment_mass[a:b]))] = True
    return out


def region_boundaries(point, options: AnalysisOptions, *, values=None) -> tuple[tuple[float, ...], dict | None, str]:
    """``(boundaries, destroyed zone or None, rule)`` of one point for ``options.regions`` of
    ``options.region_by``: the given boundaries, or for ``"auto"`` ``(0, r_d)`` (just ``(0,)``
    where r_d is 0 or not determined; r_d's error from ``options.n_boot`` resamples)."""
    regions = options.regions
    if isinstance(regions, tuple):
        return regions, None, "given"
    if regions is None:
        raise ValueError("regions = None: no region split asked for")
    v = fragment_places(point)[options.region_by] if values is None else values
    dz = destroyed_zone(point, v, n_boot=options.n_boot, seed=options.seed)
    b = (0.0, dz["r_d"]) if dz["r_d"] else (0.0,)
    return b, dz, f"destroyed zone: {dz['rule']}"


def region_split(point, options: AnalysisOptions, md=None) -> dict:
    """p(m) of one point by region of the plate, with the tau report and verdict of each region
    (:func:`.taureport.tau_report` on the region's fragments, all realisations and their
    M_tot kept, LS on the whole point's bin edges, as for the classes), the share of the
    fragments, of the mass (mean over realisations of region mass / M_tot) and of the mass
    without each realisation's largest fragment (of M1 = sum m - m_max), and the fraction of
    single spheres.  ``options``: the regions (``regions``, ``region_by``), the resamples, and
    each region's report with ``options.class_n_gof`` goodness-of-fit sets."""
    from .massdist import point_massdist
    from .taureport import tau_report

    md = md if md is not None else point_massdist(point)
    variable = options.region_by
    sub_options = options.replace(n_gof=options.class_n_gof)
    places = fragment_places(point)
    v = places[variable]
    bounds, dz, rule = region_boundaries(point, options, values=v)
    k = region_index(v, bounds)
    R, rid = point.n_realisations, point.realisation_index
    Mt = np.asarray(point.realisations["total_mass"], dtype=float)
    big = _largest_mask(point)
    m1 = np.bincount(rid[~big], weights=point.fragment_mass[~big], minlength=R)
    out = []
    for j, name in enumerate(region_names(bounds, variable)):
        sel = k == j
        sub = point.subset(sel)
        mass = np.bincount(rid[sel], weights=point.fragment_mass[sel], minlength=R)
        debris = np.bincount(rid[sel & ~big], weights=point.fragment_mass[sel & ~big], minlength=R)
        ok = m1 > 0  # M1 = 0: a single fragment, no share without it
        mass_share = float(np.mean(mass / Mt)) if R else None
        debris_share = float(np.mean(debris[ok] / m1[ok])) if ok.any() else None
        rep = tau_report(sub, point_massdist(sub, edges=md.bin_edges), sub_options)
        out.append(
            {
                "name": name,
                "lo": bounds[j],
                "hi": bounds[j + 1] if j + 1 < len(bounds) else None,
                "n_fragments": int(sel.sum()),
                "fragment_share": float(sel.mean()) if sel.size else None,
                "mass_share": mass_share,
                "mass_share_without_largest": debris_share,
                "single_fraction": float(np.mean(point.fragment_size[sel] == 1)) if sel.any() else None,
                "verdict": rep["verdict"],
                "tau": rep,
            }
        )
    return {
        "variable": variable,
        "unit": "<d>",
        "source": places["source"],
        "site_source": places["site_source"],
        "rule": rule,
        "boundaries": list(bounds),
        "destroyed_zone": dz,
        "regions": out,
    }


def region_counts(point, md, boundaries, variable: str = "r_plane") -> list[np.ndarray]:
    """Fragments per bin of ``md`` (the whole point's edges) in each region: the partial
    densities ``counts / (N_frag,total width)`` add up to p(m), as the classes' do."""
    from .massdist import mass_fractions

    k = region_index(fragment_places(point)[variable], boundaries)
    mu = mass_fractions(point)
    return [np.histogram(mu[k == j], md.bin_edges)[0] for j in range(len(boundaries))]
