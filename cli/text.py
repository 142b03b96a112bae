"""Small wording helpers of the CLI's messages."""

from __future__ import annotations

import sys


def plural(n: int, word: str, many: str | None = None) -> str:
    """``"1 task"``, ``"3 tasks"``; ``many`` for irregular plurals (``"processes"``)."""
    return f"{n} {word if n == 1 else (many or word + 's')}"


def fail(msg: str) -> int:
    """One line on stderr; exit code 1 (the work or the service failed)."""
    print(f"fraglab: error: {msg}", file=sys.stderr)
    return 1


def usage_error(msg: str) -> int:
    """One line on stderr; exit code 2 (bad usage: a value out of range, an unreadable file)."""
    fail(msg)
    return 2


def output_refused(path, reason: str) -> int:
    """An output file that is not written over (``reason``: what it holds): one line naming
    ``--out`` and ``--overwrite``, exit code 2."""
    return usage_error(f"--out {path}: {reason}; choose another path or pass --overwrite")
