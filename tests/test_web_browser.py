"""The web pages in a real headless Chromium (Debian's chromium + chromium-driver, driven by
Selenium; scripts/install-system-deps.sh installs them, nothing is downloaded), against a
real `fraglab serve` on loopback and a real `fraglab worker` running the engine on a tiny
sweep.

The order is the story a user follows, and every step waits for an explicit state (a DOM
attribute, a file, a server-side count) with a bounded wait, never for a fixed time:

1. with no worker running, sweep B is queued: cancel without the token is refused, after
   logging in it works;
2. the sweeps page lists sweep A as queued; then a worker starts and the row reaches
   "succeeded" without a reload (a marker set in the page's window survives); a second
   browser on A's page, opened before any result, ends with the finished state and the
   figures, also without a reload, and stops polling;
3. A's page shows its figures as images that load;
4. two clicks lead from A's page to a realisation's pictures (recomputed on demand);
   the results.h5 link downloads a file that h5py opens;
5. the submit form refuses a negative thickness with the API's message;
6. without JavaScript the pages still render and the submit form still works.

Screenshots go to out/browser/ (git-ignored).
"""

from __future__ import annotations

import os
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import pytest

CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
pytestmark = pytest.mark.skipif(
    not (os.access(CHROMIUM, os.X_OK) and os.access(CHROMEDRIVER, os.X_OK)),
    reason="needs Debian's chromium and chromium-driver: run scripts/install-system-deps.sh (make test does)",
)
webdriver = pytest.importorskip("selenium.webdriver")
from fraglab.service.db import db_path  # noqa: E402
from selenium.common.exceptions import StaleElementReferenceException  # noqa: E402
from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402

from tests.service_helpers import _wait  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHOTS = ROOT / "out" / "browser"
API = "/api/v1"
TINY = {
    "thicknesses": [3.0],
    "velocities": [0.2, 0.3],
    "realisations": 2,
    "seed": 5,
    "sample": {"L": 6.0},
    "impact": {"sound_speed": 1.5},
}
WAIT_RUN = 300  # bound on the tiny sweep (cold Numba cache on a busy 2-core machine: ~30 s)
WAIT = 30  # bound on anything else


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)


def cli_proc(*args, log) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "fraglab.cli.main", *args],
        stdout=log,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        start_new_session=True,
    )


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    """`fraglab serve` with no worker (the test starts one when it wants progress), and two
    sweeps: A (the tiny sweep that will run) and B (the one to cancel, never run)."""
    data = tmp_path_factory.mktemp("web") / "data"
    log = open(data.parent / "serve.log", "w")
    port = free_port()
    proc = cli_proc("serve", "--port", str(port), "--workers", "0", "--data", str(data), "--lease", "6", log=log)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            if httpx.get(url + API + "/health", timeout=2).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        assert proc.poll() is None and time.monotonic() < deadline, "serve did not start"
        time.sleep(0.2)
    token = (data / "token").read_text().strip()
    auth = {"Authorization": f"Bearer {token}"}
    a = httpx.post(url + API + "/sweeps", headers=auth, json={**TINY, "name": "tiny plates"}).json()
    b = httpx.post(
        url + API + "/sweeps", headers=auth, json={**TINY, "seed": 6, "priority": -100, "name": "to cancel"}
    ).json()
    st = {"url": url, "data": data, "token": token, "a": a["id"], "b": b["id"], "log": log, "workers": []}
    yield st
    for w in st["workers"]:
        stop(w)
    stop(proc)
    log.close()


def chrome(javascript: bool = True, downloads: Path | None = None):
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-dev-shm-usage",
        "--window-size=1280,1400",
    ):
        opts.add_argument(a)
    opts.add_argument(f"--user-data-dir={tempfile.mkdtemp(prefix='fraglab-chromium-')}")
    prefs = {}
    if downloads is not None:
        prefs.update({"download.default_directory": str(downloads), "download.prompt_for_download": False})
    if not javascript:
        prefs["profile.managed_default_content_settings.javascript"] = 2
    if prefs:
        opts.add_experimental_option("prefs", prefs)
    os.environ.setdefault("SE_OFFLINE", "true")  # never let Selenium Manager fetch anything
    d = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    d.set_page_load_timeout(60)
    if downloads is not None:
        d.execute_cdp_cmd("Browser.setDownloadBehavior", {"behavior": "allow", "downloadPath": str(downloads)})
    return d


@pytest.fixture(scope="module")
def downloads(tmp_path_factory):
    return tmp_path_factory.mktemp("downloads")


@pytest.fixture(scope="module")
def browser(downloads):
    SHOTS.mkdir(parents=True, exist_ok=True)
    d = chrome(downloads=downloads)
    yield d
    d.quit()


def figure_tasks_done(data: Path) -> int:
    """Figure tasks of the store that have finished (succeeded), none still open or failed."""
    with sqlite3.connect(db_path(data), timeout=30) as conn:
        rows = dict(conn.execute("SELECT status, count(*) FROM tasks WHERE kind = 'figure' GROUP BY status").fetchall())
    assert not rows.get("failed"), rows
    return 0 if rows.get("queued") or rows.get("running") else rows.get("succeeded", 0)


def wait(driver, cond, timeout=WAIT, what=""):
    return WebDriverWait(
        driver, timeout, poll_frequency=0.2, ignored_exceptions=(StaleElementReferenceException,)
    ).until(lambda d: cond(d), message=what)


def attr(driver, selector, name):
    """An attribute read in one step inside the page: live.js replaces the live parts every
    2 s, so an element found by WebDriver may be gone before its attribute is read."""
    return driver.execute_script(
        "var e = document.querySelector(arguments[0]);return e ? e.getAttribute(arguments[1]) : null;", selector, name
    )


def click(driver, element_id):
    """Click an element that live.js may be replacing: a stale element was not clicked, so
    find it again and retry (bounded)."""
    wait(driver, lambda d: d.find_element(By.ID, element_id).click() or True, what=f"click #{element_id}")


def shot(driver, name):
    driver.save_screenshot(str(SHOTS / f"{name}.png"))


def sweep(st, sid):
    return httpx.get(f"{st['url']}{API}/sweeps/{sid}").json()


def test_cancel_refused_without_token_then_works(service, browser):
    st, d = service, browser
    d.get(f"{st['url']}/sweeps/{st['b']}")
    assert attr(d, "#live [data-state]", "data-state") == "queued"
    click(d, "cancel-button")
    msg = wait(d, lambda d: d.find_elements(By.ID, "login-message"), what="login page after a refused cancel")
    assert "needs the write token" in msg[0].text
    assert sweep(st, st["b"])["state"] == "queued"  # refused: nothing happened
    d.find_element(By.ID, "token").send_keys(st["token"])
    d.find_element(By.ID, "login-button").click()
    wait(d, lambda d: d.find_elements(By.ID, "cancel-button"), what="back on the sweep page, logged in")
    assert "logged in" in d.find_element(By.TAG_NAME, "header").text
    click(d, "cancel-button")
    wait(d, lambda d: attr(d, "#live [data-state]", "data-state") == "cancelled", what="cancelled")
    assert sweep(st, st["b"])["state"] == "cancelled"
    cookie = d.get_cookie("fraglab_token")
    assert cookie["httpOnly"] and cookie["sameSite"] == "Strict" and not cookie["secure"]  # http: not Secure
    shot(d, "cancelled")


def test_sweeps_page_progress_advances_to_done_without_reload(service, browser):
    st, d = service, browser
    d.get(st["url"] + "/")
    row = f"sweep-{st['a']}"
    assert attr(d, f"#{row}", "data-state") == "queued"  # no worker yet
    d.execute_script("window.__fraglabNoReload = 42;")
    shot(d, "sweeps-queued")
    # a second browser on A's own page, opened before any result exists
    d2 = chrome()
    try:
        d2.get(f"{st['url']}/sweeps/{st['a']}")
        assert attr(d2, "#results", "data-n") == "0" and not d2.find_elements(By.CSS_SELECTOR, ".figures img")
        d2.execute_script("window.__fraglabNoReload = 43;")
        st["workers"].append(cli_proc("worker", "-n", "1", "--data", str(st["data"]), "--lease", "6", log=st["log"]))
        wait(
            d,
            lambda d: attr(d, f"#{row}", "data-state") == "succeeded",
            WAIT_RUN,
            "sweep A reaches succeeded on the list page",
        )
        assert d.execute_script("return window.__fraglabNoReload;") == 42  # the page was not reloaded
        assert attr(d, f"#{row} progress", "value") == attr(d, f"#{row} progress", "max") == "4"
        assert int(attr(d, "#sweep-rows", "data-live-updates")) >= 1
        shot(d, "sweeps-done")
        # the sweep page follows by itself: state, grid, then the analysis and figures of all 4 results
        wait(
            d2,
            lambda d: (
                attr(d, "#live [data-state]", "data-state") == "succeeded"
                and attr(d, "#results", "data-n") == "4"
                and d.find_elements(By.CSS_SELECTOR, ".figures img")
            ),
            WAIT,
            "the sweep page shows the finished sweep and its figures",
        )
        assert d2.execute_script("return window.__fraglabNoReload;") == 43
        wait(d2, lambda d: attr(d, "#live", "data-live-done") == "1", WAIT, "polling stops once the sweep is over")
    finally:
        d2.quit()


def test_sweep_page_figures_load(service, browser):
    st, d = service, browser
    assert sweep(st, st["a"])["state"] == "succeeded"
    d.get(f"{st['url']}/sweeps/{st['a']}")
    cells = d.execute_script(
        "return Array.prototype.map.call(document.querySelectorAll('table.grid td.cell'),"
        "function (c) { return c.textContent; });"
    )
    assert len(cells) == 2 and all("done 2/2" in c for c in cells), cells
    assert len(d.find_elements(By.CSS_SELECTOR, "table.analysis tbody tr")) == 2
    imgs = d.find_elements(By.CSS_SELECTOR, ".figures img")
    assert {i.get_attribute("data-kind") for i in imgs} == {"moments", "massdist", "subsets", "collapse"}
    assert all(len(i.get_attribute("alt")) > 40 for i in imgs)
    # a worker draws the figures (figure tasks); once it has, each image's next ask (live.js,
    # 2 s after a 503) gets its PNG: wait for the tasks, then for the pictures
    _wait(lambda: figure_tasks_done(st["data"]) >= len(imgs), 900, "the figure tasks")
    wait(
        d,
        lambda d: d.execute_script(
            "var im = document.querySelectorAll('.figures img');"
            "return im.length > 0 && Array.prototype.every.call(im, function (i) {"
            "  return i.complete && i.naturalWidth > 100; });"
        ),
        120,
        "every figure loads",
    )
    d.set_window_size(1280, 3000)
    shot(d, "sweep")
    d.set_window_size(1280, 1400)


def test_realisation_pictures_two_clicks_from_the_sweep(service, browser):
    """Sweep page -> grid point (click 1) -> realisation (click 2): the page answers at once
    and reloads itself until the recomputed pictures are there, then shows them."""
    st, d = service, browser
    assert sweep(st, st["a"])["state"] == "succeeded"
    d.get(f"{st['url']}/sweeps/{st['a']}")
    wait(d, lambda d: d.find_element(By.CSS_SELECTOR, "a.point-link").click() or True, what="click a grid point")
    wait(d, lambda d: "/point?" in d.current_url, what="the point page")
    links = d.find_elements(By.CSS_SELECTOR, "a.realisation-link")
    assert len(links) == 2
    links[0].click()
    wait(d, lambda d: "/realisation?" in d.current_url, what="the realisation page")
    wait(
        d,
        lambda d: d.execute_script(
            "var im = document.querySelectorAll('#pictures img');"
            "return im.length == 3 && Array.prototype.every.call(im, function (i) {"
            "  return i.complete && i.naturalWidth > 500; });"
        ),
        WAIT_RUN,
        "the three pictures load",
    )
    kinds = [i.get_attribute("data-kind") for i in d.find_elements(By.CSS_SELECTOR, "#pictures img")]
    assert kinds == ["plate", "regions", "classes"]
    assert d.find_element(By.ID, "animate-link").is_displayed()
    d.set_window_size(1280, 3600)
    shot(d, "realisation")
    d.set_window_size(1280, 1400)


def test_results_h5_download_opens_with_h5py(service, browser, downloads):
    import h5py

    st, d = service, browser
    # the export is written off the request path: have it ready, so the click gets the file
    with httpx.Client(timeout=60) as c:
        deadline = time.monotonic() + WAIT
        while c.get(f"{st['url']}{API}/sweeps/{st['a']}/results.h5").status_code == 202:
            assert time.monotonic() < deadline
    if d.current_url != f"{st['url']}/sweeps/{st['a']}":
        d.get(f"{st['url']}/sweeps/{st['a']}")
    d.find_element(By.ID, "download-h5").click()
    target = downloads / f"sweep-{st['a']}.h5"
    wait(d, lambda d: target.exists() and not list(downloads.glob("*.crdownload")), WAIT, "the download")
    with h5py.File(target, "r") as f:
        assert f.attrs["sweep_id"] == st["a"] if "sweep_id" in f.attrs else True
        assert len(f["points"]) == 2


def test_submit_form_rejects_negative_thickness_with_the_api_message(service, browser):
    st, d = service, browser
    d.get(st["url"] + "/submit")
    for field, value in (("s-H", "-3"), ("s-v0", "0.2"), ("s-r", "1"), ("s-L", "6")):
        d.find_element(By.ID, field).send_keys(value)
    d.find_element(By.ID, "submit-button").click()
    err = wait(d, lambda d: d.find_elements(By.ID, "form-error-text"), what="the form's error")[0].text
    api = httpx.post(
        f"{st['url']}{API}/sweeps",
        headers={"Authorization": f"Bearer {st['token']}"},
        json={"thicknesses": [-3.0], "velocities": [0.2], "realisations": 1, "sample": {"L": 6.0}},
    )
    assert api.status_code == 422
    # the API's rule, the form naming the value typed instead of the list index (thicknesses.0)
    assert api.json()["message"].startswith("thicknesses.0: ")
    assert err == "H = -3: " + api.json()["message"].split(": ", 1)[1]
    assert "greater than or equal to 2" in err
    assert d.find_element(By.ID, "s-H").get_attribute("value") == "-3"
    shot(d, "submit-refused")


def test_workers_page_lists_the_worker(service, browser):
    st, d = service, browser
    d.get(st["url"] + "/workers")
    states = d.execute_script(
        "return Array.prototype.map.call("
        "document.querySelectorAll('#worker-rows tr[data-state]'),"
        "function (r) { return r.getAttribute('data-state'); });"
    )
    assert set(states) & {"idle", "running"}, states
    shot(d, "workers")


def test_pages_work_without_javascript(service):
    st = service
    d = chrome(javascript=False)
    try:
        d.get(st["url"] + "/")
        assert d.find_element(By.ID, f"sweep-{st['a']}").get_attribute("data-state") == "succeeded"
        d.get(st["url"] + "/login?next=/submit")
        d.find_element(By.ID, "token").send_keys(st["token"])
        d.find_element(By.ID, "login-button").click()
        wait(d, lambda d: d.find_elements(By.ID, "submit-button"), what="the submit page")
        for field, value in (
            ("s-name", "no js"),
            ("s-H", "3"),
            ("s-v0", "0.25"),
            ("s-r", "1"),
            ("s-L", "6"),
            ("s-c", "1.5"),
        ):
            d.find_element(By.ID, field).send_keys(value)
        d.find_element(By.ID, "submit-button").click()
        wait(d, lambda d: "/sweeps/" in d.current_url and d.find_elements(By.ID, "sweep-state"), what="sweep page")
        assert "no js" in d.find_element(By.TAG_NAME, "h1").text
    finally:
        d.quit()
