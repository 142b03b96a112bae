"""A full disk costs one line per log handler, not a traceback per record (issue 37 item 7: 42
"--- Logging error ---" tracebacks): the handler says once that it cannot write, drops records
until it can again, then says the next failure again.  The disk is a file object whose write
raises ENOSPC, so the test is deterministic."""

from __future__ import annotations

import errno
import io
import logging
import os

import pytest
from fraglab.service import logs


class Disk(io.TextIOBase):
    """A text stream that is full (every write raises ENOSPC) until ``full`` is False."""

    name = "<full disk>"

    def __init__(self):
        self.full, self.text = True, ""

    def write(self, s):
        if self.full:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.text += s
        return len(s)


@pytest.fixture
def log():
    yield logging.getLogger("fraglab.test_full_disk")
    logs.setup_logging("info")


def _said(capsys) -> list[str]:
    err = capsys.readouterr().err
    assert "Logging error" not in err and "Traceback" not in err, err
    return err.splitlines()


def test_stderr_on_a_full_disk_is_said_once(log, capsys):
    disk = Disk()
    logs.setup_logging("info", stream=disk)
    for i in range(42):
        log.info("record %d", i)
    said = _said(capsys)
    assert len(said) == 1 and "logging to <full disk> failed" in said[0] and "No space left" in said[0], said
    disk.full = False
    log.info("written again")
    assert "written again" in disk.text and _said(capsys) == []
    disk.full = True
    log.info("lost again")
    assert len(_said(capsys)) == 1  # a new failure after a success is said again


def test_the_json_log_on_a_full_disk_is_said_once(log, tmp_path, capsys, monkeypatch):
    logs.setup_logging("info", stream=io.StringIO())  # the stderr lines: elsewhere
    path = logs.json_log_path(tmp_path)
    handler = logs.add_json_log(path)
    kept, handler.stream = handler.stream, Disk()
    try:
        for i in range(42):
            log.warning("record %d", i)
        said = _said(capsys)
        assert len(said) == 1 and f"logging to {path} failed" in said[0] and "No space left" in said[0], said
        handler.stream = kept
        log.warning("written again")
        assert _said(capsys) == [] and "written again" in path.read_text()
        # rotated away while the disk is full: reopening the file fails, outside StreamHandler.emit's try
        os.remove(path)
        monkeypatch.setattr(handler, "_open", lambda: Disk().write("x"))
        for i in range(42):
            log.warning("record %d", i)
        assert len(_said(capsys)) == 1
    finally:
        for name in ("fraglab", *logs.EXTRA_LOGGERS):
            logging.getLogger(name).removeHandler(handler)
        handler.close()
