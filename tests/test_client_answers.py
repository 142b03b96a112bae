"""The client holds every answer to its shape (issue 37 item 7): a server that is not the fraglab
service (unexpected JSON, an HTML page, JSON where the HDF5 file should be) is one line and exit 1
in every command that talks to it, never a ``KeyError``, and ``fetch`` writes no file then."""

from __future__ import annotations

import httpx
import pytest
from fraglab.cli import client_cmd
from fraglab.cli.main import main
from fraglab.service.client import HDF5_SIGNATURE, ClientError, ServiceClient

URL = "http://127.0.0.1:9"
COMMANDS = {
    "status": ["status"],
    "status ID": ["status", "abc"],
    "watch": ["watch", "abc"],
    "cancel": ["cancel", "abc"],
    "submit": ["submit", "--H", "3", "--v0", "0.2", "--realisations", "1"],
    "fetch": ["fetch", "abc", "-o", "{out}"],
    "fetch --summary": ["fetch", "abc", "--summary"],
    "delete": ["delete", "abc"],
    "usage": ["usage"],
}
FOREIGN = {
    "JSON of another shape": (lambda: httpx.Response(200, json={"hello": "world"}), "not a fraglab answer"),
    "a list": (lambda: httpx.Response(200, json=[1, 2]), "not a fraglab answer"),
    "a string for a number": (
        lambda: httpx.Response(200, json={"sweeps": [{"id": "a", "name": "", "state": "queued", "n_tasks": "1"}]}),
        "not a fraglab answer",
    ),
    "an HTML page": (
        lambda: httpx.Response(200, text="<html>hello</html>", headers={"content-type": "text/html"}),
        "not JSON: is it a fraglab service?",
    ),
}

OBJECTS = {"JSON of another shape", "a string for a number"}


def _foreign(monkeypatch, answer):
    transport = httpx.MockTransport(lambda request: answer())
    monkeypatch.setattr(client_cmd, "_client", lambda args: ServiceClient(url=URL, token="t", transport=transport))


#: the summary is printed as it comes: any JSON object is one
CASES = [(c, a) for c in COMMANDS for a in FOREIGN if not (c == "fetch --summary" and a in OBJECTS)]


@pytest.mark.parametrize("command, answer", CASES)
def test_a_foreign_answer_is_one_line_and_exit_1(command, answer, monkeypatch, tmp_path, capsys):
    make, text = FOREIGN[answer]
    _foreign(monkeypatch, make)
    out = tmp_path / "x.h5"
    argv = [a.format(out=out) for a in COMMANDS[command]]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"fraglab: error: {URL} answered "), err
    if command != "fetch":
        assert text in err[0] and "Traceback" not in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_fetch_writes_only_an_hdf5_file(monkeypatch, tmp_path, capsys):
    _foreign(monkeypatch, lambda: httpx.Response(200, json={"message": "sweep exported"}))
    out = tmp_path / "x.h5"
    assert main(["fetch", "abc", "-o", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert "with application/json, not an HDF5 file" in err and "nothing was written" in err, err
    assert not out.exists() and list(tmp_path.iterdir()) == []
    _foreign(monkeypatch, lambda: httpx.Response(200, content=HDF5_SIGNATURE + b"rest of the file"))
    assert main(["fetch", "abc", "-o", str(out)]) == 0
    assert out.read_bytes() == HDF5_SIGNATURE + b"rest of the file"


def test_the_error_names_the_first_key_that_is_wrong():
    transport = httpx.MockTransport(lambda request: httpx.Response(200, json={"sweeps": [{"id": 7}]}))
    with ServiceClient(url=URL, transport=transport) as c:
        with pytest.raises(ClientError, match=r"GET /api/v1/sweeps with JSON that is not a fraglab answer "):
            c.sweeps()
        with pytest.raises(ClientError, match=r"\(sweeps\.0\.id: Input should be a valid string\)"):
            c.sweeps()
