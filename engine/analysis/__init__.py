"""Fragment statistics of sweeps (docs/model.md 10, docs/analysis.md): plain numpy/scipy, any data source.

Modules: :mod:`.point` (PointData, the pooled fragments of one (H, v0) point),
:mod:`.moments` (M_k, <M2/M1>), :mod:`.critical` (v_c), :mod:`.massdist` (log-binned
p(m), whole and per class), :mod:`.tau` (power-law exponent, MLE and least squares),
:mod:`.gof` (CSN goodness of fit), :mod:`.compare` (Vuong likelihood ratios against
alternatives), :mod:`.taureport` (MLE and LS side by side with diagnostics),
:mod:`.collapse` (thickness and velocity collapses, master curve), :mod:`.velocity` (the
velocity collapse over the v0 above v_c, for the summary and the figure), :mod:`.summary`
(the JSON summary of a sweep), :mod:`.options` (AnalysisOptions: the resamples and fits of
every entry point).
"""

from .collapse import collapse_cost, fit_master_curve, fit_thickness_collapse, fit_velocity_collapse, power_law_fit
from .compare import compare_discrete
from .critical import critical_velocity, first_crossing, parabola_peak, split_velocity
from .gof import gof_discrete
from .massdist import MassDistribution, bin_edges, class_mass_fractions, point_massdist
from .moments import mean_stderr, point_moments, realisation_moments
from .options import AnalysisOptions, OptionsError
from .point import PointData, as_points
from .summary import jsonable, sweep_summary
from .tau import (
    mle_continuous,
    mle_discrete,
    mle_truncated,
    select_lower_bound_continuous,
    select_lower_bound_discrete,
    tau_mle_continuous,
    tau_mle_discrete,
)
from .tau_ls import fit_tau_ls
from .taureport import class_point, class_tau_reports, singles_diagnostic, tau_report

__all__ = [
    "AnalysisOptions",
    "OptionsError",
    "PointData",
    "as_points",
    "realisation_moments",
    "point_moments",
    "mean_stderr",
    "critical_velocity",
    "first_crossing",
    "split_velocity",
    "parabola_peak",
    "bin_edges",
    "point_massdist",
    "MassDistribution",
    "class_mass_fractions",
    "fit_tau_ls",
    "mle_continuous",
    "mle_truncated",
    "mle_discrete",
    "select_lower_bound_discrete",
    "select_lower_bound_continuous",
    "tau_mle_discrete",
    "tau_mle_continuous",
    "collapse_cost",
    "fit_thickness_collapse",
    "fit_velocity_collapse",
    "fit_master_curve",
    "power_law_fit",
    "sweep_summary",
    "jsonable",
    "gof_discrete",
    "compare_discrete",
    "tau_report",
    "singles_diagnostic",
    "class_tau_reports",
    "class_point",
]
