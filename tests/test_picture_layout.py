"""The pictures' layout and words (issue 38 item 5), read from the returned Figures: the classes
picture has no blank band, the breakup's frames show the spheres they promise, one y axis per
row, and every title names a sweep's realisation by the user's seed and its index.  A plate
built by hand (no simulation) stands in for a run."""

from __future__ import annotations

import dataclasses
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from fraglab.engine.analysis.synthetic import synthetic_point
from fraglab.engine.figures.pictures import Frames, Plate, classes_figure, frames_figure, sweep_origin
from fraglab.engine.figures.pictures.animation import beam_alpha, draw_frame
from fraglab.engine.figures.pictures.draw import scene_extent
from fraglab.engine.figures.pictures.stored import realisation_spec
from fraglab.engine.figures.pictures.views import fragment_colours
from fraglab.engine.model.fragments import from_components
from fraglab.engine.run.sweepgrid import SweepSpec, realisation_seed
from fraglab.engine.spec import RealisationSpec
from fraglab.service import pictures
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.figure import Figure
from matplotlib.text import Text

SEED = realisation_seed(7, 3.0, 0.3, 2)  # what a sweep of seed 7 gives its realisation 2


@pytest.fixture(scope="module")
def plate():
    """A 10 x 10 x 3 plate of unit spheres: a 40-sphere fragment, a 20-sphere one, single spheres."""
    pos = np.array(list(itertools.product(range(10), range(10), range(3))), dtype=float)
    raw = np.where(pos[:, 0] < 4, 0, np.where(pos[:, 0] < 6, 1, 2 + np.arange(pos.shape[0])))
    raw = np.unique(raw, return_inverse=True)[1]
    mass = np.ones(pos.shape[0])
    spec = RealisationSpec.from_dict(
        {"sample": {"L": 10.0, "H": 3.0}, "impact": {"v0": 0.3, "sound_speed": 1.5}, "seed": SEED}
    )
    return Plate(spec, pos, np.full(pos.shape[0], 0.5), mass, from_components(pos, mass, raw), pos[0].copy())


@pytest.fixture(scope="module")
def frames(plate):
    """Two frames; in the second three beams strained, the rest at rest."""
    pos = plate.pos0
    pairs = [(i, j) for i in range(len(pos)) for j in range(i + 1, len(pos)) if np.sum((pos[i] - pos[j]) ** 2) == 1]
    bi, bj = (np.array(x) for x in zip(*pairs))
    strain = np.zeros((2, bi.size), np.float32)
    strain[1, :3] = (-0.01, 0.005, 0.01)
    return Frames(
        np.array([0.0, 5.0]), np.stack([pos, pos]).astype(np.float32), strain, np.ones_like(strain, bool), bi, bj
    )


def test_the_classes_picture_has_no_blank_band(plate):
    """The flat plate's 3D view fills its square box's middle only: the legend sat an inch and more
    below it.  Now the figure is as tall as the scene, legend and title, 0.12 in apart."""
    fig = classes_figure(plate)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    scene = scene_extent(fig.axes[0], r)
    (title,) = fig.findobj(lambda a: isinstance(a, Text) and a.get_text() == fig.get_suptitle())
    legend, title = fig.legends[0].get_window_extent(r), title.get_window_extent(r)
    gaps = np.array([scene.y0 - legend.y1, title.y0 - scene.y1]) / fig.dpi
    assert np.all(gaps > 0.05) and np.all(gaps < 0.2), gaps


def test_the_frames_show_the_spheres_in_their_fragment_colours(plate, frames):
    """The spheres are discs of their radii in their fragment's colour; a beam is as opaque as it is
    strained, so the unstrained ones (grey in the colour map) no longer cover the spheres."""
    fig = Figure()
    ax = fig.subplots()
    lines = draw_frame(ax, plate, frames, 1)
    (discs,) = [c for c in ax.collections if isinstance(c, EllipseCollection)]
    colours, _ = fragment_colours(plate)
    order = np.argsort(plate.pos0[:, 2], kind="stable")
    np.testing.assert_allclose(discs.get_facecolors(), colours[order])
    np.testing.assert_allclose(discs.get_widths(), 2 * plate.radius[order])  # data units: the spheres' size
    alpha = np.asarray(lines.get_alpha())
    assert isinstance(lines, LineCollection) and alpha.size == frames.beam_i.size
    assert np.all(alpha[3:] == 0) and np.all(alpha[:3] > 0.4)
    np.testing.assert_allclose(beam_alpha([0.0, -0.5, 2.0], 1.0), [0.0, 0.5, 1.0])


def test_the_frames_panel_has_one_y_axis(plate, frames):
    fig = frames_figure(plate, frames, n=2)
    FigureCanvasAgg(fig).draw()
    panels = fig.axes[:2]
    assert [bool([t for t in ax.get_yticklabels() if t.get_text()]) for ax in panels] == [True, False]


def test_titles_name_the_user_s_seed_and_realisation(plate, frames):
    """A sweep realisation's seed is 19 digits derived from the sweep's seed: the titles show the
    seed the user gave and the realisation's index; a plate without an origin keeps its seed."""
    mine = dataclasses.replace(plate, origin=sweep_origin(7, 2))
    assert str(SEED) in plate.title and len(str(SEED)) > 15
    for fig in (classes_figure(mine), frames_figure(mine, frames, n=2)):
        assert "sweep seed 7, realisation 2" in fig.get_suptitle() and str(SEED) not in fig.get_suptitle()


def test_the_web_s_pictures_carry_the_origin(plate, tmp_path, monkeypatch):
    """A picture task draws the recomputed plate under the origin the page gives."""
    import fraglab.engine.figures.pictures as engine_pictures

    titles = []

    def write(kind, p, path, frames):
        titles.append(p.title)
        Path(path).write_bytes(b"")

    class Store:
        def get_result(self, spec_hash):
            return type("Stored", (), {"fragment_mass": plate.fragments.mass})()

    monkeypatch.setattr(engine_pictures, "write_picture", write)
    monkeypatch.setattr(engine_pictures, "recompute", lambda spec, frames, progress: (plate, None, None))
    args = {"spec": plate.spec.to_dict(), "animate": False, "origin": sweep_origin(7, 2)}
    pictures.make_pictures(Store(), tmp_path, args, lambda info: None)
    assert pictures.have(tmp_path, plate.spec.spec_hash(), pictures.wanted(False))
    assert titles and all("sweep seed 7, realisation 2" in t for t in titles)


def test_a_file_s_realisation_is_named_by_its_sweep_s_seed_and_index():
    """``fraglab picture`` on a sweep file: the stored spec hash is found among the sweep's
    realisations, and the plate's origin names the sweep's seed and that realisation's index;
    a ``fraglab run`` file's seed is the user's own (no origin)."""
    sweep = SweepSpec(thicknesses=(3.0,), velocities=(0.3,), realisations=3, seed=7, sample={"L": 10.0})
    point = synthetic_point(3.0, 0.3, 1, L=10)
    point.realisations["spec_hash"][0] = sweep.point_spec(3.0, 0.3, 2).spec_hash()
    spec, origin = realisation_spec({"sweep_spec": json.dumps(sweep.to_dict())}, point, 0)
    assert spec.seed == SEED and origin == "sweep seed 7, realisation 2"
    run = sweep.point_spec(3.0, 0.3, 2)
    assert realisation_spec({"spec_json": json.dumps(run.to_dict())}, point, 0) == (run, "")
