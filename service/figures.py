"""The figures of a sweep on its web page: the plots of ``fraglab plot``
(engine/figures/standard.py), each drawn by a worker as a figure job
(:func:`fraglab.service.jobs.ask_figure`) and cached on disk until the sweep's result count or
the figures' code changes (``<data>/exports/figures/<id>-<n results>-<digest>-<kind>[-H<H>].png``).

The API only names the file (:func:`figure_path`) and serves it once it is there; the worker
draws it (:func:`draw_figure`, matplotlib, the analysis' fits): the API process never runs one.
"""

from __future__ import annotations

import logging
import os
import threading
from pathlib import Path

from fraglab.engine.version import source_digest

from .data.views import SweepView
from .export import exports_dir

log = logging.getLogger(__name__)

#: kind -> (title, drawn per thickness)
KINDS = {
    "moments": ("<M2/M1> against v0, per H, with v_c", False),
    "massdist": ("p(m) per v0", True),
    "subsets": ("bulk / surface / spanning subsets", True),
    "collapse": ("velocity collapse", True),
}
MAX_H_FIGURES = 6  # per-H figures for at most this many thicknesses
DPI = 100  # legends at 7.5 pt stay readable (engine.figures.style.LEGEND_FS)


class NoResults(LookupError):
    """The sweep has no result yet: nothing to draw."""


def _h_tag(H: float | None) -> str:
    return "" if H is None else f"-H{H:g}"


def figure_path(data_dir, view: SweepView, kind: str, H: float | None) -> Path:
    """The cached PNG, per result count and per digest of the figures' code (a figure drawn by
    other code is never served)."""
    d = exports_dir(data_dir) / "figures"
    d.mkdir(exist_ok=True)
    return d / f"{view.id}-{view.counts.succeeded}-{source_digest('figures')}-{kind}{_h_tag(H)}.png"


def _count(path: Path, sweep_id: str) -> int | None:
    """The result count in the name of a figure of ``sweep_id`` (None: not such a name)."""
    head = path.name[len(sweep_id) + 1 :].split("-", 1)[0]
    return int(head) if head.isdigit() else None


def _others(target: Path, sweep_id: str, kind: str, H: float | None) -> list[tuple[int, Path]]:
    """The other PNGs of this figure of the sweep, any count and any code, with their counts."""
    out = []
    for p in target.parent.glob(f"{sweep_id}-*-{kind}{_h_tag(H)}.png"):
        n = _count(p, sweep_id)
        if p != target and n is not None:
            out.append((n, p))
    return out


def latest_figure(target: Path, sweep_id: str, kind: str, H: float | None) -> Path | None:
    """The newest PNG of this figure drawn by this code for fewer results than ``target``'s:
    what the page shows while the worker draws ``target``."""
    digest = source_digest("figures")
    mine = _count(target, sweep_id) or 0
    older = [(n, p) for n, p in _others(target, sweep_id, kind, H) if n < mine and f"-{digest}-" in p.name]
    return max(older)[1] if older else None


def draw_figure(queue, sweep_id: str, kind: str, H: float | None, target: Path) -> None:
    """Draw the figure ``kind`` (at thickness ``H``) of the sweep's stored results to ``target``
    (written to a temporary name, then renamed) and remove the figure's files of fewer results
    (and of other code).  A job whose count the sweep has passed draws nothing (its page asks
    for the newer one).  Blocking: a worker runs it (a figure job), never the API."""
    from fraglab.engine.analysis.point import as_points
    from fraglab.engine.figures.standard import make_figure

    view = queue.get_sweep(sweep_id, detail=False)
    count = _count(target, sweep_id)
    if count is None:
        raise ValueError(f"{target.name} is not the name of a figure of sweep {sweep_id}")
    if view is None or view.counts.succeeded != count:
        log.info("figure %s: the sweep has %s results now; not drawn", target.name, view and view.counts.succeeded)
        return
    points = as_points([(h, v, res) for h, v, res in queue.sweep_points(sweep_id) or [] if res])
    if not points:
        raise NoResults(f"sweep {sweep_id} has no result yet")
    fig = make_figure(kind, points, H=H)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    fig.savefig(tmp, dpi=DPI, format="png", bbox_inches="tight")
    os.replace(tmp, target)
    for n, old in _others(target, sweep_id, kind, H):
        if n <= count:  # a newer count's figure stays
            old.unlink(missing_ok=True)
