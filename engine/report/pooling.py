"""Pooling a campaign's sweep files into one set of points (docs/analysis.md, "The report").

A campaign is any set of sweep files (``fraglab sweep``, ``fraglab fetch``): several
thicknesses, several passes over one thickness (a coarse pass, then a refinement), files
that were seeded from one another.  :func:`pool_sweeps` reads them all and returns one
:class:`~fraglab.engine.analysis.point.PointData` per (H, v0):

* points of the same (H, v0) from different files are merged; H and v0 are matched as the
  seed scheme keys them (round(1000 H), round(1e6 v0): engine.sweepgrid.realisation_seed);
* a realisation is counted once: two files that hold the same spec hash (one file seeded
  from another, or the same sweep fetched twice) contribute it once, from the first file
  given (a realisation without a recorded spec hash cannot be matched and is kept);
* files of different model versions, or whose realisations recorded different sound
  speeds c (velocities are in units of c, docs/model.md 1.1 and 8), are refused: pooled, their
  points would not be one experiment.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..analysis.point import PointData
from ..run.sweepgrid import point_key

log = logging.getLogger(__name__)

#: Sound speeds are measured once per material and cached: recorded values agree to
#: rounding, and a relative difference above this is another material or measurement.
SOUND_SPEED_RTOL = 1e-9


class ReportInputError(ValueError):
    """The input of a report cannot be pooled: a missing or unreadable file, a directory
    without sweep files, mixed model versions or sound speeds.  The message is one line."""


@dataclass
class SweepFile:
    """One input file: its points and attributes, and what it holds."""

    path: str
    points: list
    attrs: dict
    model_versions: list = field(default_factory=list)
    sound_speeds: list = field(default_factory=list)

    @property
    def n_realisations(self) -> int:
        return int(sum(p.n_realisations for p in self.points))


@dataclass
class Pooled:
    """The pooled campaign: points by (H, v0), the files, and what the pooling did."""

    points: list
    files: list
    model_version: str
    sound_speed: float | None
    n_duplicates: int
    duplicates_by_file: dict


def find_sweep_files(paths) -> list[str]:
    """The sweep files named by ``paths``: files as given, directories searched for
    ``*.h5`` (not recursively), in sorted order; a missing path is a ReportInputError."""
    out: list[str] = []
    for p in paths:
        path = Path(p)
        if path.is_dir():
            found = sorted(str(f) for f in path.glob("*.h5") if f.is_file())
            if not found:
                raise ReportInputError(f"{p}: the directory holds no sweep file (*.h5)")
            out.extend(found)
        elif path.exists():
            out.append(str(path))
        else:
            raise ReportInputError(f"{p}: no such file or directory")
    if not out:
        raise ReportInputError("no sweep file given")
    unique: dict[str, str] = {}  # a file named twice (or by two paths) is read once
    for f in out:
        unique.setdefault(os.path.realpath(f), f)
    return list(unique.values())


def _sound_speed_label(c: float) -> str:
    return "not recorded" if c is None else f"{c:.6g}"


def read_file(path: str) -> SweepFile:
    """Read one sweep file and list the model versions and sound speeds its realisations
    recorded (a record of 0 or NaN is "not recorded", None)."""
    from ..io.results_io import ResultsFileError, read_sweep_h5

    try:
        points, attrs = read_sweep_h5(path)
    except ResultsFileError as exc:  # the reader's one error: any file it cannot read, one line
        raise ReportInputError(str(exc)) from None
    if not points:
        raise ReportInputError(f"{path}: holds no points")
    mv = {str(v) for p in points for v in p.realisations["model_version"] if str(v)}
    if not mv and attrs.get("model_version"):
        mv = {str(attrs["model_version"])}
    speeds = np.concatenate([np.asarray(p.realisations["sound_speed"], float) for p in points])
    known = speeds[np.isfinite(speeds) & (speeds > 0)]
    cs: list = []
    for c in np.unique(known):
        if not cs or abs(c - cs[-1]) > SOUND_SPEED_RTOL * c:
            cs.append(float(c))
    if known.size < speeds.size:
        cs.append(None)
    return SweepFile(path=path, points=points, attrs=attrs, model_versions=sorted(mv), sound_speeds=cs)


def check_consistent(files: list[SweepFile]) -> tuple[str, float | None]:
    """The one model version and the one sound speed of ``files``, or a ReportInputError
    naming every file with its values."""
    versions = sorted({v for f in files for v in f.model_versions})
    if len(versions) > 1:
        names = "; ".join(f"{f.path}: {', '.join(f.model_versions) or 'not recorded'}" for f in files)
        raise ReportInputError(f"the files are of different model versions ({names}); a report pools one model")
    speeds: list = []
    for f in files:
        for c in f.sound_speeds:
            if not any(_same_speed(c, d) for d in speeds):
                speeds.append(c)
    if len(speeds) > 1:
        names = "; ".join(f"{f.path}: c = {', '.join(_sound_speed_label(c) for c in f.sound_speeds)}" for f in files)
        raise ReportInputError(
            f"the files' realisations recorded different sound speeds ({names}); velocities in "
            "units of c pool only for one c"
        )
    return (versions[0] if versions else "not recorded"), (speeds[0] if speeds else None)


def _same_speed(a, b) -> bool:
    if a is None or b is None:
        return a is b
    return abs(a - b) <= SOUND_SPEED_RTOL * max(a, b)


def pool_points(files: list[SweepFile]) -> tuple[list[PointData], dict]:
    """Points merged by (H, v0), each realisation once by spec hash (first file first).
    Returns the points sorted by (H, v0) and the duplicates left out, per file."""
    seen: set[str] = set()
    parts: dict[tuple[int, int], list[PointData]] = {}
    dups: dict[str, int] = {}
    for f in files:
        n_dup = 0
        for p in f.points:
            hashes = [str(h) for h in p.realisations["spec_hash"]]
            keep = [r for r, h in enumerate(hashes) if not h or h not in seen]
            seen.update(h for h in hashes if h)
            n_dup += len(hashes) - len(keep)
            if keep:
                parts.setdefault(point_key(p.H, p.v0), []).append(p if len(keep) == len(hashes) else p.select(keep))
        dups[f.path] = n_dup
    points = [PointData.concat(v) for _, v in sorted(parts.items())]
    return points, dups


def pool_sweeps(paths) -> Pooled:
    """Read and pool the sweep files of ``paths`` (files or directories; module docstring)."""
    return pool_files([read_file(p) for p in find_sweep_files(paths)])


def pool_files(files: list[SweepFile]) -> Pooled:
    """Pool sweep files already read (:func:`read_file`; module docstring)."""
    version, c = check_consistent(files)
    points, dups = pool_points(files)
    n_dup = int(sum(dups.values()))
    log.info(
        "pooled %d files: %d points, %d realisations (%d duplicates left out)",
        len(files),
        len(points),
        sum(p.n_realisations for p in points),
        n_dup,
    )
    return Pooled(
        points=points, files=files, model_version=version, sound_speed=c, n_duplicates=n_dup, duplicates_by_file=dups
    )
