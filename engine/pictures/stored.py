"""The plate of a realisation held in a results file (docs/results-format.md): its spec
from the file's attributes, its labels from ``fragment_labels`` where the file kept them,
otherwise from a recomputation (:func:`fraglab.engine.pictures.data.recompute`).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable

from ..analysis.point import PointData
from ..results_io import read_fragment_labels, read_sweep_h5
from ..spec import RealisationSpec, SpecError
from ..sweepgrid import SweepSpec
from .data import check_same, plate_from_labels, recompute

log = logging.getLogger(__name__)


def find_point(points: list[PointData], H: float, v0: float) -> int:
    """Index of the point (H, v0) in ``points``; SpecError listing the points otherwise."""
    for i, p in enumerate(points):
        if abs(p.H - H) < 1e-9 and abs(p.v0 - v0) < 1e-9:
            return i
    have = ", ".join(f"{p.H:g},{p.v0:g}" for p in points)
    raise SpecError(f"point H = {H:g}, v0 = {v0:g} is not in the file: it holds {have or 'no points'}")


def realisation_spec(attrs: dict, point: PointData, k: int) -> RealisationSpec:
    """The spec of realisation ``k`` of ``point``: ``spec_json`` (a file of ``fraglab run``)
    or the sweep's ``sweep_spec``, matched to the stored spec hash."""
    want = str(point.realisations["spec_hash"][k])
    if "spec_json" in attrs:
        specs: Iterable[RealisationSpec] = [RealisationSpec.from_dict(json.loads(attrs["spec_json"]))]
    elif "sweep_spec" in attrs:
        raw = attrs["sweep_spec"]
        sweep = SweepSpec.from_dict(json.loads(raw) if isinstance(raw, str) else raw)
        specs = (sweep.point_spec(point.H, point.v0, r) for r in range(sweep.realisations))
    else:
        raise SpecError("the file has neither spec_json nor sweep_spec: the realisation cannot be rebuilt")
    for spec in specs:
        if spec.spec_hash() == want:
            return spec
    raise SpecError(
        f"no spec of the file's sweep has the stored spec hash {want[:16]} of realisation {k}: "
        "it was computed by another model version"
    )


def stored_plate(path, H: float, v0: float, k: int, *, frames: bool = False, progress=None):
    """``(plate, frames)`` of realisation ``k`` of point (H, v0) in the results file ``path``.

    Stored labels are used when present (and no frames are asked for); otherwise the
    realisation runs again.  Either way the fragments must equal the stored ones
    (:class:`~fraglab.engine.pictures.data.NotTheStoredResult` if not).
    """
    points, attrs = read_sweep_h5(path)
    i = find_point(points, H, v0)
    point = points[i]
    if not 0 <= k < point.n_realisations:
        raise SpecError(
            f"realisation = {k} is out of range: the point holds {point.n_realisations} "
            f"(0 to {point.n_realisations - 1})"
        )
    spec = realisation_spec(attrs, point, k)
    stored_mass = point.fragment_mass[point.realisation_offsets[k] : point.realisation_offsets[k + 1]]
    labels = None if frames else read_fragment_labels(path, i, k)
    if labels is not None:
        plate, fr = plate_from_labels(spec, labels), None
    else:
        log.info("recomputing realisation %d of H = %g, v0 = %g (seed %d)", k, H, v0, spec.seed)
        plate, _, fr = recompute(spec, frames=frames, progress=progress)
    check_same(plate, stored_mass, f"realisation {k} stored in {path}")
    return plate, fr
