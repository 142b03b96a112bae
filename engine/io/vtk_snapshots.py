"""ParaView snapshots of a running realisation (``fraglab run --vtk DIR``): the numbered
``.vtu`` files of :mod:`fraglab.engine.io.vtk_io` and their ``.pvd`` time collections.

Spheres carry radius, velocity, angular velocity and the fragment id of the
current intact-beam graph; beams are lines with their axial strain and intact
flag; the final state is also written at the original (t = 0) positions, the
"reassembled" sample of docs/model.md 10.6.  Files: see :mod:`fraglab.engine.io.vtk_io`.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Iterable, Mapping, Sequence
from xml.sax.saxutils import quoteattr

import numpy as np

from ..model.fragments import components
from .vtk_io import atomic_write, beam_args, beam_index, particle_args, write_vtu

# --------------------------------------------------------------------------- PVD


def write_pvd(path, entries: Iterable[Sequence]) -> None:
    """Write a ``.pvd`` collection so ParaView loads the files as one time series.

    Parameters
    ----------
    path : str or Path
        Output ``.pvd`` file, written atomically.
    entries : iterable of (time, file, part)
        ``time`` float (finite), ``file`` path of a ``.vtu`` *relative to the folder of
        ``path``* (an absolute path is converted to a relative one), ``part`` int >= 0
        (datasets with the same time and different parts are shown together).  Order is
        kept; ParaView sorts by time.

    Raises
    ------
    ValueError
        If an entry is malformed (not a triple, non-finite time, negative part).
    """
    path = Path(path)
    base = path.parent.resolve()
    lines = [
        '<?xml version="1.0"?>\n',
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n',
        "  <Collection>\n",
    ]
    for k, entry in enumerate(entries):
        try:
            t, fname, part = entry
        except (TypeError, ValueError):
            raise ValueError(f"entries[{k}] must be (time, file, part), got {entry!r}") from None
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise ValueError(f"entries[{k}] time {t!r} is not a number") from None
        if not math.isfinite(t):
            raise ValueError(f"entries[{k}] time must be finite, got {t!r}")
        if isinstance(part, bool) or not isinstance(part, (int, np.integer)) or part < 0:
            raise ValueError(f"entries[{k}] part must be an int >= 0, got {part!r}")
        f = Path(fname)
        if f.is_absolute():
            f = Path(os.path.relpath(f, base))
        lines.append(f'    <DataSet timestep="{t!r}" group="" part="{int(part)}" file={quoteattr(f.as_posix())}/>\n')
    lines += ["  </Collection>\n", "</VTKFile>\n"]
    atomic_write(path, "".join(lines).encode())


# --------------------------------------------------------------------------- snapshots


class SnapshotWriter:
    """Write numbered particle/beam snapshots of one realisation and keep the ``.pvd`` current.

    Each :meth:`add` writes ``particles_NNNN.vtu`` and ``beams_NNNN.vtu`` (NNNN = 0000,
    0001, ...) and rewrites ``particles.pvd`` and ``beams.pvd`` (separate collections, part
    0 each, relative paths), so the run can be watched in ParaView while it goes on.

    Parameters
    ----------
    directory : str or Path
        Output folder, created if missing.  Existing snapshot files are overwritten.
    beam_i, beam_j : (B,) int
        Beam end indices, fixed for the whole run.
    encoding : {"raw", "base64"}
        Appended data encoding of the ``.vtu`` files.
    """

    def __init__(self, directory, beam_i, beam_j, *, encoding: str = "raw"):
        if encoding not in ("raw", "base64"):
            raise ValueError(f"encoding must be 'raw' or 'base64', got {encoding!r}")
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self._conn = beam_index(beam_i, beam_j, None)
        self.beam_i = self._conn[0::2].copy()
        self.beam_j = self._conn[1::2].copy()
        self.encoding = encoding
        self.times: list[float] = []

    @property
    def count(self) -> int:
        """Number of snapshots written by :meth:`add`."""
        return len(self.times)

    def add(
        self,
        t,
        pos,
        radius,
        velocity,
        fragment_id,
        strain,
        intact,
        omega=None,
        *,
        point_data: Mapping | None = None,
        cell_data: Mapping | None = None,
    ) -> int:
        """Write snapshot number :attr:`count` at time ``t`` and update both ``.pvd`` files.

        Parameters
        ----------
        t : float
            Simulation time; must be finite and larger than the previous snapshot's.
        pos, radius, velocity, fragment_id, omega, point_data
            As in :func:`write_particles_vtu`.
        strain, intact, cell_data
            As in :func:`write_beams_vtu` (one value per beam given at construction).

        Returns
        -------
        int
            The snapshot index NNNN.
        """
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise ValueError(f"t must be a number, got {t!r}") from None
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t!r}")
        if self.times and t <= self.times[-1]:
            raise ValueError(f"t = {t!r} must be larger than the previous snapshot time {self.times[-1]!r}")
        k = len(self.times)
        # validate everything before writing anything: a rejected call leaves no file behind
        parts = particle_args(pos, radius, velocity, fragment_id, omega, point_data)
        beams = beam_args(pos, self.beam_i, self.beam_j, strain, intact, cell_data)
        write_vtu(self.directory / f"particles_{k:04d}.vtu", *parts, t, self.encoding)
        write_vtu(self.directory / f"beams_{k:04d}.vtu", *beams, t, self.encoding)
        self.times.append(t)
        for prefix in ("particles", "beams"):
            write_pvd(
                self.directory / f"{prefix}.pvd", [(tk, f"{prefix}_{i:04d}.vtu", 0) for i, tk in enumerate(self.times)]
            )
        return k

    def add_reassembled(self, pos0, radius, fragment_id, strain, intact) -> None:
        """Write the final state at the initial positions (fragments shown in place).

        Writes ``reassembled_particles.vtu`` (point data ``radius``, ``fragment_id``; no
        velocity) and ``reassembled_beams.vtu`` (cell data ``strain``, ``intact``), not
        part of the ``.pvd`` time series.

        Parameters
        ----------
        pos0 : (N, 3) float
            Initial particle centres.
        radius, fragment_id
            Final particle radius and fragment label, as in :func:`write_particles_vtu`.
        strain, intact
            Final beam strain and intact flag, as in :func:`write_beams_vtu`.
        """
        parts = particle_args(pos0, radius, None, fragment_id, None, None)
        beams = beam_args(pos0, self.beam_i, self.beam_j, strain, intact, None)
        write_vtu(self.directory / "reassembled_particles.vtu", *parts, None, self.encoding)
        write_vtu(self.directory / "reassembled_beams.vtu", *beams, None, self.encoding)


def beam_strain(pos, beams):
    """Axial strain (l - l_0)/l_0 of every beam at positions ``pos``."""
    return np.linalg.norm(pos[beams.j] - pos[beams.i], axis=1) / beams.l0 - 1.0


def snapshot_callback(directory):
    """The ``snapshot`` callback of :func:`fraglab.engine.run_realisation` that writes VTK snapshots
    to ``directory`` (the final state at the reassembled t = 0 positions too)."""
    writer = {}

    def snap(sim, pos0, final):
        b, p = sim.b, sim.p
        if "w" not in writer:
            writer["w"] = SnapshotWriter(directory, b.i, b.j)
        labels = components(p.n, b.i, b.j, b.intact)
        strain = beam_strain(p.pos, b)
        w = writer["w"]
        if not w.times or sim.t > w.times[-1]:
            w.add(sim.t, p.pos, p.radius, p.vel, labels, strain, b.intact, omega=p.omega)
        if final:
            w.add_reassembled(pos0, p.radius, labels, strain, b.intact)

    return snap
