"""A results file made from results: the analysis computes what the file stores beside the raw
fragments (:mod:`fraglab.engine.analysis.stored`), the writer stores both
(:func:`fraglab.engine.io.results_io.write_sweep_h5`).  The one call of every producer of
results files: the sweep runner, ``fraglab run --out``, the service's exports."""

from __future__ import annotations

from ..analysis.point import as_points
from ..analysis.stored import TauMemo, point_products
from ..io.results_io import write_sweep_h5


def write_results(
    path, points, attrs: dict | None = None, labels: dict | None = None, memo: TauMemo | None = None
) -> str:
    """Write the sweep ``points`` (PointData, or ``(H, v0, [RealisationResult])`` triples) to
    ``path`` atomically with their analysis; ``attrs``, ``labels`` as for
    :func:`~fraglab.engine.io.results_io.write_sweep_h5`; ``memo``: a
    :class:`~fraglab.engine.analysis.stored.TauMemo` kept between writes of the same sweep (its
    checkpoints).  Returns the path written."""
    pts = as_points(points)
    return write_sweep_h5(path, pts, [point_products(p, memo) for p in pts], attrs=attrs, labels=labels)
