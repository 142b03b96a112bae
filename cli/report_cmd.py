"""``fraglab report``: a campaign's sweep files -> the report of items 1-8 (Markdown, PNG,
JSON) in one directory (fraglab.engine.report, docs/analysis.md "The report")."""

from __future__ import annotations

import sys

from .analysis_cmd import _int_in, add_resampling_flags


def cmd_report(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from fraglab.engine.analysis.options import AnalysisOptions, OptionsError
    from fraglab.engine.report import ReportInputError, build_report

    try:
        options = AnalysisOptions(n_boot=args.boot, seed=args.seed, n_gof=args.gof, collapse_boot=args.collapse_boot)
        res = build_report(args.inputs, args.output, options)
    except (ReportInputError, OptionsError) as exc:  # an OptionsError names the option (--seed)
        print(f"fraglab: error: {exc}", file=sys.stderr)
        return 2
    if "variants" in res["numbers"]:  # a screen's variants are compared, not pooled
        names = ", ".join(v["name"] for v in res["numbers"]["variants"])
        print(f"compared the {len(res['numbers']['variants'])} variants of screen {res['numbers']['screen']}: {names}")
        for path in res["markdown"] + [res["json"]] + res["figures"]:
            print(f"  {path}")
        return 0
    inp = res["numbers"]["inputs"]
    print(
        f"pooled {len(inp['files'])} files: {inp['points']} points, {inp['realisations']} realisations "
        f"({inp['duplicates_left_out']} duplicates left out), model {inp['model_version']}"
    )
    print(
        f"wrote {res['markdown'][0]} (items 1-8), {len(res['markdown']) - 1} item files, "
        f"{len(res['figures'])} figures and {res['json']} into {res['out_dir']}"
    )
    for path in res["markdown"][1:] + res["figures"]:
        print(f"  {path}")
    return 0


def register(sub) -> None:
    p = sub.add_parser(
        "report",
        help="the campaign report (items 1-8) of a set of sweep files",
        description="Pool sweep files (of one model version and one sound speed; a directory is "
        "searched for *.h5; a realisation held by several files counts once) and write "
        "the report: report.md with every table, one Markdown file per item, the "
        "figures as PNG and every number in report.json.",
    )
    p.add_argument("inputs", nargs="+", metavar="FILES_OR_DIR", help="sweep HDF5 files or directories of them")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="directory to write the report into")
    add_resampling_flags(p)
    p.add_argument(
        "--collapse-boot",
        type=_int_in(0, 10000),
        default=30,
        metavar="N",
        help="bootstrap resamples of the collapse fits (default 30)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the resamples (default 0)")
    p.set_defaults(func=cmd_report)
