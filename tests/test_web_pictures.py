"""The point and realisation pages (service/web/realisation.py): two clicks from a finished
sweep to a realisation's pictures, made by a recomputation that the page does not wait for."""

from __future__ import annotations

import html
import re

import fraglab.engine.figures.pictures as engine_pictures
import numpy as np
from fraglab.engine.figures.pictures import recompute
from fraglab.engine.run.realisation import run_realisation
from fraglab.engine.run.sweepgrid import SweepSpec
from fraglab.service.db import TaskKind

from tests.service_helpers import run_jobs

from .test_web import make

SWEEP = SweepSpec(
    thicknesses=(3.0,),
    velocities=(0.4,),
    realisations=2,
    seed=3,
    sample={"L": 6.0},
    impact={"sound_speed": 1.5},
    control={"max_steps": 3000},
)


def finished_sweep(queue):
    view, _ = queue.submit_sweep(SWEEP, name="pictures")
    while (t := queue.claim("w1", 30, (TaskKind.REALISATION,))) is not None:
        queue.complete(t, run_realisation(SWEEP.point_spec(t.h, t.v0, t.realisation)))
    return view.id


def links(page: str, cls: str) -> list[str]:
    return [html.unescape(u) for u in re.findall(rf'<a class="{cls}" href="([^"]+)"', page)]


def picture_tasks(queue) -> list[tuple]:
    return [tuple(r) for r in queue.conn.execute("SELECT spec_hash, status FROM tasks WHERE kind = 'picture'")]


def test_sweep_to_pictures_in_two_clicks_while_the_recomputation_waits(tmp_path):
    """The page asks for a picture task and answers at once; a worker (here, when the test runs
    it) makes the pictures."""
    c, q, settings = make(tmp_path)
    sid = finished_sweep(q)
    point_url = links(c.get(f"/sweeps/{sid}").text, "point-link")[0]  # click 1
    real_url = links(c.get(point_url).text, "realisation-link")[1]  # click 2
    first = c.get(real_url)
    assert first.status_code == 200 and 'id="picture-state"' in first.text
    again = c.get(real_url)  # asked again: the same task, not a second one
    assert again.status_code == 200 and '<meta http-equiv="refresh"' in again.text
    assert picture_tasks(q) == [(SWEEP.point_spec(3.0, 0.4, 1).spec_hash(), "queued")]
    assert c.get(real_url.replace("/realisation?", "/realisation/plate?")).status_code == 404  # not made yet
    run_jobs(settings.data_dir)  # the picture (and the sweep page's summary)
    page = c.get(real_url).text
    imgs = [html.unescape(u) for u in re.findall(r'<img src="([^"]+)"', page)]
    assert [u.split("/realisation/")[1].split("?")[0] for u in imgs] == ["plate", "regions", "classes"]
    for u in imgs:
        r = c.get(u)
        assert r.status_code == 200 and r.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert picture_tasks(q) == [(SWEEP.point_spec(3.0, 0.4, 1).spec_hash(), "succeeded")]


def test_a_recomputation_that_differs_from_the_store_is_refused(tmp_path, monkeypatch):
    c, q, settings = make(tmp_path)
    sid = finished_sweep(q)

    def other_realisation(spec, frames, progress):  # a planted wrong recomputation: seed 0's fragments
        return recompute(SWEEP.point_spec(3.0, 0.4, 0), frames=frames, progress=progress)

    monkeypatch.setattr(engine_pictures, "recompute", other_realisation)
    url = f"/sweeps/{sid}/realisation?H=3&v0=0.4&k=1"
    c.get(url)
    run_jobs(settings.data_dir)
    assert [s for _, s in picture_tasks(q)] == ["failed"]  # at once: a recomputation is deterministic
    page = c.get(url).text
    assert "differ from those of the stored result" in html.unescape(page)
    assert 'data-kind="plate"' not in page
    assert [s for _, s in picture_tasks(q)] == ["failed"]  # asked again: not made again


def test_point_and_realisation_errors(tmp_path):
    c, q, _ = make(tmp_path)
    sid = finished_sweep(q)
    assert c.get(f"/sweeps/{sid}/point?H=5&v0=0.4").status_code == 404
    r = c.get(f"/sweeps/{sid}/realisation?H=3&v0=0.4&k=9")
    assert r.status_code == 404 and "realisation = 9 is out of range" in r.text
    assert c.get("/sweeps/nosuch/point?H=3&v0=0.4").status_code == 404
    assert c.get(f"/sweeps/{sid}/realisation/nosuch?H=3&v0=0.4&k=0").status_code == 404
    rows = c.get(f"/sweeps/{sid}/point?H=3&v0=0.4").text
    assert np.count_nonzero([m for m in re.findall(r'class="realisation-link"', rows)]) == 2


def test_the_breakup_in_time_on_demand(tmp_path):
    c, q, settings = make(tmp_path)
    sid = finished_sweep(q)
    url = f"/sweeps/{sid}/realisation?H=3&v0=0.4&k=0"
    c.get(url)
    run_jobs(settings.data_dir)
    page = c.get(url).text
    assert 'id="animate-link"' in page and 'data-kind="animation"' not in page
    c.get(html.unescape(re.search(r'id="animate-link" href="([^"]+)"|href="([^"]+)" id="animate-link"', page).group(2)))
    assert run_jobs(settings.data_dir) == 1
    page = c.get(url).text  # once made, the animation stays on the page
    assert re.findall(r'data-kind="(\w+)"', page) == ["plate", "regions", "classes", "frames", "animation"]
    gif = c.get(f"/sweeps/{sid}/realisation/animation?H=3&v0=0.4&k=0")
    assert gif.status_code == 200 and gif.headers["content-type"] == "image/gif" and gif.content[:6] == b"GIF89a"
