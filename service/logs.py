"""Logging for every fraglab process: one logger per module (``logging.getLogger(__name__)``),
configured once per process here.

* :func:`setup_logging` (called by the ``fraglab`` command with ``--log-level``, and by a
  worker child): one stderr handler on the ``fraglab`` logger, lines
  ``fraglab[PID] LEVEL logger: message`` (the process id tells the supervisor and each
  worker apart).
* :func:`add_json_log` (``fraglab serve`` and ``fraglab worker``): JSON lines, one object
  per record (time, level, logger, pid, message, exception), appended to
  ``<data dir>/logs/fraglab.jsonl`` by the server and by every worker it supervises.  The
  file handler reopens a rotated file (``logrotate``'s default ``create`` mode works).
* A handler that cannot write (a full disk) says so in one line on stderr, once, and drops
  records until it can write again: never a traceback per record.

A supervisor hands the level and the JSON file to its worker children through the
environment (``FRAGLAB_LOG_LEVEL``, ``FRAGLAB_LOG_JSON``).
"""

from __future__ import annotations

import json
import logging
import logging.handlers
import os
import sys
import time
from pathlib import Path

LEVELS = ("debug", "info", "warning", "error", "critical")
DEFAULT_LEVEL = "info"
LOG_DIR = "logs"
LOG_FILE = "fraglab.jsonl"
ENV_LEVEL, ENV_JSON = "FRAGLAB_LOG_LEVEL", "FRAGLAB_LOG_JSON"
#: Loggers that go to the JSON file besides fraglab's own: the web server's errors.
EXTRA_LOGGERS = ("uvicorn.error",)
STDERR_FORMAT = "fraglab[%(process)d] %(levelname)s %(name)s: %(message)s"

_stderr_handler: logging.Handler | None = None


class _ReportsOnce(logging.Handler):
    """A handler that says once when it cannot write (a full disk, a closed stream): one line on
    stderr for the first record it loses, none for the ones after, until a record is written
    again (then a new failure is said again).  logging's own ``handleError`` prints a traceback
    for every record it loses, on the stderr that may be the full disk's too."""

    _failing = False  # a failure has been said and no record was written since
    _lost = False  # the record being emitted was lost

    def emit(self, record: logging.LogRecord) -> None:
        self._lost = False
        try:
            super().emit(record)  # a StreamHandler calls handleError itself
        except OSError:  # reopening a rotated file: outside StreamHandler's own try
            self.handleError(record)
        if not self._lost:
            self._failing = False

    def handleError(self, record: logging.LogRecord) -> None:
        self._lost = True
        if self._failing:
            return
        self._failing = True
        target = getattr(self, "baseFilename", None) or getattr(getattr(self, "stream", None), "name", "a stream")
        try:
            sys.stderr.write(
                f"fraglab[{os.getpid()}] logging to {target} failed ({sys.exc_info()[1]}): "
                "records are dropped until it can write again\n"
            )
            sys.stderr.flush()
        except (OSError, ValueError):  # stderr is where the disk is full, or closed
            pass


class StderrHandler(_ReportsOnce, logging.StreamHandler):
    """The stderr lines of a fraglab process (:func:`setup_logging`)."""


class JsonFileHandler(_ReportsOnce, logging.handlers.WatchedFileHandler):
    """The JSON lines of a fraglab process (:func:`add_json_log`); reopens a rotated file."""


class JsonFormatter(logging.Formatter):
    """One JSON object per record: time (UTC, ISO 8601), level, logger, pid, message,
    and ``exc`` (the formatted traceback) when there is one."""

    def format(self, record: logging.LogRecord) -> str:
        out = {
            "time": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created)) + f".{int(record.msecs):03d}Z",
            "level": record.levelname.lower(),
            "logger": record.name,
            "pid": record.process,
            "message": record.getMessage(),
        }
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        return json.dumps(out, ensure_ascii=False)


def parse_level(level: str | int | None) -> int:
    if level is None:
        level = os.environ.get(ENV_LEVEL, DEFAULT_LEVEL)
    if isinstance(level, int):
        return level
    name = str(level).strip().lower()
    if name not in LEVELS:
        raise ValueError(f"log level {level!r} is not one of {', '.join(LEVELS)}")
    return getattr(logging, name.upper())


def setup_logging(level: str | int | None = None, stream=None) -> int:
    """Configure the ``fraglab`` logger of this process: ``level`` (None: $FRAGLAB_LOG_LEVEL,
    else info) and one handler on ``stream`` (default stderr).  Returns the level."""
    global _stderr_handler
    lvl = parse_level(level)
    root = logging.getLogger("fraglab")
    root.setLevel(lvl)
    if _stderr_handler is not None:
        root.removeHandler(_stderr_handler)
    _stderr_handler = StderrHandler(stream if stream is not None else sys.stderr)
    _stderr_handler.setFormatter(logging.Formatter(STDERR_FORMAT))
    root.addHandler(_stderr_handler)
    root.propagate = False
    return lvl


def json_log_path(data_dir: str | os.PathLike) -> Path:
    return Path(data_dir) / LOG_DIR / LOG_FILE


def add_json_log(path: str | os.PathLike) -> logging.Handler:
    """Append JSON lines of the ``fraglab`` logger (and :data:`EXTRA_LOGGERS`) to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for h in logging.getLogger("fraglab").handlers:  # once per file and process
        if isinstance(h, logging.FileHandler) and Path(h.baseFilename) == path.resolve():
            return h
    handler = JsonFileHandler(path, encoding="utf-8")
    handler.setFormatter(JsonFormatter())
    for name in ("fraglab", *EXTRA_LOGGERS):
        logging.getLogger(name).addHandler(handler)
    return handler


def child_env() -> dict[str, str]:
    """Environment that gives a child process this process's log level and JSON file."""
    root = logging.getLogger("fraglab")
    env = {ENV_LEVEL: logging.getLevelName(root.getEffectiveLevel()).lower()}
    for h in root.handlers:
        if isinstance(h, logging.FileHandler) and isinstance(h.formatter, JsonFormatter):
            env[ENV_JSON] = h.baseFilename
    return env


def setup_child_logging() -> None:
    """A worker child: the level and JSON file its supervisor put in the environment."""
    setup_logging(None)
    if os.environ.get(ENV_JSON):
        add_json_log(os.environ[ENV_JSON])


__all__ = [
    "setup_logging",
    "add_json_log",
    "child_env",
    "json_log_path",
    "setup_child_logging",
    "JsonFormatter",
    "LEVELS",
    "parse_level",
]
