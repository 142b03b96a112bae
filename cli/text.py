"""Small wording helpers of the CLI's messages."""

from __future__ import annotations


def plural(n: int, word: str, many: str | None = None) -> str:
    """``"1 task"``, ``"3 tasks"``; ``many`` for irregular plurals (``"processes"``)."""
    return f"{n} {word if n == 1 else (many or word + 's')}"
