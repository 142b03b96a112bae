"""The report of a screen (:mod:`fraglab.engine.run.screen`): per variant and thickness the critical
velocity v_c (the peak of <M2/M1>, :func:`~fraglab.engine.analysis.critical.critical_velocity`:
no value where the maximum is not inside the grid, with the reason), v_split (where
<m_max/M_tot> first falls through 1/2) and their bootstrap errors, and the two-point exponent
between the thinnest and the thickest plate,

    alpha = ln(v(H_2) / v(H_1)) / ln(H_2 / H_1),
    sigma_alpha = sqrt((sigma_1 / v_1)^2 + (sigma_2 / v_2)^2) / ln(H_2 / H_1)

(first-order propagation of the two independent errors).  Written as ``screen.md``,
``screen.json`` and ``screen.png`` (v_c and v_split against H on log axes, one colour per
variant).  ``fraglab report DIR`` writes it when every file of DIR belongs to one screen.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from ..analysis.critical import critical_velocity, split_velocity
from ..analysis.moments import point_moments
from ..analysis.options import AnalysisOptions
from ..jsonutil import jsonable
from ..run.screen import ATTR_OVERRIDES, ATTR_SCREEN, ATTR_VARIANT
from .pooling import ReportInputError
from .text import num


def screen_files(files: list) -> bool:
    """Whether the files read (:func:`.pooling.read_file`) are the variants of one screen
    (False when none is one); :class:`ReportInputError` for a mixture."""
    marked = [f for f in files if ATTR_VARIANT in f.attrs]
    if not marked:
        return False
    if len(marked) < len(files):
        plain = [f.path for f in files if ATTR_VARIANT not in f.attrs]
        raise ReportInputError(f"{', '.join(plain)}: not a variant of a screen, beside screen files: report them apart")
    screens = {str(f.attrs.get(ATTR_SCREEN)) for f in files}
    if len(screens) > 1:
        raise ReportInputError(
            f"the files belong to {len(screens)} screens ({', '.join(sorted(screens))}): one at a time"
        )
    return True


def two_point_alpha(rows: list[dict], key: str) -> dict:
    """alpha between the thinnest and the thickest H where ``key`` is placed (module docstring)."""
    ok = [r for r in rows if _finite(r[key])]
    if len(ok) < 2:
        return {"alpha": None, "err": None, "H": None, "reason": f"{key} is placed at fewer than two thicknesses"}
    a, b = ok[0], ok[-1]
    lh = math.log(b["H"] / a["H"])
    alpha = math.log(b[key] / a[key]) / lh
    ea, eb = a[f"{key}_err"], b[f"{key}_err"]
    err = math.hypot(ea / a[key], eb / b[key]) / lh if _finite(ea) and _finite(eb) else None
    return {"alpha": alpha, "err": err, "H": [a["H"], b["H"]], "reason": None}


def variant_rows(points, options: AnalysisOptions) -> list[dict]:
    """v_c and v_split with their errors per thickness of one variant's points."""
    out = []
    for H in sorted({p.H for p in points}):
        sub = sorted((p for p in points if p.H == H), key=lambda p: p.v0)
        pr = [point_moments(p)["per_realisation"] for p in sub]
        v0s = [p.v0 for p in sub]
        cv = critical_velocity(v0s, [r["ratio_mp"][np.isfinite(r["ratio_mp"])] for r in pr], options)
        sv = split_velocity(v0s, [r["largest_fraction"] for r in pr], options)
        out.append(
            {
                "H": H,
                "v0": v0s,
                "realisations": [p.n_realisations for p in sub],
                "v_c": cv["v_c"] if cv["interior"] else None,
                "v_c_err": cv["err"],
                "v_c_reason": cv["reason"],
                "v_split": sv["v_split"] if math.isfinite(sv["v_split"]) else None,
                "v_split_err": sv["err"],
            }
        )
    return out


def _finite(x) -> bool:
    return x is not None and math.isfinite(x)


def _cell(v, err) -> str:
    if v is None:
        return "not placed"
    return f"{num(v, 3)} ± {num(err, 2)}" if _finite(err) else f"{num(v, 3)} (no error)"


def _alpha(a: dict) -> str:
    if a["alpha"] is None:
        return f"– ({a['reason']})"
    return f"{a['alpha']:.2f} ± {a['err']:.2f}" if a["err"] is not None else f"{a['alpha']:.2f}"


def markdown(numbers: dict) -> str:
    lines = [
        f"# Screen {numbers['screen']}\n",
        "Per variant and thickness: v_c (peak of <M2/M1>, m_p units) and v_split (<m_max/M_tot> = 1/2), in c, "
        "with bootstrap errors; alpha between the thinnest and the thickest plate where both are placed.\n",
        "| variant | overrides | H | v_c / c | v_split / c | realisations |",
        "|---|---|---|---|---|---|",
    ]
    for v in numbers["variants"]:
        for i, r in enumerate(v["rows"]):
            why = f" ({r['v_c_reason']})" if r["v_c"] is None and r["v_c_reason"] else ""
            lines.append(
                f"| {v['name'] if i == 0 else ''} | {v['overrides'] if i == 0 else ''} | {r['H']:g} | "
                f"{_cell(r['v_c'], r['v_c_err'])}{why} | {_cell(r['v_split'], r['v_split_err'])} | "
                f"{sum(r['realisations'])} |"
            )
    lines += ["", "| variant | alpha from v_c | alpha from v_split |", "|---|---|---|"]
    for v in numbers["variants"]:
        lines.append(f"| {v['name']} | {_alpha(v['alpha_v_c'])} | {_alpha(v['alpha_v_split'])} |")
    return "\n".join(lines) + "\n\n![v_c and v_split against H](screen.png)\n"


def draw(numbers: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 4.2), layout="constrained")
    colours = plt.get_cmap("tab10")
    for k, v in enumerate(numbers["variants"]):
        for key, marker, ls in (("v_c", "o", "-"), ("v_split", "s", "--")):
            rows = [r for r in v["rows"] if r[key] is not None]
            if not rows:
                continue
            H = [r["H"] for r in rows]
            y = [r[key] for r in rows]
            e = [r[f"{key}_err"] if _finite(r[f"{key}_err"]) else 0.0 for r in rows]
            ax.errorbar(
                H, y, yerr=e, marker=marker, ls=ls, color=colours(k % 10), capsize=3, label=f"{v['name']}: {key}"
            )
    ax.set_xlabel("H [<d>]")
    ax.set_ylabel("velocity [c]")
    ax.set_title(f"screen {numbers['screen']}: v_c (solid) and v_split (dashed)")
    if ax.get_legend_handles_labels()[0]:
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.legend(fontsize=7, loc="best")
    else:
        ax.text(
            0.5,
            0.5,
            "no v_c or v_split placed in any variant (screen.md says why)",
            ha="center",
            transform=ax.transAxes,
        )
    fig.savefig(path, dpi=120)
    plt.close(fig)


def build_screen_report(files, out_dir, options: AnalysisOptions, *, figures: bool = True) -> dict:
    """Write ``screen.md``, ``screen.json`` (and ``screen.png``) of the screen ``files`` into
    ``out_dir``, the bootstrap errors with ``options.n_boot`` resamples and ``options.seed``;
    returns the paths and the numbers, as :func:`.build.build_report` does."""
    variants = []
    for f in sorted(files, key=lambda f: str(f.attrs[ATTR_VARIANT])):
        rows = variant_rows(f.points, options)
        variants.append(
            {
                "name": str(f.attrs[ATTR_VARIANT]),
                "overrides": json.loads(str(f.attrs.get(ATTR_OVERRIDES) or "{}")),
                "path": f.path,
                "model_version": f.model_versions,
                "sound_speed": f.sound_speeds,
                "rows": rows,
                "alpha_v_c": two_point_alpha(rows, "v_c"),
                "alpha_v_split": two_point_alpha(rows, "v_split"),
            }
        )
    numbers = jsonable(
        {
            "screen": str(files[0].attrs[ATTR_SCREEN]),
            "n_boot": options.n_boot,
            "seed": options.seed,
            "variants": variants,
        }
    )
    os.makedirs(out_dir, exist_ok=True)
    md = os.path.join(out_dir, "screen.md")
    with open(md, "w", encoding="utf-8") as fh:
        fh.write(markdown(numbers))
    js = os.path.join(out_dir, "screen.json")
    with open(js, "w", encoding="utf-8") as fh:
        json.dump(numbers, fh, indent=1, allow_nan=False)
    figs = []
    if figures:
        figs.append(os.path.join(out_dir, "screen.png"))
        draw(numbers, figs[0])
    return {"out_dir": os.fspath(out_dir), "markdown": [md], "json": js, "numbers": numbers, "figures": figs}
