"""The resampling and fitting options of an analysis, as one frozen object (docs/analysis.md).

:class:`AnalysisOptions` is what every analysis entry point takes (the summary, the tau
reports, the critical velocities, the region split, the velocity collapse, the report and
the figures) instead of loose keywords; the CLI builds one from its flags.  Its fields are
checked on construction (:class:`OptionsError` names the field and the allowed range), so a
wrong value fails before any bootstrap runs.

The defaults are the summary's (``fraglab analyze``, ``fraglab report``, the service's
summary).  :data:`STANDALONE` holds the defaults of an estimator called on its own
(:func:`.taureport.tau_report`, :func:`.critical.critical_velocity`, ...): more bootstrap
resamples, since one point or one curve costs little.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from .gof import N_GOF_DEFAULT, N_GOF_MAX
from .regions import VARIABLES, parse_regions

#: Goodness-of-fit sets per fragment class and per region (three or more reports per point;
#: the whole point keeps ``n_gof``): p to about +-0.03, so ``fraglab analyze`` stays interactive.
CLASS_N_GOF = 200
#: Bootstrap resamples of the collapse fits (thickness and velocity collapse).
COLLAPSE_BOOT = 30
#: Upper bounds of the resample counts (those of the CLI's flags).
N_BOOT_MAX = 100_000
COLLAPSE_BOOT_MAX = 10_000
#: Seeds are integers in [0, SEED_MAX] (numpy's generators take no negative seed).
SEED_MAX = 2**63 - 1


class OptionsError(ValueError):
    """An analysis option out of its range; the message names the field."""


def _check_int(name: str, value, hi: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= hi:
        raise OptionsError(f"{name} = {value!r} is out of range: must be an integer in [0, {hi}]")


@dataclass(frozen=True)
class AnalysisOptions:
    """Resampling and fitting options of an analysis.

    * ``n_boot``: bootstrap resamples over realisations of every error (tau, v_c, v_split,
      the destroyed zone's r_d);
    * ``seed``: the seed of every resample;
    * ``n_gof``: goodness-of-fit sets of a point's power law (0: no p-value);
    * ``n_gof_classes``: goodness-of-fit sets of each class's and region's report, at most
      ``n_gof`` (:attr:`class_n_gof`);
    * ``collapse_boot``: bootstrap resamples of the collapse fits;
    * ``include_singles``: let the MLE window start at s = 1 (default s >= 2);
    * ``compare``: the Vuong comparisons against the alternatives;
    * ``classes``: the tau reports of the fragment classes in the summary;
    * ``regions``: the region boundaries of p(m) by region (``"auto"``, increasing boundaries,
      or None for no region split; text such as ``"0,8,16"`` is parsed), of the variable
      ``region_by`` (:mod:`.regions`);
    * ``velocity_collapse``: the velocity collapse in the summary.
    """

    n_boot: int = 200
    seed: int = 0
    n_gof: int = N_GOF_DEFAULT
    n_gof_classes: int = CLASS_N_GOF
    collapse_boot: int = COLLAPSE_BOOT
    include_singles: bool = False
    compare: bool = True
    classes: bool = True
    regions: str | tuple[float, ...] | None = "auto"
    region_by: str = "r_plane"
    velocity_collapse: bool = True

    def __post_init__(self) -> None:
        _check_int("n_boot", self.n_boot, N_BOOT_MAX)
        _check_int("seed", self.seed, SEED_MAX)
        _check_int("n_gof", self.n_gof, N_GOF_MAX)
        _check_int("n_gof_classes", self.n_gof_classes, N_GOF_MAX)
        _check_int("collapse_boot", self.collapse_boot, COLLAPSE_BOOT_MAX)
        for name in ("include_singles", "compare", "classes", "velocity_collapse"):
            if not isinstance(getattr(self, name), bool):
                raise OptionsError(f"{name} = {getattr(self, name)!r}: must be True or False")
        if self.region_by not in VARIABLES:
            raise OptionsError(f"region_by = {self.region_by!r}: must be one of {', '.join(VARIABLES)}")
        try:
            regions = parse_regions(self.regions)
        except ValueError as exc:  # the message names "regions"
            raise OptionsError(str(exc)) from None
        object.__setattr__(self, "regions", regions)

    @property
    def class_n_gof(self) -> int:
        """Goodness-of-fit sets of a class's or a region's report: ``min(n_gof, n_gof_classes)``."""
        return min(self.n_gof, self.n_gof_classes)

    def replace(self, **changes) -> AnalysisOptions:
        """A copy with ``changes`` (checked as on construction)."""
        return dataclasses.replace(self, **changes)


#: The defaults of an estimator called on its own (tau_report, class_tau_reports,
#: critical_velocity, split_velocity): 500 bootstrap resamples.
STANDALONE = AnalysisOptions(n_boot=500)

__all__ = ["AnalysisOptions", "OptionsError", "STANDALONE", "CLASS_N_GOF", "COLLAPSE_BOOT"]
