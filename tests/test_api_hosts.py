"""The REST API's Host check (DNS rebinding): a loopback server refuses foreign Host headers,
the allowed hosts are configurable, and a wildcard bind opens loopback reads only to an
allowed host (FastAPI TestClient on a real SQLite data directory)."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from fraglab.service.app import create_app
from fraglab.service.auth import read_token
from fraglab.service.config import Settings

from .test_api import API, BODY, LOCAL, n_sweeps


def _host_client(tmp_path, **kw):
    app = create_app(Settings(data_dir=tmp_path, **kw))
    return TestClient(app, client=LOCAL, base_url="http://127.0.0.1:8000")


def test_loopback_server_refuses_foreign_host_headers(tmp_path):
    """A page on evil.example that rebinds its name to 127.0.0.1 sends `Host: evil.example`:
    a loopback-bound server answers 403 to it (every path), and serves its own names."""
    client = _host_client(tmp_path, bind_host="127.0.0.1")
    auth = {"Authorization": f"Bearer {read_token(tmp_path)}"}
    for host in ("127.0.0.1:8000", "localhost:8000", "LOCALHOST", "[::1]:8000", "127.0.0.1", "localhost."):
        assert client.get(f"{API}/sweeps", headers={"Host": host}).status_code == 200, host
    for host in (
        "evil.example:8000",
        "evil.example",
        "127.0.0.1.evil.example",
        "[::2]:8000",
        "",
        "localhost:8000@evil",
    ):
        for path in ("/sweeps", "/health", "/openapi.json", "/docs"):
            r = client.get(API + path, headers={"Host": host})
            assert r.status_code == 403, (host, path, r.status_code)
            assert "Host" in r.json()["message"] and "allowed-hosts" in r.json()["message"]
        r = client.post(f"{API}/sweeps", json=BODY, headers={**auth, "Host": host})
        assert r.status_code == 403
    assert n_sweeps(client) == 0


def test_allowed_hosts_is_configurable(tmp_path):
    client = _host_client(tmp_path, bind_host="127.0.0.1", allowed_hosts="lab.example, Proxy.Internal")
    for host in ("lab.example:8000", "proxy.internal", "localhost"):
        assert client.get(f"{API}/sweeps", headers={"Host": host}).status_code == 200, host
    assert client.get(f"{API}/sweeps", headers={"Host": "evil.example"}).status_code == 403
    anyhost = _host_client(tmp_path, bind_host="127.0.0.1", allowed_hosts="*")
    assert anyhost.get(f"{API}/sweeps", headers={"Host": "evil.example"}).status_code == 200
    with pytest.raises(ValueError, match="allowed_hosts"):
        Settings(data_dir=tmp_path, allowed_hosts="bad host/x")


def test_wildcard_bind_open_loopback_reads_need_an_allowed_host(tmp_path):
    """Bound to 0.0.0.0 the server cannot list its public names, so it does not refuse
    them; but the open loopback read (no token) is only for a local Host."""
    client = _host_client(tmp_path, bind_host="0.0.0.0")
    auth = {"Authorization": f"Bearer {read_token(tmp_path)}"}
    assert client.get(f"{API}/sweeps", headers={"Host": "127.0.0.1:8000"}).status_code == 200
    r = client.get(f"{API}/sweeps", headers={"Host": "evil.example:8000"})
    assert r.status_code == 401 and "Host" in r.json()["message"]
    assert client.get(f"{API}/sweeps", headers={"Host": "evil.example:8000", **auth}).status_code == 200
    assert client.get(f"{API}/health", headers={"Host": "labbox:8000"}).status_code == 200


# ---- issue 9 item 9: quota on queued tasks -----------------------------------------------------
