"""Pictures of the fragments (engine/pictures): the data drawn is the run's fragments."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest
from fraglab.cli.main import main
from fraglab.engine.figures.pictures import (
    NotTheStoredResult,
    check_same,
    draw_classes,
    draw_plate,
    draw_regions,
    plate_from_labels,
    recompute,
    stored_plate,
    write_pictures,
)
from fraglab.engine.figures.pictures.draw import LARGE, default_ranges, largest_of_classes
from fraglab.engine.figures.pictures.views import DISTINCT, box_edges, fragment_colours
from fraglab.engine.figures.style import CLASS_COLOURS
from fraglab.engine.io.results_io import read_fragment_labels
from fraglab.engine.model.fragments import identify
from fraglab.engine.run.realisation import run_realisation
from fraglab.engine.run.results_file import write_results
from fraglab.engine.spec import RealisationSpec
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure

SPEC = {
    "sample": {"L": 8.0, "H": 3.0},
    "impact": {"v0": 0.4, "sound_speed": 1.5},
    "control": {"max_steps": 3000},
    "seed": 2,
}


@pytest.fixture(scope="module")
def run():
    """The fragments identified independently (fragments.identify on the final beams of a
    plain run_realisation) and the pictures' recomputation with frames."""
    spec = RealisationSpec.from_dict(SPEC)
    final = {}

    def snap(sim, pos0, last):
        if last:
            final.update(
                pos0=pos0.copy(), mass=sim.p.mass.copy(), i=sim.b.i.copy(), j=sim.b.j.copy(), intact=sim.b.intact.copy()
            )

    result = run_realisation(spec, snapshot=snap, snapshot_every=10**9)
    frags = identify(final["pos0"], final["mass"], final["i"], final["j"], final["intact"])
    plate, again, frames = recompute(spec, frames=True)
    return {"spec": spec, "result": result, "frags": frags, "plate": plate, "again": again, "frames": frames}


def test_labels_drawn_are_identify_of_the_run(run):
    plate, frags = run["plate"], run["frags"]
    assert run["frags"].n > 3, "the planted run must break into several fragments"
    np.testing.assert_array_equal(plate.labels, frags.labels)
    np.testing.assert_array_equal(plate.fragments.mass, run["result"].fragment_mass)
    np.testing.assert_allclose(run["frames"].pos[0], plate.pos0, atol=1e-5)  # frame 0 (float32) is t = 0
    fig = Figure()
    colours = draw_plate(fig.add_subplot(), plate, "top")
    # spheres of one identified fragment share one colour; the largest fragments get the distinct
    # colours in order of mass (label 0 is the heaviest)
    for k in range(frags.n):
        members = colours[frags.labels == k]
        assert (members == members[0]).all()
    _, distinct = fragment_colours(plate)
    assert distinct == [k for k in range(min(len(DISTINCT), frags.n)) if frags.size[k] >= 2]
    for k in distinct:
        np.testing.assert_allclose(colours[frags.labels == k][0], to_rgba(DISTINCT[k]))
    drawn = fig.axes[0].collections[0]
    assert len(drawn.get_offsets()) == plate.pos0.shape[0]  # every sphere is drawn once


def test_recomputation_is_the_stored_result(run):
    assert run["again"].spec_hash == run["result"].spec_hash
    np.testing.assert_array_equal(run["again"].fragment_mass, run["result"].fragment_mass)
    np.testing.assert_array_equal(run["again"].break_beam, run["result"].break_beam)


def test_stored_labels_equal_the_recomputation(run, tmp_path):
    """A file that kept the labels and one that did not give the same plate."""
    spec, result, plate = run["spec"], run["result"], run["plate"]
    attrs = {"kind": "realisation", "spec_json": json.dumps(spec.to_dict(), sort_keys=True)}
    kept = write_results(tmp_path / "kept.h5", [(3.0, 0.4, [result])], attrs, labels={result.spec_hash: plate.labels})
    bare = write_results(tmp_path / "bare.h5", [(3.0, 0.4, [result])], attrs)
    stored = read_fragment_labels(kept, 0, 0)
    np.testing.assert_array_equal(stored, plate.labels)
    assert read_fragment_labels(bare, 0, 0) is None
    from_file, _ = stored_plate(kept, 3.0, 0.4, 0)
    recomputed, _ = stored_plate(bare, 3.0, 0.4, 0)
    np.testing.assert_array_equal(from_file.labels, recomputed.labels)
    np.testing.assert_array_equal(from_file.fragments.bbox, run["frags"].bbox)
    np.testing.assert_array_equal(from_file.fragments.cls, run["frags"].cls)


def test_labels_of_another_realisation_are_refused(run):
    plate = run["plate"]
    with pytest.raises(ValueError, match="another realisation"):
        plate_from_labels(run["spec"], plate.labels[:-1])
    with pytest.raises(NotTheStoredResult):
        check_same(plate, plate.fragments.mass[:-1], "a planted shorter result")
    shuffled = np.roll(plate.labels, 1)  # other labels: other fragment masses
    with pytest.raises(NotTheStoredResult):
        check_same(plate_from_labels(run["spec"], shuffled), run["result"].fragment_mass, "the run")


def test_regions_colour_each_sphere_by_its_fragments_mass_range(run):
    plate = run["plate"]
    fig = Figure()
    a, b = fig.subplots(1, 2)
    ranges = [(0.0, 0.05, "light"), (0.05, 1.0 + 1e-12, "heavy")]
    sphere_range = draw_regions(a, b, plate, ranges=ranges, region_radii=(3.0, 6.0))
    mu = plate.fragments.mass[plate.labels] / plate.mass.sum()  # each sphere's fragment's m/M_tot
    np.testing.assert_array_equal(sphere_range, np.where(mu < 0.05, 0, 1))
    circles = [p for p in b.patches if type(p).__name__ == "Circle"]
    assert sorted(c.get_radius() for c in circles) == [3.0, 6.0]
    np.testing.assert_allclose(circles[0].center, plate.site[:2])


def test_default_ranges_start_at_one_sphere():
    pf = 1 / 400
    r = default_ranges(pf)
    assert r[0][:2] == (0.5 * pf, 1.5 * pf) and r[1][:2] == (1.5 * pf, 10.5 * pf)
    assert all(hi > lo for lo, hi, _ in r)
    assert [lo for lo, _, _ in r[1:]] == [hi for _, hi, _ in r[:-1]]  # contiguous
    assert [lab for *_, lab in r][2:] == ["11 spheres to 10 % of M_tot", "over 10 % of M_tot"]  # 1 % < 11 spheres
    assert [lab for *_, lab in default_ranges(1 / 4000)][2:] == [
        "11 spheres to 1 % of M_tot",
        "1 % to 10 % of M_tot",
        "over 10 % of M_tot",
    ]


def test_classes_highlight_the_largest_of_each_class(run):
    plate = run["plate"]
    fig = Figure()
    colours = draw_classes(fig.add_subplot(projection="3d"), plate)
    big = largest_of_classes(plate)
    cls = plate.fragments.cls
    for name, k in big.items():
        assert k == int(np.flatnonzero(cls == ("bulk", "surface", "spanning").index(name))[0])
        mine = colours[plate.labels == k]
        np.testing.assert_allclose(mine[:, :3], np.tile(to_rgba(CLASS_COLOURS[name])[:3], (len(mine), 1)))
        large = plate.fragments.size[k] > LARGE * plate.labels.size
        assert (colours[plate.labels == k][:, 3] == (0.1 if large else 1.0)).all()
    others = ~np.isin(plate.labels, list(big.values()))
    assert (colours[others][:, :3] == 0.8).all() and (colours[others][:, 3] < 0.2).all()


def test_box_edges_are_the_twelve_edges_of_the_box():
    e = box_edges((0, 1, 0, 2, 0, 3))
    assert e.shape == (12, 2, 3)
    lengths = sorted(np.linalg.norm(e[:, 1] - e[:, 0], axis=1))
    assert lengths == [1.0] * 4 + [2.0] * 4 + [3.0] * 4


def test_write_pictures_with_animation(run, tmp_path):
    paths = write_pictures(tmp_path, run["plate"], run["frames"])
    assert set(paths) == {"plate", "regions", "classes", "animation", "frames"}
    from PIL import Image

    with Image.open(paths["animation"]) as gif:
        assert gif.n_frames == run["frames"].t.size
    for k in ("plate", "regions", "classes", "frames"):
        with Image.open(paths[k]) as png:
            assert png.format == "PNG" and png.size[0] > 500


def test_frames_strain_is_the_beams_axial_strain(run):
    fr = run["frames"]
    k = fr.t.size // 2
    l = np.linalg.norm(fr.pos[k][fr.beam_j] - fr.pos[k][fr.beam_i], axis=1)
    l0 = np.linalg.norm(fr.pos[0][fr.beam_j] - fr.pos[0][fr.beam_i], axis=1)
    np.testing.assert_allclose(fr.strain[k], l / l0 - 1.0, atol=1e-5)  # float32 frames, beams straight at t = 0
    assert fr.intact[0].all() and not fr.intact[-1].all()


def _call(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as e:
            rc = e.code
    return rc, out.getvalue(), err.getvalue()


def test_cli_run_pictures_and_picture(run, tmp_path):
    h5, pics = tmp_path / "r.h5", tmp_path / "pics"
    rc, out, err = _call(
        [
            "run",
            "--L",
            "8",
            "--H",
            "3",
            "--v0",
            "0.4",
            "--sound-speed",
            "1.5",
            "--seed",
            "2",
            "--max-steps",
            "3000",
            "--json",
            "--out",
            str(h5),
            "--pictures",
            str(pics),
        ]
    )
    assert rc == 0, err
    assert set(json.loads(out)["pictures"]) == {"plate", "regions", "classes"}
    np.testing.assert_array_equal(read_fragment_labels(h5, 0, 0), run["frags"].labels)
    rc, out, err = _call(["picture", str(h5), "--point", "3,0.4", "--kind", "classes", "-o", str(tmp_path / "c.png")])
    assert rc == 0, err
    assert (tmp_path / "c.png").stat().st_size > 0
    rc, out, err = _call(
        ["picture", str(h5), "--point", "3,0.4", "--kind", "regions", "--pooled", "-o", str(tmp_path / "r.png")]
    )
    assert rc == 0 and out.strip().endswith("r.png"), err
    rc, _, err = _call(["picture", str(h5), "--point", "5,0.4", "-o", str(tmp_path / "x.png")])
    assert rc == 2 and "H = 5" in err and "3,0.4" in err
    rc, _, err = _call(["picture", str(h5), "--point", "3,0.4", "--realisation", "4", "-o", str(tmp_path / "x.png")])
    assert rc == 2 and "realisation = 4" in err
    rc, _, err = _call(["picture", str(h5), "--point", "3", "-o", str(tmp_path / "x.png")])
    assert rc == 2 and "--point" in err


def test_python_api_pictures_example_runs(tmp_path, monkeypatch):
    """The pictures block of docs/python-api.md runs as written."""
    from pathlib import Path

    from .test_python_api import code_blocks

    doc = (Path(__file__).resolve().parents[1] / "docs" / "python-api.md").read_text(encoding="utf-8")
    block = next(b for b in code_blocks(doc) if "draw_regions" in b)
    import matplotlib

    matplotlib.use("Agg")
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)
    exec(compile(block, "python-api.md", "exec"), {})
    made = {p.name for p in tmp_path.glob("*/*")}
    assert {"plate_and_regions.png", "breakup.gif", "plate.png", "regions.png", "classes.png"} <= made
