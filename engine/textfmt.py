"""Numbers with their errors in text: the one formatter of the CLI's tables, the figures'
titles and legends and the report (no NaN in any text)."""

from __future__ import annotations

import math
from typing import TypeGuard


def finite(x) -> TypeGuard[float]:
    """Whether ``x`` is a finite number (None, NaN, infinities and bools are not)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def pm(x, err=None, digits: int = 3, *, missing: str = "-", unknown_error: str = "") -> str:
    """``x ± err`` to ``digits`` significant figures.  ``missing`` stands for a missing or
    non-finite x; an error that is given but not finite or not positive (every resample
    gave the same value: no error estimate) is left out, with ``unknown_error`` after x."""
    if not finite(x):
        return missing
    out = f"{x:.{digits}g}"
    if err is None:
        return out
    return out + (f" ± {err:.2g}" if finite(err) and err > 0 else unknown_error)


def fmt_eta(s) -> str:
    """A duration in seconds as m:ss, or h:mm:ss from an hour on; ``?`` for None."""
    if s is None:
        return "?"
    s = int(round(s))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"
