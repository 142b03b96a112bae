"""Pictures of the fragments of one realisation (docs/python-api.md, "Pictures"):

1. ``plate``   - the reassembled plate coloured by fragment (:func:`draw_plate`);
2. ``regions`` - p(m) with mass ranges and the plate coloured by range (:func:`draw_regions`);
3. ``classes`` - the largest bulk, surface and spanning fragments with their boxes (:func:`draw_classes`);
4. ``animation`` - the breakup in time (:func:`animate`) and its print panel (:func:`frames_figure`).

Data: :class:`Plate` and :class:`Frames` (:mod:`.data`), from a run (:func:`recompute`), from
stored labels (:func:`plate_from_labels`) or from a results file (:func:`stored_plate`).
"""

from __future__ import annotations

import os

from .animation import animate, draw_frame, frames_figure
from .data import Frames, NotTheStoredResult, Plate, check_same, plate_from_labels, recompute, sweep_origin
from .draw import classes_figure, draw_classes, draw_plate, draw_regions, plate_figure, regions_figure
from .stored import stored_plate

#: picture kind -> file name, for ``fraglab run --pictures`` and ``fraglab picture``
KINDS = {
    "plate": "plate.png",
    "regions": "regions.png",
    "classes": "classes.png",
    "animation": "animation.gif",
    "frames": "frames.png",
}
STILL = ("plate", "regions", "classes")
DPI = 110


def figure_of(kind: str, plate, frames=None, **kw):
    """The Figure of a still ``kind`` (plate, regions, classes, frames)."""
    if kind == "plate":
        return plate_figure(plate)
    if kind == "regions":
        return regions_figure(plate, **kw)
    if kind == "classes":
        return classes_figure(plate)
    if kind == "frames":
        if frames is None:
            raise ValueError("the frames panel needs the frames of a recomputation (frames=True)")
        return frames_figure(plate, frames)
    raise ValueError(f"picture kind = {kind!r}: must be one of {sorted(KINDS)}")


def write_picture(kind: str, plate, path, frames=None, dpi: int = DPI) -> str:
    """Draw ``kind`` into ``path`` (PNG, or the GIF / MP4 of the animation)."""
    path = os.fspath(path)
    if kind == "animation":
        if frames is None:
            raise ValueError("the animation needs the frames of a recomputation (frames=True)")
        return animate(plate, frames, path)
    figure_of(kind, plate, frames).savefig(path, dpi=dpi)
    return path


def write_pictures(directory, plate, frames=None, kinds=None) -> dict:
    """Write pictures 1-3 (and 4, the animation and its panel, when ``frames`` are given)
    into ``directory``; returns kind -> path."""
    os.makedirs(directory, exist_ok=True)
    kinds = kinds or (STILL + (("animation", "frames") if frames is not None else ()))
    return {k: write_picture(k, plate, os.path.join(directory, KINDS[k]), frames) for k in kinds}


__all__ = [
    "Plate",
    "Frames",
    "NotTheStoredResult",
    "recompute",
    "plate_from_labels",
    "stored_plate",
    "check_same",
    "sweep_origin",
    "draw_plate",
    "draw_regions",
    "draw_classes",
    "draw_frame",
    "animate",
    "plate_figure",
    "regions_figure",
    "classes_figure",
    "frames_figure",
    "figure_of",
    "write_picture",
    "write_pictures",
    "KINDS",
    "STILL",
    "DPI",
]
