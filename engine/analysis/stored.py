"""What a results file stores beside a point's raw fragments, computed here and only here: the
moments per realisation, the pooled p(m) per class, each fragment's place from the impact site,
and the tau reports (docs/results-format.md).  :mod:`fraglab.engine.io.results_io` writes them
and computes nothing; :func:`fraglab.engine.run.results_file.write_results` puts the two together.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..jsonutil import jsonable
from .massdist import MassDistribution, point_massdist
from .moments import realisation_moments
from .options import AnalysisOptions
from .point import PointData
from .regions import fragment_places
from .taureport import class_tau_reports, tau_report

#: The tau fits stored with every point: few resamples (a sweep rewrites its file at every
#: checkpoint; ``fraglab analyze`` recomputes with its own).
STORED_OPTIONS = AnalysisOptions(n_boot=200, n_gof=200)


@dataclass(frozen=True)
class TauSummaries:
    """The tau report of a point and its reports per class, as JSON-able dicts, or the error
    text of a failed analysis (which never loses the raw results): ``classes`` is None when the
    whole point's report failed."""

    report: dict | str
    classes: dict | str | None


@dataclass(frozen=True)
class PointProducts:
    """What the writer stores of a point beside its raw fragments."""

    moments: dict  # M1, M2, m_max, ratio per realisation (analysis.moments)
    massdist: MassDistribution  # pooled p(m) per class
    places: dict  # r_plane, r_3d, depth per fragment, with source and site_source
    tau: TauSummaries
    options: AnalysisOptions  # the resamples of the tau fits


def tau_summaries(p: PointData, options: AnalysisOptions) -> TauSummaries:
    """The point's tau report and its per-class reports with ``options``' resamples; a failure
    of either becomes its error text."""
    try:
        rep = jsonable(tau_report(p, options=options))
    except Exception as exc:  # noqa: BLE001 - an analysis failure must never lose the raw results
        return TauSummaries(f"{type(exc).__name__}: {exc}", None)
    try:
        reps = {name: jsonable(r) for name, r in class_tau_reports(p, options=options).items()}
    except Exception as exc:  # noqa: BLE001 - as above
        return TauSummaries(rep, f"{type(exc).__name__}: {exc}")
    return TauSummaries(rep, reps)


class TauMemo:
    """The tau summaries of the points seen so far, keyed by point and realisation set.

    A sweep rewrites its whole file at every checkpoint; with a memo kept between the writes,
    only the points that gained realisations since the last one are analysed again.  The
    reports are deterministic (fixed resampling seed), so a memoised report is the one a fresh
    write computes.  One entry per point: the memo stays as small as the file.
    """

    def __init__(self) -> None:
        self._by_point: dict[tuple, tuple] = {}

    def summaries(self, p: PointData) -> TauSummaries:
        key = (float(p.H), float(p.v0))
        ident = tuple(str(h) for h in p.realisations["spec_hash"])  # a spec hash fixes its fragments
        hit = self._by_point.get(key)
        if hit is not None and hit[0] == ident:
            return hit[1]
        value = tau_summaries(p, STORED_OPTIONS)
        self._by_point[key] = (ident, value)
        return value


def point_products(p: PointData, memo: TauMemo | None = None) -> PointProducts:
    """Everything the results file stores of point ``p`` beyond its raw fragments."""
    return PointProducts(
        moments=realisation_moments(p.fragment_mass, p.realisation_offsets),
        massdist=point_massdist(p, per_realisation=False),
        places=fragment_places(p),
        tau=memo.summaries(p) if memo is not None else tau_summaries(p, STORED_OPTIONS),
        options=STORED_OPTIONS,
    )
