"""The plate of a realisation held in a results file (docs/results-format.md): its spec
from the file's attributes, its labels from ``fragment_labels`` where the file kept them,
otherwise from a recomputation (:func:`fraglab.engine.figures.pictures.data.recompute`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Callable, Iterable

from ...analysis.point import PointData
from ...io.results_io import read_fragment_labels, read_sweep_h5
from ...run.sweepgrid import SweepSpec
from ...spec import RealisationSpec, SpecError
from .data import check_same, plate_from_labels, recompute, sweep_origin

log = logging.getLogger(__name__)


def find_point(points: list[PointData], H: float, v0: float) -> int:
    """Index of the point (H, v0) in ``points``; SpecError listing the points otherwise."""
    for i, p in enumerate(points):
        if abs(p.H - H) < 1e-9 and abs(p.v0 - v0) < 1e-9:
            return i
    have = ", ".join(f"{p.H:g},{p.v0:g}" for p in points)
    raise SpecError(f"point H = {H:g}, v0 = {v0:g} is not in the file: it holds {have or 'no points'}")


def _spec_part(attrs: dict, name: str) -> dict:
    """The file's attribute ``name`` (``spec_json`` or ``sweep_spec``) as a JSON object."""
    raw = attrs[name]
    if isinstance(raw, str):
        try:
            raw = json.loads(raw)
        except ValueError:
            raise SpecError(f"the file's {name} is not JSON: the realisation cannot be rebuilt") from None
    if not isinstance(raw, dict):
        raise SpecError(f"the file's {name} is a {type(raw).__name__}, not a spec: the realisation cannot be rebuilt")
    return raw


def realisation_spec(attrs: dict, point: PointData, k: int) -> tuple[RealisationSpec, str]:
    """The spec of realisation ``k`` of ``point`` and its origin (``Plate.origin``): ``spec_json``
    (a file of ``fraglab run``: its seed is the user's, no origin) or the sweep's ``sweep_spec``
    (validated: the search is over its realisations; the origin names the sweep's seed and
    the realisation's index), matched to the stored spec hash.  A spec that is not one is a
    SpecError naming the attribute."""
    want = str(point.realisations["spec_hash"][k])
    name = "spec_json" if "spec_json" in attrs else "sweep_spec" if "sweep_spec" in attrs else None
    if name is None:
        raise SpecError("the file has neither spec_json nor sweep_spec: the realisation cannot be rebuilt")
    part = _spec_part(attrs, name)
    try:
        if name == "spec_json":
            specs: Iterable[tuple[RealisationSpec, str]] = [(RealisationSpec.from_dict(part), "")]
        else:
            sweep = SweepSpec.from_dict(part).validate()
            specs = (
                (sweep.point_spec(point.H, point.v0, r), sweep_origin(sweep.seed, r)) for r in range(sweep.realisations)
            )
    except (TypeError, ValueError) as exc:
        raise SpecError(f"the file's {name} is not a valid spec ({exc}): the realisation cannot be rebuilt") from None
    for spec, origin in specs:
        if spec.spec_hash() == want:
            return spec, origin
    raise SpecError(
        f"no spec of the file's sweep has the stored spec hash {want[:16]} of realisation {k}: "
        "it was computed by another model version"
    )


def stored_plate(
    path,
    H: float,
    v0: float,
    k: int,
    *,
    frames: bool = False,
    progress=None,
    check: Callable[[RealisationSpec], None] | None = None,
):
    """``(plate, frames)`` of realisation ``k`` of point (H, v0) in the results file ``path``.

    Stored labels are used when present (and no frames are asked for); otherwise the
    realisation runs again.  Either way the fragments must equal the stored ones
    (:class:`~fraglab.engine.figures.pictures.data.NotTheStoredResult` if not).  ``check``, given,
    sees the realisation's spec before its plate is built (packing, run) and raises to
    refuse it: the file may describe a plate of any size (``fraglab picture`` applies the
    service's limits, :func:`fraglab.service.limits.check_realisation`).
    """
    points, attrs = read_sweep_h5(path)
    i = find_point(points, H, v0)
    point = points[i]
    if not 0 <= k < point.n_realisations:
        raise SpecError(
            f"realisation = {k} is out of range: the point holds {point.n_realisations} "
            f"(0 to {point.n_realisations - 1})"
        )
    spec, origin = realisation_spec(attrs, point, k)
    if check is not None:
        check(spec)
    stored_mass = point.fragment_mass[point.realisation_offsets[k] : point.realisation_offsets[k + 1]]
    labels = None if frames else read_fragment_labels(path, i, k)
    if labels is not None:
        plate, fr = plate_from_labels(spec, labels), None
    else:
        log.info("recomputing realisation %d of H = %g, v0 = %g (seed %d)", k, H, v0, spec.seed)
        plate, _, fr = recompute(spec, frames=frames, progress=progress)
    check_same(plate, stored_mass, f"realisation {k} stored in {path}")
    return dataclasses.replace(plate, origin=origin), fr
