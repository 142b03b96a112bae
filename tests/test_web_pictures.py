"""The point and realisation pages (service/web/realisation.py): two clicks from a finished
sweep to a realisation's pictures, made by a recomputation that the page does not wait for."""

from __future__ import annotations

import html
import re
import threading

import numpy as np
from fraglab.engine.figures.pictures import recompute
from fraglab.engine.run.realisation import run_realisation
from fraglab.engine.run.sweepgrid import SweepSpec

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
    while (t := queue.claim("w1", 30)) is not None:
        queue.complete(t, run_realisation(SWEEP.point_spec(t.h, t.v0, t.realisation)))
    return view.id


def links(page: str, cls: str) -> list[str]:
    return [html.unescape(u) for u in re.findall(rf'<a class="{cls}" href="([^"]+)"', page)]


def test_sweep_to_pictures_in_two_clicks_while_the_recomputation_runs(tmp_path):
    c, q, settings = make(tmp_path)
    sid = finished_sweep(q)
    gate, calls = threading.Event(), []

    def held_recompute(spec, frames, progress):
        calls.append(spec.spec_hash())
        progress({"step": 7, "n_broken": 3})
        assert gate.wait(60), "the test never opened the gate"
        return recompute(spec, frames=frames, progress=progress)

    jobs = c.app.state.picture_jobs
    jobs.runner = held_recompute
    point_url = links(c.get(f"/sweeps/{sid}").text, "point-link")[0]  # click 1
    real_url = links(c.get(point_url).text, "realisation-link")[1]  # click 2
    first = c.get(real_url)
    assert first.status_code == 200 and 'id="picture-state"' in first.text
    job = next(iter(jobs.jobs.values()))
    assert job.state in ("queued", "running")  # the page answered while the job waits at the gate
    again = c.get(real_url)  # asked again: the same job, not a second one
    assert again.status_code == 200 and '<meta http-equiv="refresh"' in again.text
    assert len(jobs.jobs) == 1
    assert c.get(real_url.replace("/realisation?", "/realisation/plate?")).status_code == 404  # not made yet
    gate.set()
    assert job.done.wait(120) and job.state == "done", job.error
    page = c.get(real_url).text
    imgs = [html.unescape(u) for u in re.findall(r'<img src="([^"]+)"', page)]
    assert [u.split("/realisation/")[1].split("?")[0] for u in imgs] == ["plate", "regions", "classes"]
    for u in imgs:
        r = c.get(u)
        assert r.status_code == 200 and r.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert calls == [SWEEP.point_spec(3.0, 0.4, 1).spec_hash()]


def test_a_recomputation_that_differs_from_the_store_is_refused(tmp_path):
    c, q, _ = make(tmp_path)
    sid = finished_sweep(q)
    jobs = c.app.state.picture_jobs

    def other_realisation(spec, frames, progress):  # a planted wrong recomputation: seed 0's fragments
        return recompute(SWEEP.point_spec(3.0, 0.4, 0), frames=frames, progress=progress)

    jobs.runner = other_realisation
    url = f"/sweeps/{sid}/realisation?H=3&v0=0.4&k=1"
    c.get(url)
    job = next(iter(jobs.jobs.values()))
    assert job.done.wait(120) and job.state == "failed"
    page = c.get(url).text
    assert "differ from those of the stored result" in html.unescape(page)
    assert 'data-kind="plate"' not in page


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
    c, q, _ = make(tmp_path)
    sid = finished_sweep(q)
    jobs = c.app.state.picture_jobs
    url = f"/sweeps/{sid}/realisation?H=3&v0=0.4&k=0"
    c.get(url)
    next(iter(jobs.jobs.values())).done.wait(120)
    page = c.get(url).text
    assert 'id="animate-link"' in page and 'data-kind="animation"' not in page
    c.get(html.unescape(re.search(r'id="animate-link" href="([^"]+)"|href="([^"]+)" id="animate-link"', page).group(2)))
    job = next(iter(jobs.jobs.values()))
    assert job.animate and job.done.wait(180) and job.state == "done", job.error
    page = c.get(url).text  # once made, the animation stays on the page
    assert re.findall(r'data-kind="(\w+)"', page) == ["plate", "regions", "classes", "frames", "animation"]
    gif = c.get(f"/sweeps/{sid}/realisation/animation?H=3&v0=0.4&k=0")
    assert gif.status_code == 200 and gif.headers["content-type"] == "image/gif" and gif.content[:6] == b"GIF89a"
