"""The campaign report of issue 18 (``fraglab report``; docs/analysis.md, "The report").

:func:`build_report` pools any set of sweep files (:mod:`.pooling`) and writes the tables
of items 1-8 as Markdown, the figures as PNG and every number as JSON: v_c(H) and its
power law, the thickness collapse, tau(v0) with its verdicts and the mean-mass rescaling,
the fragment classes, the velocity collapse, the regime below v_c, the cost and commands,
and the predictions in one table.
"""

from .build import ITEM_FILES, build_report
from .pooling import Pooled, ReportInputError, find_sweep_files, pool_sweeps

__all__ = ["build_report", "pool_sweeps", "find_sweep_files", "Pooled", "ReportInputError", "ITEM_FILES"]
