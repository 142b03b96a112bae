"""One rule for v_c on every surface (issue 38 item 2): where the maximum of <M2/M1> lies at the
edge of the v0 grid there is no v_c, a reason, and no line: the summary (what the API serves
and ``fraglab analyze --json`` prints), the CLI table, the web page, the figures and the report.
Synthetic points whose <M2/M1> rises over the whole grid stand in for a sweep below v_c."""

from __future__ import annotations

import dataclasses
import html
import json
import re

import matplotlib
import numpy as np
import pytest
from fraglab.cli.analysis_cmd import format_table
from fraglab.engine.analysis import sweep_summary
from fraglab.engine.analysis.options import AnalysisOptions
from fraglab.engine.analysis.synthetic import synthetic_point
from fraglab.engine.figures import plots
from fraglab.engine.figures.standard import make_figure
from fraglab.engine.report.build import compute_items
from fraglab.engine.report.figures import fig_critical
from fraglab.engine.report.tables import md_critical, md_predictions
from fraglab.engine.run.sweepgrid import SweepSpec
from fraglab.service.auth import read_token
from fraglab.service.db import TaskKind
from fraglab.service.web.figures import alt_text

from tests.service_helpers import drawn, job_worker, synthetic_result
from tests.test_web import make

V0S = (0.05, 0.08, 0.11)  # all below the planted v_c = 0.2 c: <M2/M1> rises to the last v0
EDGE = "the maximum of <M2/M1> is at the highest v0 of the grid (0.11 c): not a peak"


def _texts(fig) -> list[str]:
    return [t.get_text() for t in fig.findobj(matplotlib.text.Text) if t.get_text()]


def _vertical_lines(fig) -> list:
    """The axvline-s of a figure: lines at one x from the bottom to the top of their Axes."""
    return [
        ln
        for ax in fig.axes
        for ln in ax.lines
        if len(ln.get_xdata()) == 2 and ln.get_xdata()[0] == ln.get_xdata()[1] and list(ln.get_ydata()) == [0, 1]
    ]


@pytest.fixture(scope="module")
def edge():
    pts = [synthetic_point(3, v, 3, L=10, seed=k) for k, v in enumerate(V0S)]
    summ = sweep_summary(pts, AnalysisOptions(n_boot=20, collapse_boot=0, n_gof=0, classes=False, regions=None))
    return pts, summ


def test_the_summary_places_no_v_c_and_says_why(edge):
    _, summ = edge
    (t,) = summ["thickness"]
    assert t["v_c"] is None and not t["interior"] and EDGE in t["v_c_reason"]
    assert t["v_c_err"] is None and t["v_c_err_stat"] is None and t["v_c_err_grid"] is None  # was "± 2.8e-17"
    assert "tau_verdict_at_v_c" not in t
    (vel,) = summ["velocity_collapse"]
    assert vel["classes"] == {} and vel["reason"].startswith("no v_c is placed (" + EDGE)
    json.dumps(summ, allow_nan=False)


def test_the_cli_table_states_no_v_c(edge):
    _, summ = edge
    line = next(ln for ln in format_table(summ, {}).splitlines() if ln.startswith("  H = 3: v_c"))
    assert "v_c = - c" in line and f"(v_c not placed: {EDGE} (extend the v0 range up))" in line


def test_the_figures_draw_no_v_c(edge):
    pts, _ = edge
    moments = make_figure("moments", pts)
    assert not _vertical_lines(moments)
    assert any(f"no v_c at H = 3: {EDGE}" in t.replace("\n", " ") for t in _texts(moments))
    assert "dotted" not in moments.axes[0].get_title()
    for kind in ("subsets", "regions"):
        assert not any("≈ v_c" in t for t in _texts(make_figure(kind, pts))), kind
    assert plots.subset_points(pts)[1] == [pts[0], pts[-1]]
    collapse = make_figure("collapse", pts)
    assert sum("no v_c is placed" in t.replace("\n", " ") for t in _texts(collapse)) == 4


def test_the_report_states_no_v_c(edge, tmp_path):
    pts, summ = edge

    class Pooled:  # what compute_items reads of the pooling (engine.report.pooling.Pooled)
        points, files, duplicates_by_file = pts, [], {}

    items = compute_items(Pooled, summ)
    table = md_critical(items["1"])
    assert f"no v_c: {EDGE}" in table and "| 3 | 3 | not determined |" in table
    row = next(r for r in items["8"]["rows"] if r["quantity"] == "v_c / c")
    assert row["value"] is None and EDGE in row["note"]
    assert f"| v_c / c | 3 | not determined | {EDGE}" in md_predictions(items["8"])
    fig_critical(pts, items["1"], tmp_path)
    assert (tmp_path / "critical_velocity.png").exists()


def test_the_web_alt_text_names_no_v_c(edge):
    _, summ = edge
    alt = alt_text("moments", None, [3.0], list(V0S), summ["thickness"])
    assert "v_c =" not in alt


def _rising(result, v0: float):
    """A synthetic result whose second largest fragment grows with v0: <M2/M1> rises over the grid."""
    m = np.array([10.0, 1.0 + 20.0 * v0, 1.0, 1.0])
    return dataclasses.replace(result, fragment_mass=m, total_mass=float(m.sum()))


def _below_v_c(tmp_path):
    """A service whose one sweep (6 results) has <M2/M1> rising over its v0 grid."""
    c, q, settings = make(tmp_path)
    spec = SweepSpec(thicknesses=(3.0,), velocities=(0.1, 0.2, 0.5), realisations=2, seed=1, sample={"L": 6.0})
    view, _ = q.submit_sweep(spec, name="below v_c")
    while (t := q.claim("w1", 30, (TaskKind.REALISATION,))) is not None:
        q.complete(t, _rising(synthetic_result(t.spec_hash, seed=t.id, n_fragments=4), t.v0))
    return c, view, settings, {"Authorization": f"Bearer {read_token(settings.data_dir)}"}


def test_api_and_web_page_state_no_v_c(tmp_path):
    """The API's JSON has ``v_c: null`` with the reason (it said ``v_c: 0.5``); the web page says
    "no v_c" with the reason, where it showed "v_c = 0.2 ± 0 c ... (not a peak)"."""
    c, view, settings, auth = _below_v_c(tmp_path)
    with job_worker(settings.data_dir):
        body = c.get(f"/api/v1/sweeps/{view.id}/summary", headers=auth).json()
    (t,) = body["summary"]["thickness"]
    reason = "the maximum of <M2/M1> is at the highest v0 of the grid (0.5 c): not a peak (extend the v0 range up)"
    assert t["v_c"] is None and t["v_c_err"] is None and t["v_c_reason"] == reason
    page = html.unescape(c.get(f"/sweeps/{view.id}?fragment=results").text)
    item = re.search(r"<li>H = 3: (.*?)</li>", page).group(1)
    assert item.startswith(f"no v_c: {reason}; highest <M2/M1> = ") and "v_c =" not in item


def test_what_older_code_cached_is_not_served(tmp_path):
    """The summary and the figures are cached per result count: a store upgraded in place served
    the old code's ``v_c: 0.5`` and its dotted line until the next result.  The caches are keyed by
    the digest of the code that made them too."""
    c, view, settings, auth = _below_v_c(tmp_path)
    exports = settings.data_dir / "exports"
    (exports / "figures").mkdir(parents=True, exist_ok=True)
    (exports / f"{view.id}-6.summary.json").write_text(json.dumps({"thickness": [{"H": 3.0, "v_c": 0.5}]}))
    (exports / "figures" / f"{view.id}-6-moments.png").write_bytes(b"\x89PNG\r\n\x1a\nold code's figure")
    with job_worker(settings.data_dir):
        (t,) = c.get(f"/api/v1/sweeps/{view.id}/summary", headers=auth).json()["summary"]["thickness"]
    assert t["v_c"] is None and t["v_c_reason"]
    png = drawn(c, f"/sweeps/{view.id}/figures/moments.png", settings.data_dir).content
    assert b"old code" not in png
