"""Figures of a sweep for the web pages: the plots of ``fraglab plot`` (engine/figures/standard.py),
rendered on the server from the store and cached on disk until the sweep's result
count or the figures' code changes (``<data>/exports/figures/<id>-<n results>-<digest>-<kind>[-H<H>].png``).

Rendering is blocking (matplotlib): the pages call :func:`figure_png` from a thread of
the pool, never on the event loop, and one lock serialises matplotlib (pyplot is not
thread-safe).  A figure already cached is served without taking the lock.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

from fraglab.engine.version import source_digest

from ..data.views import SweepView
from ..export import exports_dir

#: kind -> (title, drawn per thickness)
KINDS = {
    "moments": ("<M2/M1> against v0, per H, with v_c", False),
    "massdist": ("p(m) per v0", True),
    "subsets": ("bulk / surface / spanning subsets", True),
    "collapse": ("velocity collapse", True),
}
MAX_H_FIGURES = 6  # per-H figures for at most this many thicknesses
DPI = 100  # legends at 7.5 pt stay readable (engine.figures.style.LEGEND_FS)

_render_lock = threading.Lock()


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


def figure_png(queue, data_dir, view: SweepView, kind: str, H: float | None) -> Path:
    """Path of the PNG of ``kind`` for the sweep in state ``view`` (rendered if needed)."""
    path = figure_path(data_dir, view, kind, H)
    if path.exists():
        return path
    if view.counts.succeeded == 0:
        raise NoResults(f"sweep {view.id} has no result yet")
    with _render_lock:
        if path.exists():
            return path
        from fraglab.engine.analysis.point import as_points
        from fraglab.engine.figures.standard import make_figure

        points = as_points([(h, v, res) for h, v, res in queue.sweep_points(view.id) if res])
        if not points:
            raise NoResults(f"sweep {view.id} has no result yet")
        fig = make_figure(kind, points, H=H)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
        fig.savefig(tmp, dpi=DPI, format="png", bbox_inches="tight")
        os.replace(tmp, path)
        # older counts of this figure are stale now
        for old in path.parent.glob(f"{view.id}-*-{kind}{_h_tag(H)}.png"):
            if old != path:
                old.unlink(missing_ok=True)
    return path


def alt_text(kind: str, H: float | None, Hs: list[float], v0s: list[float], thickness: list[dict]) -> str:
    """What a figure shows, for its ``alt``: the axes, the curves and the key numbers."""
    hs = ", ".join(f"{h:g}" for h in Hs)
    vs = ", ".join(f"{v:.3g}" for v in v0s[:8]) + (" ..." if len(v0s) > 8 else "")
    if kind == "moments":
        vc = [f"v_c = {t['v_c']:.3g} c at H = {t['H']:g}" for t in thickness if t.get("v_c") is not None]
        return (
            f"Line plot of the average moment ratio <M2/M1>, in particle masses, against the impact "
            f"velocity v0/c, one line with error bars per thickness H = {hs} <d>; a dotted vertical line "
            f"marks each critical velocity" + (f" ({'; '.join(vc)})." if vc else ".")
        )
    if kind == "massdist":
        return (
            f"Log-log plot of the fragment mass distribution p(m) against m/M_tot at H = {H:g} <d>, one "
            f"curve per impact velocity v0/c = {vs}, with dashed power-law guides of the fitted exponent tau."
        )
    if kind == "subsets":
        return (
            f"Log-log plots of p(m) at H = {H:g} <d> for all fragments and for the bulk, surface and "
            "spanning subsets, at the lowest velocity, the one nearest v_c and the highest velocity."
        )
    return (
        f"Four log-log panels (all, bulk, surface, spanning fragments) of the mass distributions at "
        f"H = {H:g} <d> rescaled by powers of v0/c so that the velocities collapse, with the fitted "
        "master curve where the data constrain it."
    )
