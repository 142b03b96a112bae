"""The module-size limit of `make lint`: no module of the package (engine/, service/, cli/) is
longer than MAX_LINES lines.  The size of a function is ruff's (PLR0915, C901, PLR0912, PLR0913
in pyproject.toml); this is the size of a file, which no ruff rule holds.

    python scripts/check_module_size.py
"""

from __future__ import annotations

import sys
from pathlib import Path

MAX_LINES = 500
PACKAGES = ("engine", "service", "cli")


def oversized(root: Path, limit: int = MAX_LINES) -> list[tuple[str, int]]:
    """``(path, lines)`` of every Python module under ``root``'s packages longer than ``limit``."""
    out = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            n = len(path.read_text(encoding="utf-8").splitlines())
            if n > limit:
                out.append((str(path.relative_to(root)), n))
    return out


def main() -> int:
    root = Path(__file__).resolve().parents[1]
    bad = oversized(root)
    for path, n in bad:
        print(f"{path}: {n} lines, more than the {MAX_LINES} a module may have: split it", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
