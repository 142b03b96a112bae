"""The API process never runs a kernel or a bootstrap (issue 36 step 1): with the engine's entry
points made to raise in this process, a worker process realises a sweep and makes its HDF5
export, its summary, its figures and a realisation's pictures, which the API then serves."""

from __future__ import annotations

import html
import re
import subprocess
import sys

import fraglab.engine.analysis as analysis
import fraglab.engine.analysis.critical as critical
import fraglab.engine.analysis.summary as summary
import fraglab.engine.figures.pictures as pictures
import fraglab.engine.figures.standard as standard
import fraglab.engine.io.results_io as results_io
import fraglab.engine.run.realisation as realisation
from fastapi.testclient import TestClient
from fraglab.service.app import create_app
from fraglab.service.config import Settings
from fraglab.service.queue import Queue

from .test_web_pictures import SWEEP

LOCAL = ("127.0.0.1", 40000)


def worker_process(data_dir, kinds: str) -> None:
    """Run the tasks of ``kinds`` in another process, as a worker does, until none is left."""
    code = f"from tests.service_helpers import run_jobs; run_jobs({str(data_dir)!r}, {kinds!r})"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=1200)


def test_the_workers_compute_what_the_api_serves(tmp_path, monkeypatch):
    def forbidden(*a, **k):
        raise AssertionError("the API process ran a kernel or a bootstrap")

    for module, name in [
        (realisation, "run_realisation"),
        (pictures, "recompute"),
        (analysis, "sweep_summary"),
        (summary, "sweep_summary"),
        (critical, "bootstrap_means"),
        (results_io, "write_sweep_h5"),
        (standard, "make_figure"),
    ]:
        monkeypatch.setattr(module, name, forbidden)
    settings = Settings(data_dir=tmp_path, export_wait_s=0.0)
    q = Queue(tmp_path)
    c = TestClient(create_app(settings, q), client=LOCAL)
    sid = q.submit_sweep(SWEEP)[0].id
    worker_process(tmp_path, "realisation")
    assert q.get_sweep(sid).state == "succeeded"
    api = f"/api/v1/sweeps/{sid}"
    page_url = f"/sweeps/{sid}/realisation?H=3&v0=0.4&k=1"
    assert c.get(f"{api}/results.h5").status_code == 202  # asked for: a worker writes it
    r = c.get(f"{api}/summary")
    assert r.status_code == 503 and "being computed" in r.json()["message"] and r.headers["retry-after"] == "2"
    assert 'id="analysis-pending"' in c.get(f"/sweeps/{sid}").text
    assert "being made" in c.get(page_url).text
    worker_process(tmp_path, "export,summary,picture")
    r = c.get(f"{api}/results.h5")
    assert r.status_code == 200 and r.headers["content-type"] == "application/x-hdf5"
    body = c.get(f"{api}/summary").json()
    assert [p["realisations"] for p in body["summary"]["points"]] == [2]
    assert "<M2/M1> [m_p]" in html.unescape(c.get(f"/sweeps/{sid}").text)
    figures = re.findall(r'<img src="([^"]+)"', html.unescape(c.get(f"/sweeps/{sid}").text))
    assert len(figures) == 4  # moments, and massdist, subsets and collapse at H = 3
    r = c.get(figures[0])
    assert r.status_code == 503 and "being drawn" in r.json()["message"] and r.headers["retry-after"] == "2"
    worker_process(tmp_path, "figure")
    assert c.get(figures[0]).content[:8] == b"\x89PNG\r\n\x1a\n"  # drawn by the worker
    imgs = [html.unescape(u) for u in re.findall(r'<img src="([^"]+)"', c.get(page_url).text)]
    assert len(imgs) == 3 and all(c.get(u).content[:8] == b"\x89PNG\r\n\x1a\n" for u in imgs)
