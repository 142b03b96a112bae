"""ParaView snapshots of a running realisation (``fraglab run --vtk DIR``).

Spheres carry radius, velocity, angular velocity and the fragment id of the
current intact-beam graph; beams are lines with their axial strain and intact
flag; the final state is also written at the original (t = 0) positions, the
"reassembled" sample of docs/model.md 10.6.  Files: see :mod:`fraglab.engine.vtk_io`.
"""

from __future__ import annotations

import numpy as np

from .fragments import components
from .realisation import run_realisation
from .vtk_io import SnapshotWriter


def beam_strain(pos, beams):
    """Axial strain (l - l_0)/l_0 of every beam at positions ``pos``."""
    return np.linalg.norm(pos[beams.j] - pos[beams.i], axis=1) / beams.l0 - 1.0


def run_with_snapshots(spec, directory, every=500, progress=None):
    """``run_realisation`` writing VTK snapshots to ``directory``."""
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

    return run_realisation(spec, progress=progress, snapshot=snap, snapshot_every=every)
