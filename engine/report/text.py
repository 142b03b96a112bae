"""The wording of the report's tables: numbers with errors, and "not determined" where a
number is missing or not finite (no NaN in any text)."""

from __future__ import annotations

from .. import textfmt
from ..textfmt import finite

ND = "not determined"


def num(x, digits: int = 3) -> str:
    """``x`` to ``digits`` significant figures, or "not determined"."""
    return f"{x:.{digits}g}" if finite(x) else ND


def pm(x, err=None, digits: int = 3) -> str:
    """``x ± err``; "not determined" for a missing x, "(error not determined)" for a missing or zero error."""
    return textfmt.pm(x, err, digits, missing=ND, unknown_error=" (error not determined)")


def pct(x) -> str:
    """A fraction in per cent, or "not determined"."""
    return f"{100 * x:.1f} %" if finite(x) else ND


def table(header: list[str], rows: list[list]) -> str:
    """A Markdown table (``|`` inside a cell escaped)."""
    cell = lambda c: str(c).replace("|", "\\|")
    lines = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def tau_cell(v: dict | None) -> str:
    """A verdict with its tau where it quotes one (power law or cut-off), else its kind."""
    if not v:
        return "no verdict"
    kind = v.get("kind")
    win = f" over s in [{v['s_lo']}, {v['s_hi']}]" if v.get("s_lo") is not None else ""
    if v.get("tau") is not None and kind == "power_law":
        return f"power law, τ = {pm(v['tau'], v.get('err'))}{win}"
    if v.get("tau") is not None and kind == "cutoff":
        return f"cut-off, τ = {pm(v['tau'], v.get('err'))}, s* = {pm(v.get('s_star'), v.get('s_star_err'))}{win}"
    return {
        "curved": "curved: no single τ",
        "too_few": "too few fragments",
        "cutoff": "cut-off (τ not quoted)",
        "out_of_range": "exponent out of (1, 4)",
        "untested": "no verdict",
    }.get(str(kind), str(kind)) + win


def hname(H: float) -> str:
    """A thickness in file names: 3 -> "H3", 2.5 -> "H2.5"."""
    return f"H{H:g}"
