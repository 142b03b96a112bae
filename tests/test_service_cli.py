"""The service CLI against a real `fraglab serve` (API only, no workers): one-line
errors without tracebacks, token show/rotate, submit/status/cancel round trip."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import httpx
import pytest


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cli(*args, env=None) -> subprocess.CompletedProcess:
    e = {k: v for k, v in os.environ.items() if not k.startswith("FRAGLAB_")}
    e.update(env or {})
    return subprocess.run(
        [sys.executable, "-m", "fraglab.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=120,
        stdin=subprocess.DEVNULL,
        env=e,
    )


def one_line_error(p: subprocess.CompletedProcess, text: str) -> None:
    assert p.returncode != 0
    assert "Traceback" not in p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and text in lines[0], p.stderr


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    data = tmp_path_factory.mktemp("cli") / "data"
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "fraglab.cli.main", "serve", "--port", str(port), "--workers", "0", "--data", str(data)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            if httpx.get(url + "/api/v1/health", timeout=2).status_code in (200, 503):
                break
        except httpx.HTTPError:
            pass
        assert proc.poll() is None and time.monotonic() < deadline, "serve did not start"
        time.sleep(0.2)
    yield url, data, proc
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def test_serve_prints_url_and_token_and_writes_server_file(server):
    url, data, proc = server
    info = json.loads((data / "server.json").read_text())
    assert info["url"] == url and info["pid"] == proc.pid
    token = cli("token", "--data", str(data))
    assert token.returncode == 0 and token.stdout.strip() == (data / "token").read_text().strip()
    assert oct((data / "token").stat().st_mode & 0o777) == "0o600"


def test_submit_status_cancel_roundtrip_via_data_dir(server):
    url, data, _ = server
    # no --url: the URL comes from the data dir's server.json, the token from its token file
    p = cli(
        "submit",
        "--H",
        "3",
        "--v0",
        "0.1:0.3:3",
        "-r",
        "2",
        "--L",
        "6",
        "--seed",
        "3",
        "--set",
        "impact.sound_speed=1.5",
        "--name",
        "cli",
        "--json",
        "--data",
        str(data),
    )
    assert p.returncode == 0, p.stderr
    created = json.loads(p.stdout)
    assert created["n_tasks"] == 6 and created["created"]
    st = cli("status", "--data", str(data))
    assert created["id"] in st.stdout and "queued" in st.stdout
    js = json.loads(cli("status", created["id"], "--json", "--data", str(data)).stdout)
    assert js["spec"]["velocities"] == [0.1, 0.2, 0.3] and js["name"] == "cli", js
    c = cli("cancel", created["id"], "--data", str(data))
    assert c.returncode == 0 and "cancelled" in c.stdout
    w = cli("watch", created["id"], "--data", str(data))
    assert w.returncode == 1 and "cancelled" in w.stdout  # not succeeded -> exit 1


def test_env_vars_give_url_and_token(server, tmp_path):
    url, data, _ = server
    token = (data / "token").read_text().strip()
    env = {"FRAGLAB_URL": url, "FRAGLAB_TOKEN": token}
    p = cli(
        "submit",
        "--H",
        "3",
        "--v0",
        "0.2",
        "-r",
        "1",
        "--L",
        "6",
        "--seed",
        "99",
        "--set",
        "impact.sound_speed=1.5",
        "--data",
        str(tmp_path),
        env=env,
    )
    assert p.returncode == 0 and "submitted" in p.stdout, p.stderr


def test_http_errors_are_one_line(server, tmp_path):
    url, data, _ = server
    conn = ["--url", url, "--data", str(data)]
    one_line_error(cli("status", "nosuchsweep", *conn), "HTTP 404")
    one_line_error(cli("cancel", "nosuchsweep", *conn), "HTTP 404")
    one_line_error(cli("fetch", "nosuchsweep", "-o", str(tmp_path / "x.h5"), *conn), "HTTP 404")
    assert not (tmp_path / "x.h5").exists()
    one_line_error(cli("submit", "--H", "3", "--v0", "0.2", "-r", "1", "--token", "wrong", *conn), "HTTP 401")
    one_line_error(cli("submit", "--H", "50", "--v0", "0.2", "-r", "1", "--L", "6", *conn), "HTTP 422")
    one_line_error(
        cli("submit", "--H", "3", "--v0", "9", "-r", "1", *conn), "--v0 = 9 is out of range: must be in (0, 5] c"
    )
    one_line_error(cli("submit", "--H", "3", *conn), "missing --v0, --realisations")
    # issue 9 item 2: a repeated value is a clear refusal naming the flag, not a 500 (the API's 422:
    # test_openapi.py); issue 38 item 3: refused before the server is asked
    one_line_error(
        cli("submit", "--H", "3", "3", "--v0", "0.2", "-r", "1", "--L", "6", *conn), "3.0 is repeated in --H"
    )
    one_line_error(
        cli("submit", "--H", "3", "--v0", "0.2,0.3", "0.2", "-r", "1", "--L", "6", *conn),
        "value 0.2 is repeated in --v0",
    )
    one_line_error(cli("submit", "--H", "1:2:0", "--v0", "0.2", "-r", "1", *conn), "not valid")
    one_line_error(cli("submit", "--H", "3", "--v0", "0.2", "-r", "1", "--set", "L=6", *conn), "PART.FIELD")
    one_line_error(cli("submit", str(tmp_path / "missing.toml"), *conn), "cannot read")
    bad = tmp_path / "bad.toml"
    bad.write_text("thicknesses = [3\n")
    one_line_error(cli("submit", str(bad), *conn), "not valid TOML")


def test_connection_errors_are_one_line(tmp_path):
    url = f"http://127.0.0.1:{free_port()}"
    for args in (
        ["status"],
        ["status", "abc"],
        ["watch", "abc"],
        ["cancel", "abc"],
        ["fetch", "abc"],
        ["submit", "--H", "3", "--v0", "0.2", "-r", "1"],
    ):
        one_line_error(cli(*args, "--url", url, "--data", str(tmp_path)), "cannot connect")


def test_token_rotate(tmp_path):
    first = cli("token", "--data", str(tmp_path)).stdout.strip()
    assert first and cli("token", "--data", str(tmp_path)).stdout.strip() == first
    rotated = cli("token", "--rotate", "--data", str(tmp_path)).stdout.strip()
    assert rotated and rotated != first
    assert (tmp_path / "token").read_text().strip() == rotated


def test_serve_on_a_busy_port_is_one_line(server, tmp_path):
    url, *_ = server
    port = url.rsplit(":", 1)[1]
    p = subprocess.run(
        [sys.executable, "-m", "fraglab.cli.main", "serve", "--port", port, "--workers", "0", "--data", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    one_line_error(p, "cannot listen")


def test_submit_accepts_the_local_sweep_toml(server):
    """The example spec of `fraglab sweep` submits as is (runner keys like `out` are ignored)."""
    url, data, _ = server
    from pathlib import Path

    spec = Path(__file__).resolve().parents[1] / "examples" / "sweep_tiny.toml"
    if not spec.exists():
        pytest.skip("examples/sweep_tiny.toml not present")
    p = cli("submit", "--spec", str(spec), "--realisations", "1", "--json", "--url", url, "--data", str(data))
    assert p.returncode == 0, p.stderr
    created = json.loads(p.stdout)
    v = json.loads(cli("status", created["id"], "--json", "--url", url, "--data", str(data)).stdout)
    assert v["spec"]["realisations"] == 1 and v["spec"]["impact"]["sound_speed"] == 1.5
    assert cli("cancel", created["id"], "--url", url, "--data", str(data)).returncode == 0


# ---- issue 9 item 4: the token goes only to the server of the data dir ---------------------
def _listener():
    """A loopback listener that records whether anybody connected (checked after the CLI
    exited: a finished connect() sits in the accept queue, so the check is not timed)."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(16)
    s.setblocking(False)
    return s


def _connections(s) -> int:
    n = 0
    while True:
        try:
            conn, _ = s.accept()
        except BlockingIOError:
            return n
        conn.close()
        n += 1


def test_no_server_json_no_fallback_and_no_token_sent(tmp_path):
    """Without server.json the CLI used to fall back to http://127.0.0.1:8000 and send the
    token there; now it refuses to guess and connects nowhere."""
    data = tmp_path / "data"
    assert cli("token", "--data", str(data)).returncode == 0
    try:
        stranger = socket.socket()
        stranger.bind(("127.0.0.1", 8000))  # the old fallback's port, when it is free here
        stranger.listen(16)
        stranger.setblocking(False)
    except OSError:
        stranger = None
    try:
        for args in (["cancel", "abc"], ["status"], ["submit", "--H", "3", "--v0", "0.2", "-r", "1"]):
            one_line_error(cli(*args, "--data", str(data)), "no running fraglab serve found")
        if stranger is not None:
            assert _connections(stranger) == 0
    finally:
        if stranger is not None:
            stranger.close()


def test_stale_server_json_is_not_trusted(tmp_path):
    """A server.json left by a killed server (nobody holds server.lock) names a port that
    anybody may listen on now: the CLI refuses it instead of sending the token there."""
    data = tmp_path / "data"
    assert cli("token", "--data", str(data)).returncode == 0
    stranger = _listener()
    try:
        port = stranger.getsockname()[1]
        (data / "server.json").write_text(
            json.dumps({"url": f"http://127.0.0.1:{port}", "pid": 1, "host": "127.0.0.1", "port": port})
        )
        one_line_error(cli("cancel", "abc", "--data", str(data)), "stale")
        assert _connections(stranger) == 0
        (data / "server.lock").touch()  # a lock file nobody holds: still stale
        one_line_error(cli("cancel", "abc", "--data", str(data)), "stale")
        assert _connections(stranger) == 0
    finally:
        stranger.close()


class _Recorder:
    """A plain HTTP listener on loopback that records the Authorization header of every request
    (before it answers, so the record is complete once the CLI has exited).  It answers 401 to
    a read when ``demand`` is set, else a JSON reply that the CLI accepts."""

    def __init__(self, demand: bool = False):
        import http.server
        import threading

        seen = self.seen = []

        class Handler(http.server.BaseHTTPRequestHandler):
            def _answer(self):
                length = int(self.headers.get("content-length") or 0)
                self.rfile.read(length)
                auth = self.headers.get("authorization")
                seen.append((self.command, self.path, auth))
                status, body = 200, {"sweeps": []}
                if demand and auth is None:
                    status, body = 401, {"message": "token needed"}
                elif self.command == "POST":
                    status, body = 401, {"message": "wrong token"}
                data = json.dumps(body).encode()
                self.send_response(status)
                self.send_header("content-type", "application/json")
                self.send_header("content-length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            do_GET = do_POST = _answer

            def log_message(self, *a):
                pass

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


def test_the_data_dirs_token_goes_only_to_its_live_server(server, tmp_path):
    """Issue 24 item 4: FRAGLAB_URL (or --url) naming another listener gets no token of the data
    dir, live server or not; an explicit --token / FRAGLAB_TOKEN goes where it is told, on
    writes, and on reads only when the server asks; the data dir's own server gets its token."""
    url, data, proc = server
    token = (data / "token").read_text().strip()
    rec = _Recorder()
    try:
        for args in (["status"], ["cancel", "abc"], ["fetch", "abc", "-o", str(tmp_path / "x.h5")]):
            cli(*args, "--data", str(data), env={"FRAGLAB_URL": rec.url})
            cli(*args, "--data", str(data), "--url", rec.url)
        assert len(rec.seen) == 6 and all(a is None for _, _, a in rec.seen), rec.seen
        rec.seen.clear()
        one_line_error(cli("cancel", "abc", "--data", str(data), "--url", rec.url, "--token", "explicit"), "401")
        assert (
            cli("status", "--data", str(data), env={"FRAGLAB_URL": rec.url, "FRAGLAB_TOKEN": "explicit"}).returncode
            == 0
        )
        assert rec.seen == [
            ("POST", "/api/v1/sweeps/abc/cancel", "Bearer explicit"),
            ("GET", "/api/v1/sweeps?limit=50", None),
        ], rec.seen
    finally:
        rec.close()
    demanding = _Recorder(demand=True)
    try:
        assert cli("status", "--url", demanding.url, "--token", "explicit").returncode == 0
        assert [a for _, _, a in demanding.seen] == [None, "Bearer explicit"]  # asked, then sent
    finally:
        demanding.close()
    # the data dir's live server, named by its server.json or given as the same URL, gets the token
    for extra in ([], ["--url", url]):
        p = cli(
            "submit",
            "--H",
            "3",
            "--v0",
            "0.2",
            "-r",
            "1",
            "--L",
            "6",
            "--sound-speed",
            "1.5",
            "--seed",
            "77",
            "--data",
            str(data),
            *extra,
        )
        assert p.returncode == 0, p.stderr
    assert token


def serve_once(data) -> subprocess.CompletedProcess:
    """``fraglab serve`` with no workers on ``data``, expected to refuse at start-up."""
    cmd = ["-m", "fraglab.cli.main", "serve", "--port", str(free_port()), "--workers", "0", "--data", str(data)]
    return subprocess.run([sys.executable, *cmd], capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)


def test_second_serve_on_the_same_data_dir_refuses_and_keeps_server_json(server):
    url, data, proc = server
    before = (data / "server.json").read_text()
    p = serve_once(data)
    one_line_error(p, "already running")
    assert str(proc.pid) in p.stderr
    assert (data / "server.json").read_text() == before  # the first server's file is intact
    assert httpx.get(url + "/api/v1/health", timeout=5).json()["status"] in ("ok", "degraded")  # it answers
    c = cli("status", "--data", str(data))  # the CLI still finds the first server
    assert c.returncode == 0, c.stderr


def test_real_server_refuses_a_rebinding_host_header(server):
    """Issue 9 item 8 against the real `fraglab serve` (bound to 127.0.0.1)."""
    url, *_ = server
    assert httpx.get(url + "/api/v1/sweeps", timeout=10).status_code == 200
    r = httpx.get(url + "/api/v1/sweeps", headers={"Host": "evil.example:80"}, timeout=10)
    assert r.status_code == 403 and "DNS rebinding" in r.json()["message"]
    port = url.rsplit(":", 1)[1]
    r = httpx.get(url + "/api/v1/health", headers={"Host": f"localhost:{port}"}, timeout=10)
    assert r.json()["status"] in ("ok", "degraded")  # answered (degraded: queued work, --workers 0)


def test_serve_on_a_broken_database_is_one_line(tmp_path):
    """Issue 9 item 7: a database that cannot be opened was a raw traceback at start-up."""
    (tmp_path / "fraglab.sqlite").write_bytes(b"this is not an SQLite database" * 100)
    p = serve_once(tmp_path)
    one_line_error(p, "cannot use the database")
    assert not (tmp_path / "server.json").exists()


@pytest.mark.parametrize("command", [["serve", "--port", "0", "--workers", "0"], ["token"], ["worker"]])
def test_a_dangling_link_data_dir_is_one_line(tmp_path, command):
    """Issue 24 item 9: `--data X` where X is a dangling symbolic link printed a FileExistsError traceback."""
    link = tmp_path / "data"
    link.symlink_to(tmp_path / "gone")
    p = cli(*command, "--data", str(link))
    one_line_error(p, "is a symbolic link to")
    assert p.returncode == 1 and str(tmp_path / "gone") in p.stderr
