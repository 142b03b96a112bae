"""The web pages (service/web) in-process: read auth, login cookie, CSRF, the submit form's
messages, state filter/search/paging, and the figure cache.  The real browser tests are in
tests/test_web_browser.py."""

from __future__ import annotations

import html
import itertools
import re
import sqlite3

from fastapi.testclient import TestClient
from fraglab.engine.run.sweepgrid import SweepSpec
from fraglab.engine.version import source_digest
from fraglab.service import figures
from fraglab.service.app import create_app
from fraglab.service.auth import read_token
from fraglab.service.config import Settings
from fraglab.service.data.states import SWEEP_STATE_SQL, sweep_state
from fraglab.service.db import TaskKind
from fraglab.service.queue import Queue
from fraglab.service.web.helpers import safe_next

from tests.service_helpers import JOB_WAIT_S, drawn, run_jobs, synthetic_result

LOCAL = ("127.0.0.1", 50000)


def make(tmp_path, read_auth="loopback", base_url="http://127.0.0.1", client=LOCAL):
    settings = Settings(
        data_dir=tmp_path / "data", bind_host="127.0.0.1", read_auth=read_auth, export_wait_s=JOB_WAIT_S
    )
    queue = Queue(settings.data_dir)
    app = create_app(settings, queue)
    return TestClient(app, base_url=base_url, client=client, follow_redirects=False), queue, settings


def tiny(queue, name="demo", seed=1, Hs=(3.0,), r=2):
    view, _ = queue.submit_sweep(
        SweepSpec(thicknesses=Hs, velocities=(0.1, 0.2), realisations=r, seed=seed, sample={"L": 6.0}), name=name
    )
    return view.id


def finish(queue, n, seed0=0):
    for i in range(n):
        t = queue.claim("w1", 30, (TaskKind.REALISATION,))
        assert t is not None
        queue.complete(t, synthetic_result(t.spec_hash, seed=seed0 + i, n_fragments=6))


def csrf_of(page: str) -> str:
    return html.unescape(re.search(r'name="csrf" value="([^"]+)"', page).group(1))


def login(c, settings):
    tok = read_token(settings.data_dir)
    r = c.post("/login", data={"csrf": csrf_of(c.get("/login").text), "token": tok, "next": "/submit"})
    assert r.status_code == 303 and r.headers["location"] == "/submit"
    return tok, r


def test_state_sql_matches_sweep_state():
    conn = sqlite3.connect(":memory:")
    conn.row_factory = sqlite3.Row
    cols = ["n_queued", "n_running", "n_succeeded", "n_failed", "n_cancelled", "cancel_requested"]
    conn.execute(f"CREATE TABLE sweeps ({', '.join(cols)})")
    conn.executemany(
        f"INSERT INTO sweeps VALUES ({', '.join('?' * len(cols))})", itertools.product((0, 1), repeat=len(cols))
    )
    rows = conn.execute("SELECT rowid, * FROM sweeps").fetchall()
    for state, sql in SWEEP_STATE_SQL.items():
        got = {r[0] for r in conn.execute(f"SELECT rowid FROM sweeps WHERE {sql}")}
        assert got == {r["rowid"] for r in rows if sweep_state(r) == state}, state


def test_pages_render_on_loopback_without_login(tmp_path):
    c, q, _ = make(tmp_path)
    sid = tiny(q)
    for path in ("/", f"/sweeps/{sid}", "/workers", "/submit", "/login"):
        r = c.get(path)
        assert r.status_code == 200, path
        assert r.headers["content-type"].startswith("text/html")
        assert "script-src 'self'" in r.headers["content-security-policy"]
        assert "<script>" not in r.text  # no inline script (CSP)
    assert sid in c.get("/").text
    assert c.get("/sweeps/nosuch").status_code == 404
    r = c.get("/static/live.js")
    assert r.status_code == 200 and "data-live" in r.text


def test_reads_follow_read_auth(tmp_path):
    c, q, settings = make(tmp_path, read_auth="none")
    sid = tiny(q)
    r = c.get(f"/sweeps/{sid}")
    assert r.status_code == 401 and 'name="token"' in r.text  # the login form
    assert c.get(f"/sweeps/{sid}/figures/moments.png").status_code == 401
    login(c, settings)
    assert c.get(f"/sweeps/{sid}").status_code == 200
    assert c.get(f"/api/v1/sweeps/{sid}").status_code == 200  # the cookie is a read credential


def test_reads_from_another_address_need_login(tmp_path):
    c, q, settings = make(tmp_path, client=("10.1.2.3", 4000))
    tiny(q)
    assert c.get("/").status_code == 401
    login(c, settings)
    assert c.get("/").status_code == 200


def test_login_cookie_flags_and_wrong_token(tmp_path):
    c, q, settings = make(tmp_path)
    r = c.post("/login", data={"csrf": csrf_of(c.get("/login").text), "token": "wrong", "next": "/"})
    assert r.status_code == 401 and "Wrong token" in r.text
    _, r = login(c, settings)
    cookie = r.headers["set-cookie"]
    assert (
        "fraglab_token=" in cookie
        and "HttpOnly" in cookie
        and "SameSite=strict" in cookie.replace("SameSite=Strict", "SameSite=strict")
    )
    assert "Secure" not in cookie
    # over TLS the cookie is Secure
    c2, _, s2 = make(tmp_path / "tls", base_url="https://127.0.0.1")
    _, r2 = login(c2, s2)
    assert "Secure" in r2.headers["set-cookie"]
    # next= never leads to another site
    r3 = c.post(
        "/login",
        data={
            "csrf": csrf_of(c.get("/login").text),
            "token": read_token(settings.data_dir),
            "next": "//evil.example/x",
        },
    )
    assert r3.headers["location"] == "/"


def test_cancel_needs_login_and_csrf(tmp_path):
    c, q, settings = make(tmp_path)
    sid = tiny(q)
    page = c.get(f"/sweeps/{sid}").text
    token = csrf_of(page)
    r = c.post(f"/sweeps/{sid}/cancel", data={"csrf": token})
    assert r.status_code == 401 and "needs the write token" in r.text
    assert q.get_sweep(sid).state == "queued"
    tok, _ = login(c, settings)
    assert c.post(f"/sweeps/{sid}/cancel", data={}).status_code == 403  # no CSRF token
    assert c.post(f"/sweeps/{sid}/cancel", data={"csrf": "0" * 64}).status_code == 403  # a wrong one
    r = c.post(f"/sweeps/{sid}/cancel", data={"csrf": token}, headers={"Origin": "http://evil.example"})
    assert r.status_code == 403 and "another origin" in r.text
    r = c.post(f"/sweeps/{sid}/cancel", data={"csrf": token}, headers={"Sec-Fetch-Site": "cross-site"})
    assert r.status_code == 403
    assert q.get_sweep(sid).state == "queued"
    r = c.post(f"/sweeps/{sid}/cancel", data={"csrf": token}, headers={"Origin": "http://127.0.0.1"})
    assert r.status_code == 303 and q.get_sweep(sid).state == "cancelled"
    # the API itself never takes the cookie for a write
    r = c.post(f"/api/v1/sweeps/{sid}/cancel")
    assert r.status_code == 401


def test_submit_form_uses_the_api_rules_and_messages(tmp_path):
    c, q, settings = make(tmp_path)
    tok, _ = login(c, settings)
    token = csrf_of(c.get("/submit").text)
    form = {"csrf": token, "H": "-3", "v0": "0.1:0.3:3", "realisations": "2", "L": "6", "seed": "4"}
    r = c.post("/submit", data=form)
    api = c.post(
        "/api/v1/sweeps",
        headers={"Authorization": f"Bearer {tok}"},
        json={"thicknesses": [-3.0], "velocities": [0.1, 0.2, 0.3], "realisations": 2, "seed": 4, "sample": {"L": 6.0}},
    )
    assert r.status_code == 422 == api.status_code
    # the same rule; the form names the value typed where the API names the list index
    assert api.json()["message"].startswith("thicknesses.0: ")
    assert html.escape("H = -3: " + api.json()["message"].split(": ", 1)[1], quote=False) in r.text
    assert 'value="-3"' in r.text  # the form keeps what was typed
    cases = [
        ({"H": "3 3"}, {"thicknesses": [3.0, 3.0]}),  # repeated value
        ({"H": "40"}, {"thicknesses": [40.0]}),  # above L: the SpecError path
        ({"realisations": "two"}, {"realisations": "two"}),
        ({"v0": "9"}, {"velocities": [9.0]}),
    ]
    base = {"thicknesses": [3.0], "velocities": [0.2], "realisations": 1, "sample": {"L": 6.0}}
    for change, api_change in cases:
        f = {"csrf": token, "H": "3", "v0": "0.2", "realisations": "1", "L": "6", **change}
        r = c.post("/submit", data=f)
        a = c.post("/api/v1/sweeps", headers={"Authorization": f"Bearer {tok}"}, json={**base, **api_change})
        assert r.status_code == a.status_code == 422, change
        msg = a.json()["message"]
        if msg.startswith(("thicknesses.", "velocities.")):  # an entry of a list: named by its value
            label = {"thicknesses": "H", "velocities": "v0"}[msg.split(".", 1)[0]]
            value = next(iter(change.values())).split()[-1]
            msg = f"{label} = {value}: " + msg.split(": ", 1)[1]
        assert html.escape(msg, quote=False) in r.text, (change, msg)
    r = c.post("/submit", data={"csrf": token, "H": "1:2:0", "v0": "0.2", "realisations": "1"})
    assert r.status_code == 422 and "is not valid" in r.text
    r = c.post("/submit", data={"csrf": token, "H": "3", "v0": "0.2", "realisations": "1", "set": "L=6"})
    assert r.status_code == 422 and "SECTION.KEY=VALUE" in r.text
    r = c.post(
        "/submit",
        data={
            "csrf": token,
            "name": "from the form",
            "H": "3",
            "v0": "0.2,0.3",
            "realisations": "2",
            "L": "6",
            "set": "impact.sound_speed=1.5\n",
        },
    )
    assert r.status_code == 303
    sid = r.headers["location"].rsplit("/", 1)[1]
    v = q.get_sweep(sid)
    assert v.name == "from the form" and v.n_tasks == 4 and v.spec["impact"] == {"sound_speed": 1.5}


def test_submit_needs_login(tmp_path):
    """Logged out, a submission without the token (or with a wrong one) is refused and the
    form comes back with what was typed; with the token in the form's own field it is
    accepted and logs in (issue 23, item 9)."""
    c, q, settings = make(tmp_path)
    token = csrf_of(c.get("/submit").text)
    typed = {"csrf": token, "name": "typed", "H": "3", "v0": "0.2,0.3", "realisations": "1", "L": "6"}
    for extra in ({}, {"token": "not-the-token"}):
        r = c.post("/submit", data={**typed, **extra})
        assert r.status_code == 401 and not q.list_sweeps()
        assert 'value="typed"' in r.text and 'value="0.2,0.3"' in r.text and 'name="token"' in r.text
    r = c.post("/submit", data={**typed, "token": read_token(settings.data_dir)})
    assert r.status_code == 303 and len(q.list_sweeps()) == 1
    assert "fraglab_token" in r.headers.get("set-cookie", "")
    assert 'name="token"' not in c.get("/submit").text  # now logged in


def test_favicon(tmp_path):
    c, _, _ = make(tmp_path)
    r = c.get("/favicon.ico")
    assert r.status_code == 301 and r.headers["location"] == "/static/favicon.svg"
    assert c.get("/static/favicon.svg").text.startswith("<svg")
    assert 'rel="icon"' in c.get("/submit").text


def test_list_filter_search_and_paging(tmp_path):
    c, q, _ = make(tmp_path)
    ids = [tiny(q, name=f"plate {i}", seed=i) for i in range(30)]
    q.cancel_sweep(ids[0])
    text = c.get("/").text
    assert "30 sweeps, page 1 of 2" in text and ids[-1] in text and ids[0] not in text
    assert ids[0] in c.get("/?page=2").text
    r = c.get("/?state=cancelled").text
    assert "1 sweep." in r and ids[0] in r
    r = c.get("/?q=plate 1").text  # plate 1, plate 10..19
    assert "11 sweeps" in r
    assert "0 sweeps" in c.get("/?q=100%25").text  # % is literal
    rows = c.get("/?fragment=rows").text
    assert rows.lstrip().startswith("<tr") and "<html" not in rows
    assert "unknown state" in c.get("/?state=bogus").text


def test_figures_cached_until_the_result_count_changes(tmp_path):
    c, q, settings = make(tmp_path)
    sid = tiny(q, Hs=(3.0, 5.0))
    assert c.get(f"/sweeps/{sid}/figures/moments.png").status_code == 404  # no result yet
    finish(q, 4)
    assert 'id="analysis-pending"' in c.get(f"/sweeps/{sid}").text  # a worker computes the summary
    assert run_jobs(settings.data_dir) == 1
    page = c.get(f"/sweeps/{sid}").text
    imgs = re.findall(r'<img src="([^"]+)" alt="([^"]+)"', page)
    assert {html.unescape(u).split("/figures/")[1].split(".png")[0] for u, _ in imgs} == set(figures.KINDS)
    assert all(len(alt) > 40 for _, alt in imgs)
    url = html.unescape(imgs[0][0])
    r = c.get(url)
    assert r.status_code == 503  # the API draws nothing: the page asked a worker for each figure
    assert c.get(url).status_code == 503
    n_figures = 1 + 3  # moments, and three at the one thickness with results
    assert len(imgs) == n_figures and run_jobs(settings.data_dir) == n_figures  # one job each, asked thrice
    r = drawn(c, url, settings.data_dir)
    d = settings.data_dir / "exports" / "figures"
    digest = source_digest("figures")
    first = sorted(d.glob(f"{sid}-4-{digest}-moments.png"))
    assert len(first) == 1
    mtime = first[0].stat().st_mtime_ns
    assert c.get(url).content == r.content and first[0].stat().st_mtime_ns == mtime  # served from the cache
    finish(q, 1, seed0=10)
    url5 = url.replace("n=4", "n=5")
    stale = c.get(url5)  # while a worker draws the figure of 5 results, the page shows that of 4
    assert stale.status_code == 200 and stale.content == r.content
    assert run_jobs(settings.data_dir) == 1
    new = c.get(url5)
    assert new.status_code == 200 and new.content != r.content
    assert [p.name for p in d.glob(f"{sid}-*-moments.png")] == [f"{sid}-5-{digest}-moments.png"]
    assert c.get(f"/sweeps/{sid}/figures/massdist.png?H=7").status_code == 404
    assert c.get(f"/sweeps/{sid}/figures/nosuch.png").status_code == 404
    for kind in figures.KINDS:
        drawn(c, f"/sweeps/{sid}/figures/{kind}.png?H=5", settings.data_dir)


def test_a_job_the_sweep_has_passed_draws_nothing(tmp_path):
    """A figure job of 2 results run after a third arrived draws nothing (its name would lie),
    and removes nothing; the page's next ask is for 3 results."""
    c, q, settings = make(tmp_path)
    sid = tiny(q)
    finish(q, 2)
    url = f"/sweeps/{sid}/figures/moments.png"
    assert c.get(url).status_code == 503  # the job of 2 results is queued
    finish(q, 1, seed0=10)
    assert run_jobs(settings.data_dir) == 1
    d = settings.data_dir / "exports" / "figures"
    assert list(d.glob("*.png")) == []
    drawn(c, url, settings.data_dir)
    assert [p.name.split("-")[1] for p in d.glob("*.png")] == ["3"]


def test_a_figure_that_cannot_be_drawn_says_why(tmp_path, monkeypatch):
    """A figure job that fails (here: the plotting raises) is a 500 naming the error, and is
    not asked for again at once (:data:`RETRY_FAILED_S`)."""
    import fraglab.engine.figures.standard as standard

    c, q, settings = make(tmp_path)
    sid = tiny(q)
    finish(q, 2)

    def broken(*a, **k):
        raise ValueError("no axes to draw on")

    monkeypatch.setattr(standard, "make_figure", broken)
    url = f"/sweeps/{sid}/figures/moments.png"
    assert c.get(url).status_code == 503
    run_jobs(settings.data_dir)
    r = c.get(url)
    assert r.status_code == 500 and "no axes to draw on" in r.text, r.text
    (state,) = {r[0] for r in q.conn.execute("SELECT status FROM tasks WHERE kind = ?", (TaskKind.FIGURE,))}
    assert state == "failed" and c.get(url).status_code == 500


def test_login_next_stays_on_this_site():
    for ok in ("/", "/submit", "/sweeps/abc?x=1&y=2"):
        assert safe_next(ok) == ok
    for bad in (
        "//evil.example",
        "/\\evil.example",
        "/\t/evil.example",
        "https://evil.example",
        "",
        None,
        "/a b",
        "javascript:alert(1)",
    ):
        assert safe_next(bad) == "/", bad


def test_csrf_origin_check_compares_scheme_host_and_port(tmp_path):
    """Issue 24 item 7: with a valid CSRF pair and a login, a POST whose Origin differs from the
    page's by port or by scheme is refused on /submit, cancel and /login (it did the write)."""
    c, q, settings = make(tmp_path, base_url="http://127.0.0.1:8123")
    sid = tiny(q)
    tok, _ = login(c, settings)
    token = csrf_of(c.get(f"/sweeps/{sid}").text)
    foreign = [
        "http://127.0.0.1:1",
        "https://127.0.0.1:8123",
        "http://127.0.0.1",
        "https://127.0.0.1",
        "http://localhost:8123",
        "ftp://127.0.0.1:8123",
    ]
    body = {"csrf": token, "H": "3", "v0": "0.2", "r": "1", "L": "6", "sound_speed": "1.5", "seed": "5"}
    for origin in foreign:
        for path, data in (
            (f"/sweeps/{sid}/cancel", {"csrf": token}),
            ("/submit", body),
            ("/login", {"csrf": token, "token": tok, "next": "/"}),
        ):
            r = c.post(path, data=data, headers={"Origin": origin})
            assert r.status_code == 403 and "another origin" in r.text, (origin, path, r.status_code)
    assert q.get_sweep(sid).state == "queued" and len(q.list_sweeps()) == 1
    r = c.post(f"/sweeps/{sid}/cancel", data={"csrf": token}, headers={"Origin": "http://127.0.0.1:8123"})
    assert r.status_code == 303 and q.get_sweep(sid).state == "cancelled"


def test_a_figure_that_cannot_be_stored_is_one_json_line(tmp_path):
    """Issue 24 item 9: an unusable exports/figures (a file in its place: fails for root too, as a
    full disk does) is a 503 in the API's JSON shape naming the directory, not an OSError text."""
    c, q, settings = make(tmp_path)
    sid = tiny(q)
    finish(q, 2)
    (settings.data_dir / "exports").mkdir(exist_ok=True)
    (settings.data_dir / "exports" / "figures").write_text("not a directory")
    r = c.get(f"/sweeps/{sid}/figures/moments.png")
    assert r.status_code == 503 and r.headers["content-type"] == "application/json", r.text
    msg = r.json()["message"]
    assert msg.startswith("storage error: the figure cannot be written to") and "exports/figures" in msg, msg
    assert "\n" not in msg and "Errno" not in msg


def test_sweep_page_shows_the_region_split(tmp_path):
    """The analysis table has the region split per point: synthetic results without centres of mass
    lie at r = 0 in the fallback, with 1 single sphere in 6 fragments (below the destroyed-zone
    threshold from the first ring): one region holding every fragment; the source is stated."""
    c, q, settings = make(tmp_path)
    sid = tiny(q)
    finish(q, 4)
    c.get(f"/sweeps/{sid}")
    run_jobs(settings.data_dir)
    page = c.get(f"/sweeps/{sid}").text
    assert "regions: share of the fragments, verdict" in page
    cells = re.findall(r'<td class="regions">([^<]*)</td>', page)
    assert len(cells) == 2 and all(
        html.unescape(x).startswith("no destroyed zone; r_plane >= 0: 100 %, ") for x in cells
    ), cells
    assert "bounding-box centre (centre of mass not recorded)" in page
