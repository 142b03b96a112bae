"""``build_report``: a campaign's sweep files -> the report of issue 18 (items 1-8; 9: the
regions of the plate, issue 25) as
Markdown, PNG figures and one JSON file (docs/analysis.md, "The report").

The steps: pool the files (:mod:`.pooling`: one model version and one sound speed, each
realisation once), the sweep summary of the pooled points
(:func:`fraglab.engine.analysis.summary.sweep_summary`: moments, v_c, tau verdicts, both
collapses), the items' numbers (:mod:`.items`, :mod:`.cost`), the figures
(:mod:`.figures`), the tables (:mod:`.tables`).
"""

from __future__ import annotations

import json
import logging
import os

from ..analysis.options import AnalysisOptions
from ..analysis.summary import sweep_summary
from ..jsonutil import jsonable
from . import items as it
from .cost import item_cost
from .pooling import Pooled, find_sweep_files, pool_files, read_file
from .screen import build_screen_report, screen_files
from .tables import RENDER, TITLES
from .text import num, table

log = logging.getLogger(__name__)

#: The Markdown file of each item, beside report.md which holds them all.
ITEM_FILES = {
    "1": "1_critical_velocity.md",
    "2": "2_thickness_collapse.md",
    "3": "3_tau.md",
    "4": "4_subsets.md",
    "5": "5_velocity_collapse.md",
    "6": "6_below_v_c.md",
    "7": "7_cost.md",
    "8": "8_predictions.md",
    "9": "9_regions.md",
}
#: Goodness-of-fit sets behind the figures' labels (at most; the tables use ``n_gof``) and the
#: bootstrap resamples of the figures' tau reports (:func:`figure_options`).
FIGURE_N_GOF = 200
FIGURE_N_BOOT = 100


def figure_options(options: AnalysisOptions) -> AnalysisOptions:
    """The options of the report's p(m), class and region figures: FIGURE_N_BOOT resamples,
    at most FIGURE_N_GOF goodness-of-fit sets, no model comparison (no legend quotes one)."""
    return AnalysisOptions(n_boot=FIGURE_N_BOOT, n_gof=min(options.n_gof, FIGURE_N_GOF), compare=False)


def compute_items(pooled: Pooled, summary: dict) -> dict:
    """The numbers of items 1-9 (JSON-able)."""
    pts = pooled.points
    out: dict = {"1": it.item_critical(summary)}
    out["2"] = it.item_collapse(summary, out["1"])
    out["3"] = it.item_tau(summary, pts)
    out["4"] = it.item_subsets(summary)
    out["5"] = it.item_velocity_collapse(summary)
    out["6"] = it.item_below(summary, pts)
    out["7"] = item_cost(pooled)
    out["8"] = it.item_predictions(out)
    out["9"] = it.item_regions(summary)
    return jsonable(out)


def inputs(pooled: Pooled, params: dict) -> dict:
    """What the report was made from: the files, the model, c, the pooled counts, the parameters."""
    return jsonable(
        {
            "files": [
                {
                    "path": f.path,
                    "points": len(f.points),
                    "realisations": f.n_realisations,
                    "duplicates_left_out": pooled.duplicates_by_file.get(f.path, 0),
                    "sweep_state": sweep_state(f.attrs),
                }
                for f in pooled.files
            ],
            "model_version": pooled.model_version,
            "sound_speed": pooled.sound_speed,
            "thicknesses": sorted({p.H for p in pooled.points}),
            "points": len(pooled.points),
            "realisations": int(sum(p.n_realisations for p in pooled.points)),
            "duplicates_left_out": pooled.n_duplicates,
            "parameters": params,
        }
    )


def sweep_state(attrs: dict) -> str:
    """ "complete", "under way: n of N" (a resumable partial file: its points are preliminary,
    a maximum of <M2/M1> may lie beyond its last velocity) or "not recorded"."""
    if "complete" not in attrs:
        return "not recorded"
    if bool(attrs["complete"]):
        return "complete"
    return f"under way: {int(attrs.get('n_done', 0))} of {int(attrs.get('n_tasks', 0))}"


def md_inputs(inp: dict) -> str:
    files = table(
        ["file", "points", "realisations", "left out as duplicates", "sweep"],
        [[f["path"], f["points"], f["realisations"], f["duplicates_left_out"], f["sweep_state"]] for f in inp["files"]],
    )
    partial = [f["path"] for f in inp["files"] if f["sweep_state"].startswith("under way")]
    warn = (
        f"\n\n**Preliminary**: {', '.join(partial)} {'is a sweep' if len(partial) == 1 else 'are sweeps'} still "
        "under way; the thicknesses they hold are reported as they stand (a maximum of <M2/M1> may lie beyond the "
        "last velocity computed)."
        if partial
        else ""
    )
    c = num(inp["sound_speed"], 6) + " sqrt(E_b/rho_p)" if inp["sound_speed"] else "not recorded"
    p = inp["parameters"]
    return (
        f"Model {inp['model_version']}, sound speed c = {c}; thicknesses H = "
        f"{', '.join(f'{h:g}' for h in inp['thicknesses'])} <d>; {inp['points']} points, {inp['realisations']} "
        f"realisations pooled ({inp['duplicates_left_out']} held by more than one file, counted once).\n\n"
        f"{files}{warn}\n\nAnalysis: {p['n_boot']} bootstrap resamples, {p['n_gof']} goodness-of-fit sets per point "
        f"({p['n_gof_classes']} per class), {p['collapse_boot']} collapse resamples, seed {p['seed']}.\n"
    )


def build_report(paths_or_dir, out_dir, options: AnalysisOptions = AnalysisOptions(), *, figures: bool = True) -> dict:
    """Write the report of the sweep files ``paths_or_dir`` (a path, a directory searched
    for ``*.h5``, or a list of them) into ``out_dir`` (the variants of a screen get the screen's
    report instead, :mod:`.screen`): ``report.md`` (every item), one
    Markdown file per item (:data:`ITEM_FILES`), the PNG figures and ``report.json`` (every
    number).  ``options``: the summary's resamples and fits (the screen's report takes its
    ``n_boot`` and ``seed``).  Raises :class:`.pooling.ReportInputError` for input that cannot
    be pooled.

    Returns ``{"out_dir", "markdown", "figures", "json", "numbers"}`` (paths written, and
    the JSON's content)."""
    if isinstance(paths_or_dir, (str, os.PathLike)):
        paths_or_dir = [paths_or_dir]
    files = [read_file(p) for p in find_sweep_files(paths_or_dir)]
    if screen_files(files):  # the variants of one screen are compared, not pooled
        return build_screen_report(files, out_dir, options, figures=figures)
    pooled = pool_files(files)
    os.makedirs(out_dir, exist_ok=True)
    params = {
        "n_boot": options.n_boot,
        "seed": options.seed,
        "n_gof": options.n_gof,
        "n_gof_classes": options.class_n_gof,
        "collapse_boot": options.collapse_boot,
    }
    log.info(
        "summary of %d points (%d bootstrap resamples, %d goodness-of-fit sets)",
        len(pooled.points),
        options.n_boot,
        options.n_gof,
    )
    summary = sweep_summary(pooled.points, options)
    numbers = {"inputs": inputs(pooled, params), "items": compute_items(pooled, summary)}
    figs: dict = {}
    if figures:
        from .figures import draw_all

        figs = draw_all(pooled.points, summary, numbers["items"], os.fspath(out_dir), figure_options(options))
    sections = {k: RENDER[k](numbers["items"][k], figs.get(k)) for k in ITEM_FILES}
    written = []
    for k, name in ITEM_FILES.items():
        written.append(_write(out_dir, name, sections[k]))
    whole = (
        "# fraglab report\n\n"
        + md_inputs(numbers["inputs"])
        + "\n"
        + "\n".join(f"{k}. [{TITLES[k]}]({ITEM_FILES[k]})" for k in ITEM_FILES)
        + "\n\n"
        + "\n".join(sections.values())
    )
    written.insert(0, _write(out_dir, "report.md", whole))
    js = os.path.join(out_dir, "report.json")
    with open(js, "w", encoding="utf-8") as fh:
        json.dump(numbers, fh, indent=1, allow_nan=False)
    return {
        "out_dir": os.fspath(out_dir),
        "markdown": written,
        "json": js,
        "numbers": numbers,
        "figures": [os.path.join(out_dir, n) for k in sorted(figs) for n, _ in figs[k]],
    }


def _write(out_dir, name: str, text: str) -> str:
    path = os.path.join(out_dir, name)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    return path
