"""Picture 4, the breakup in time: the plate seen from above as it breaks, intact beams
coloured by their axial strain (blue compressed, red stretched: the wave front shows; an
unstrained beam is transparent), spheres by their final fragment; as an animation (GIF through Pillow, or MP4 through
ffmpeg where it is installed) and as a panel of a few frames for print.
"""

from __future__ import annotations

import shutil

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from ..style import LEGEND_FS, TITLE_FS
from .views import SITE_STYLE, fragment_colours, sphere_patches

STRAIN_CMAP = "coolwarm"


def strain_scale(frames, quantile: float = 0.98) -> float:
    """Colour-scale limit: the ``quantile`` of |strain| of the intact beams over all frames."""
    vals = np.abs(frames.strain[frames.intact])
    return float(np.quantile(vals, quantile)) if vals.size and np.quantile(vals, quantile) > 0 else 1e-3


def beam_alpha(strain, scale: float) -> np.ndarray:
    """A beam's opacity: |strain| / scale, at most 1, so that an unstrained beam (the colour
    map's grey) leaves the spheres under it in view and the wave front stands out."""
    return np.clip(np.abs(np.asarray(strain, dtype=float)) / scale, 0.0, 1.0)


def draw_frame(ax, plate, frames, k: int, *, colours=None, scale=None, legend: bool = False):
    """Frame ``k`` on a 2D Axes (top view): the spheres as discs of their radii in their final
    fragment's colour (the highest on top), the intact beams over them coloured by strain,
    as opaque as they are strained (:func:`beam_alpha`).  Returns the beams' LineCollection
    (its array holds the strains drawn)."""
    if colours is None:
        colours, _ = fragment_colours(plate)
    scale = strain_scale(frames) if scale is None else scale
    pos = frames.pos[k]
    live = frames.intact[k]
    segs = np.stack([pos[frames.beam_i[live], :2], pos[frames.beam_j[live], :2]], axis=1)
    lines = LineCollection(list(segs), cmap=STRAIN_CMAP, norm=Normalize(-scale, scale), linewidths=0.8, zorder=2)
    lines.set_array(frames.strain[k][live])
    lines.set_alpha(beam_alpha(frames.strain[k][live], scale).tolist())
    sphere_patches(ax, pos[:, :2], plate.radius, np.asarray(colours), np.argsort(pos[:, 2], kind="stable"))
    ax.add_collection(lines)
    ax.scatter([plate.site[0]], [plate.site[1]], label="impact site", **{**SITE_STYLE, "s": 90})
    s = plate.sample_bbox
    pad = 0.15 * (s[1] - s[0])
    ax.set_xlim(s[0] - pad, s[1] + pad)
    ax.set_ylim(s[2] - pad, s[3] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [<d>]")
    ax.set_ylabel("y [<d>]")
    broken = int((~live).sum())
    ax.set_title(f"t = {frames.t[k]:.0f} t0, {broken} beams broken", fontsize=TITLE_FS)
    if legend:
        ax.legend(fontsize=LEGEND_FS, loc="upper right")
    return lines


def _colourbar(fig, lines, axes):
    cb = fig.colorbar(lines, ax=axes, shrink=0.8, pad=0.02)
    cb.set_label("beam strain (l - l0)/l0: blue compressed, red stretched", fontsize=LEGEND_FS)
    cb.ax.tick_params(labelsize=LEGEND_FS)


def panel_indices(n_frames: int, n: int = 4) -> list[int]:
    """``n`` frames spread over the breakup: the first after t = 0, two between, the last."""
    return sorted({int(round(x)) for x in np.linspace(1 if n_frames > n else 0, n_frames - 1, n)})


def frames_figure(plate, frames, n: int = 4) -> Figure:
    """The print panel: ``n`` frames side by side with one strain colour bar."""
    fig = Figure(figsize=(3.2 * n + 1.2, 3.6))
    axes = fig.subplots(1, n, squeeze=False)[0]
    fig.subplots_adjust(left=0.05, right=0.9, top=0.78, bottom=0.14, wspace=0.15)
    colours, _ = fragment_colours(plate)
    scale = strain_scale(frames)
    for ax, k in zip(axes, panel_indices(frames.t.size, n)):
        lines = draw_frame(ax, plate, frames, k, colours=colours, scale=scale, legend=ax is axes[0])
        if ax is not axes[0]:  # one y axis for the row: the neighbours' tick labels overlapped
            ax.set_ylabel("")
            ax.tick_params(labelleft=False)
    _colourbar(fig, lines, list(axes))
    fig.suptitle(
        f"The breakup in time, seen from above (spheres in their final fragment's colour)\n{plate.title}",
        fontsize=TITLE_FS + 1,
    )
    return fig


def animate(plate, frames, path, *, fps: int = 6, dpi: int = 80) -> str:
    """Write the animation of ``frames`` to ``path`` (.gif through Pillow; .mp4 needs ffmpeg)."""
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

    path = str(path)
    writer: FFMpegWriter | PillowWriter
    if path.endswith(".mp4"):
        if shutil.which("ffmpeg") is None:
            raise RuntimeError(f"{path}: MP4 needs ffmpeg, which is not installed; write a .gif instead")
        writer = FFMpegWriter(fps=fps)
    elif path.endswith(".gif"):
        writer = PillowWriter(fps=fps)
    else:
        raise ValueError(f"{path}: the animation must be a .gif or an .mp4 file")
    fig = Figure(figsize=(6.4, 5.2))
    ax = fig.add_subplot()
    colours, _ = fragment_colours(plate)
    scale = strain_scale(frames)
    lines = draw_frame(ax, plate, frames, 0, colours=colours, scale=scale, legend=True)
    _colourbar(fig, lines, ax)
    fig.suptitle(plate.title, fontsize=TITLE_FS)

    def update(k):
        for artist in list(ax.collections):
            artist.remove()
        draw_frame(ax, plate, frames, k, colours=colours, scale=scale)
        return ax.collections

    FuncAnimation(fig, update, frames=frames.t.size, blit=False).save(path, writer=writer, dpi=dpi)
    return path
