"""Where the client's token may go (issue 37 item 3): a loopback server is reached directly, never
through a proxy of the environment (``HTTP_PROXY``, ``http_proxy``, ``ALL_PROXY``, ``all_proxy``:
the token went to the proxy), and the token is never sent over plain http to a host off loopback
unless the caller says so.  The fake server and the fake proxy are real listeners on 127.0.0.1
that record each request before they answer, so the record is complete once the client has its
answer."""

from __future__ import annotations

import http.server
import json
import threading

import httpx
import pytest
from fraglab.cli.main import build_parser, main
from fraglab.service.client import ClientError, ServiceClient
from fraglab.service.loopback import is_loopback

PROXY_VARS = ("HTTP_PROXY", "http_proxy", "HTTPS_PROXY", "https_proxy", "ALL_PROXY", "all_proxy")
#: an answer that `fraglab submit`, `status` and `cancel` accept (service/answers.py)
REPLY = {
    "id": "abc",
    "created": True,
    "n_tasks": 1,
    "done": 0,
    "progress": 0.0,
    "state": "cancelled",
    "counts": {"queued": 0, "running": 0, "succeeded": 0, "failed": 0, "cancelled": 1},
    "spec": {"thicknesses": [3.0], "velocities": [0.2], "realisations": 1, "seed": 0},
}
REMOTE = "http://192.0.2.7:8000"  # TEST-NET-1: never connected to by these tests


class Listener:
    """A plain HTTP listener on 127.0.0.1 recording ``(method, request target, Authorization)``
    of each request, then answering 200 with :data:`REPLY` (a proxy sees the absolute URL)."""

    def __init__(self):
        seen = self.seen = []

        class Handler(http.server.BaseHTTPRequestHandler):
            def _answer(self):
                self.rfile.read(int(self.headers.get("content-length") or 0))
                seen.append((self.command, self.path, self.headers.get("authorization")))
                data = json.dumps(REPLY).encode()
                self.send_response(200)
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


@pytest.fixture
def listeners():
    server, proxy = Listener(), Listener()
    yield server, proxy
    server.close()
    proxy.close()


@pytest.fixture
def no_proxy_env(monkeypatch):
    """No proxy variable set, NO_PROXY included (a host's NO_PROXY=127.0.0.1 would hide the bug)."""
    for var in (*PROXY_VARS, "NO_PROXY", "no_proxy", "FRAGLAB_URL", "FRAGLAB_TOKEN"):
        monkeypatch.delenv(var, raising=False)
    return monkeypatch


@pytest.mark.parametrize("var", ["HTTP_PROXY", "http_proxy", "ALL_PROXY", "all_proxy"])
def test_a_loopback_servers_token_never_goes_to_the_environments_proxy(var, listeners, no_proxy_env):
    server, proxy = listeners
    no_proxy_env.setenv(var, proxy.url)
    with ServiceClient(url=server.url, token="secret") as c:
        c.cancel("abc")
        c.submit({"thicknesses": [3]})
    assert proxy.seen == []
    assert server.seen == [
        ("POST", "/api/v1/sweeps/abc/cancel", "Bearer secret"),
        ("POST", "/api/v1/sweeps", "Bearer secret"),
    ]


def test_fraglab_submit_and_cancel_skip_the_proxy(listeners, no_proxy_env, capsys):
    server, proxy = listeners
    for var in ("HTTP_PROXY", "ALL_PROXY"):
        no_proxy_env.setenv(var, proxy.url)
    conn = ["--url", server.url, "--token", "secret", "--data", "no-such-dir"]
    assert main(["cancel", "abc", *conn]) == 0
    assert main(["submit", "--H", "3", "--v0", "0.2", "-r", "1", *conn]) == 0, capsys.readouterr().err
    assert proxy.seen == [] and [a for _, _, a in server.seen] == ["Bearer secret", "Bearer secret"]


def recording_transport(status: int = 200):
    """An httpx transport that records each request and answers ``status`` with :data:`REPLY`."""
    seen: list[httpx.Request] = []

    def handle(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        return httpx.Response(status, json=REPLY if status < 400 else {"message": "token needed"})

    return httpx.MockTransport(handle), seen


def test_no_token_over_plain_http_off_loopback():
    transport, seen = recording_transport()
    with ServiceClient(url=REMOTE, token="secret", transport=transport) as c:
        with pytest.raises(ClientError, match="refusing to send the token to http://192.0.2.7:8000 over plain http"):
            c.cancel("abc")
        assert seen == []  # refused before anything was sent
        c.sweep("abc")  # a read carries no token: it goes
    assert [r.headers.get("authorization") for r in seen] == [None]
    transport, seen = recording_transport(401)
    with ServiceClient(url=REMOTE, token="secret", transport=transport) as c:
        with pytest.raises(ClientError, match="over plain http"):
            c.sweep("abc")  # the server asks for the token: still not over plain http
    assert [r.headers.get("authorization") for r in seen] == [None]


@pytest.mark.parametrize("url,allow", [("https://192.0.2.7:8443", False), (REMOTE, True), ("http://[::1]:8000", False)])
def test_the_token_goes_over_https_to_loopback_or_when_allowed(url, allow):
    transport, seen = recording_transport()
    with ServiceClient(url=url, token="secret", transport=transport, allow_plain_http=allow) as c:
        c.cancel("abc")
    assert [r.headers.get("authorization") for r in seen] == ["Bearer secret"]


def test_the_cli_refuses_in_one_line_and_has_the_opt_out(no_proxy_env, capsys):
    assert main(["cancel", "abc", "--url", REMOTE, "--token", "secret"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refusing to send the token" in err[0] and "--insecure-http" in err[0], err
    from fraglab.cli.client_cmd import _client

    args = build_parser().parse_args(["cancel", "abc", "--url", REMOTE, "--token", "secret", "--insecure-http"])
    with _client(args) as c:
        assert c._auth == {"Authorization": "Bearer secret"}


@pytest.mark.parametrize(
    "host,local",
    [
        ("127.0.0.1", True),
        ("127.3.2.1", True),
        ("::1", True),
        ("[::1]", True),
        ("localhost", True),
        ("LOCALHOST.", True),
        ("192.0.2.7", False),
        ("localhost.example.org", False),
        ("127.0.0.1.example.org", False),
        ("", False),
    ],
)
def test_what_is_loopback(host, local):
    assert is_loopback(host) is local
