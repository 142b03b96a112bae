"""ParaView (VTK XML) output of DEM snapshots: particles, beams and time series.

Pure NumPy writer of VTK XML ``UnstructuredGrid`` files (``.vtu``, format version 1.0,
little-endian, ``header_type="UInt64"``, data in an appended block, raw binary by default
or base64) and of ``.pvd`` time collections.  No dependency beyond NumPy.

Layout written by :class:`fraglab.engine.io.vtk_snapshots.SnapshotWriter` (one folder per realisation)::

    particles.pvd                 time series of the particles (one part)
    beams.pvd                     time series of the beams (one part)
    particles_0000.vtu ...        VTK_VERTEX cells, point data radius, velocity,
                                  fragment_id [, angular_velocity]
    beams_0000.vtu ...            VTK_LINE cells between particle centres, cell data
                                  strain, intact (0/1)
    reassembled_particles.vtu     final state drawn at the initial positions
    reassembled_beams.vtu

Particles and beams are kept in *separate* ``.pvd`` files (as YADE's ``VTKRecorder`` writes
spheres and interactions separately) so ParaView gives each its own pipeline source and
representation.  All paths in the ``.pvd`` files are relative, so the folder can be moved.

ParaView recipe: open ``particles.pvd``, then either use the *Point Gaussian*
representation (Gaussian radius / scale array ``radius``, shader "Sphere") or apply the
*Glyph* filter (Glyph Type Sphere, Scale Array ``radius``, Scale Factor 2 because the glyph
sphere has radius 0.5) and colour by ``fragment_id``; open ``beams.pvd`` and apply
*Threshold* on ``intact`` (0..0 shows broken beams, 1..1 intact ones), colour by ``strain``.
"""

from __future__ import annotations

import base64
import math
import os
from pathlib import Path
from typing import Iterable, Mapping
from xml.sax.saxutils import quoteattr

import numpy as np

__all__ = [
    "VTK_VERTEX",
    "VTK_LINE",
    "write_particles_vtu",
    "write_beams_vtu",
]

#: VTK cell type codes used here.
VTK_VERTEX = 1
VTK_LINE = 3

_VTK_TYPES = {
    np.dtype("<f8"): "Float64",
    np.dtype("<f4"): "Float32",
    np.dtype("<i8"): "Int64",
    np.dtype("<i4"): "Int32",
    np.dtype("<u1"): "UInt8",
    np.dtype("<i1"): "Int8",
}
_HEADER = np.dtype("<u8")  # header_type="UInt64": byte count before each appended block


# --------------------------------------------------------------------------- validation


def _float_array(name: str, a, shape: tuple) -> np.ndarray:
    """Return ``a`` as little-endian float64 of ``shape`` (``-1`` = any), else ValueError."""
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array: {exc}") from None
    _check_shape(name, arr, shape)
    return np.ascontiguousarray(arr, dtype="<f8")


def _int_array(name: str, a, n: int) -> np.ndarray:
    arr = np.asarray(a)
    if arr.dtype == bool or arr.size == 0:
        arr = arr.astype(np.int64)
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must be an integer array, got dtype {arr.dtype}")
    _check_shape(name, arr, (n,))
    return np.ascontiguousarray(arr, dtype="<i8")


def _check_shape(name: str, arr: np.ndarray, shape: tuple) -> None:
    ok = arr.ndim == len(shape) and all(s == -1 or s == t for s, t in zip(shape, arr.shape))
    if not ok:
        want = "(" + ", ".join("N" if s == -1 else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
        raise ValueError(f"{name} has shape {arr.shape}, expected {want}")


def _points(pos) -> np.ndarray:
    return _float_array("pos", pos, (-1, 3))


def _bool01(name: str, a, n: int) -> np.ndarray:
    arr = np.asarray(a)
    _check_shape(name, arr, (n,))
    if arr.dtype != bool:
        if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
            raise ValueError(f"{name} must be bool or 0/1, got dtype {arr.dtype}")
        if arr.size and not np.all((arr == 0) | (arr == 1)):
            raise ValueError(f"{name} must contain only 0/1 (or bool) values")
    return np.ascontiguousarray(arr, dtype="<u1")


def _extra(kind: str, data: Mapping | None, n: int, taken: Iterable[str]) -> list:
    """Validate user-supplied extra arrays (``{name: (n,) or (n, k)}``)."""
    out = []
    taken = set(taken)
    for key, val in (data or {}).items():
        if not isinstance(key, str) or not key or key in taken:
            raise ValueError(f"{kind} name {key!r} is empty, not a string or already used")
        arr = np.asarray(val)
        if arr.dtype == bool:
            arr = arr.astype(np.uint8)
        if arr.ndim not in (1, 2) or arr.shape[0] != n:
            raise ValueError(f"{kind}[{key!r}] has shape {arr.shape}, expected ({n},) or ({n}, k)")
        if np.issubdtype(arr.dtype, np.floating):
            arr = arr.astype("<f8")
        elif np.issubdtype(arr.dtype, np.integer):
            arr = arr.astype("<u1" if arr.dtype == np.uint8 else "<i8")
        else:
            raise ValueError(f"{kind}[{key!r}] must be numeric, got dtype {arr.dtype}")
        out.append((key, np.ascontiguousarray(arr)))
        taken.add(key)
    return out


# --------------------------------------------------------------------------- VTU writer


def atomic_write(path: Path, payload: bytes) -> None:
    """Write via a temporary file + rename, so a reader never sees a half-written file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        fh.write(payload)
    os.replace(tmp, path)


#: points, connectivity, offsets, cell type, point data, cell data: the geometry of one .vtu
VtuArgs = tuple[np.ndarray, np.ndarray, np.ndarray, int, list, list]


def write_vtu(
    path,
    points: np.ndarray,
    connectivity: np.ndarray,
    offsets: np.ndarray,
    cell_type: int,
    point_data: list,
    cell_data: list,
    time,
    encoding: str,
) -> None:
    if encoding not in ("raw", "base64"):
        raise ValueError(f"encoding must be 'raw' or 'base64', got {encoding!r}")
    ncells = len(offsets)
    blocks: list[bytes] = []
    pos = 0

    def array(name: str | None, arr: np.ndarray, extra: str = "") -> str:
        nonlocal pos
        ncomp = 1 if arr.ndim == 1 else arr.shape[1]
        data = np.ascontiguousarray(arr).tobytes()
        header = np.array([len(data)], dtype=_HEADER).tobytes()
        if encoding == "raw":
            block = header + data
        else:  # VTK encodes the header and the data as two separate base64 streams
            block = base64.b64encode(header) + base64.b64encode(data)
        attrs = f'type="{_VTK_TYPES[arr.dtype]}"'
        if name is not None:
            attrs += f" Name={quoteattr(name)}"
        attrs += f' NumberOfComponents="{ncomp}"{extra} format="appended" offset="{pos}"'
        blocks.append(block)
        pos += len(block)
        return f"        <DataArray {attrs}/>\n"

    xml = [
        '<?xml version="1.0"?>\n',
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64">\n',
        "  <UnstructuredGrid>\n",
    ]
    if time is not None:
        t = float(time)
        if not math.isfinite(t):
            raise ValueError(f"time must be finite, got {time!r}")
        xml += [
            "    <FieldData>\n",
            array("TimeValue", np.array([t], dtype="<f8"), ' NumberOfTuples="1"'),
            "    </FieldData>\n",
        ]
    xml.append(f'    <Piece NumberOfPoints="{len(points)}" NumberOfCells="{ncells}">\n')
    for tag, items in (("PointData", point_data), ("CellData", cell_data)):
        if items:
            xml.append(f"      <{tag}>\n")
            xml += [array(name, arr) for name, arr in items]
            xml.append(f"      </{tag}>\n")
    xml += [
        "      <Points>\n",
        array("Points", points),
        "      </Points>\n",
        "      <Cells>\n",
        array("connectivity", connectivity),
        array("offsets", offsets),
        array("types", np.full(ncells, cell_type, dtype="<u1")),
        "      </Cells>\n",
        "    </Piece>\n",
        "  </UnstructuredGrid>\n",
        f'  <AppendedData encoding="{encoding}">\n   _',
    ]
    tail = "\n  </AppendedData>\n</VTKFile>\n"
    atomic_write(Path(path), "".join(xml).encode() + b"".join(blocks) + tail.encode())


def particle_args(pos, radius, velocity, fragment_id, omega, point_data) -> VtuArgs:
    """Validate particle arrays; return the arguments of :func:`write_vtu` (no file I/O)."""
    pts = _points(pos)
    n = len(pts)
    data = [("radius", _float_array("radius", radius, (n,)))]
    if velocity is not None:
        data.append(("velocity", _float_array("velocity", velocity, (n, 3))))
    data.append(("fragment_id", _int_array("fragment_id", fragment_id, n)))
    if omega is not None:
        data.append(("angular_velocity", _float_array("omega", omega, (n, 3))))
    data += _extra("point_data", point_data, n, [k for k, _ in data])
    idx = np.arange(n, dtype="<i8")
    return pts, idx, idx + 1, VTK_VERTEX, data, []


def write_particles_vtu(
    path,
    pos,
    radius,
    velocity,
    fragment_id,
    omega=None,
    *,
    point_data: Mapping | None = None,
    time: float | None = None,
    encoding: str = "raw",
) -> None:
    """Write particles as a ``.vtu`` of VTK_VERTEX cells (one per particle centre).

    In ParaView show them with the *Point Gaussian* representation (scale array ``radius``)
    or the *Glyph* filter (Sphere, Scale Array ``radius``, Scale Factor 2: the glyph sphere
    has radius 0.5); colour by ``fragment_id``.

    Parameters
    ----------
    path : str or Path
        Output file (``.vtu``), written atomically (temporary file + rename).
    pos : (N, 3) float
        Particle centres, stored as the points (Float64).
    radius : (N,) float
        Point data ``radius`` (radius, not diameter).
    velocity : (N, 3) float
        Point data ``velocity``.
    fragment_id : (N,) int
        Point data ``fragment_id`` (Int64).
    omega : (N, 3) float, optional
        Point data ``angular_velocity``.
    point_data : mapping of str to (N,) or (N, k) array, optional
        Extra point arrays (float -> Float64, int -> Int64, bool/uint8 -> UInt8).
    time : float, optional
        Stored as field data ``TimeValue`` (read by ParaView for file series).
    encoding : {"raw", "base64"}
        Appended data encoding; ``raw`` is smaller, ``base64`` keeps the file valid XML.

    Raises
    ------
    ValueError
        If an array has the wrong shape or type; the message names the argument.
    """
    write_vtu(path, *particle_args(pos, radius, velocity, fragment_id, omega, point_data), time, encoding)


def beam_index(beam_i, beam_j, n: int | None) -> np.ndarray:
    bi = _int_array("beam_i", beam_i, -1)
    bj = _int_array("beam_j", beam_j, len(bi))
    for name, b in (("beam_i", bi), ("beam_j", bj)):
        if b.size and (b.min() < 0 or (n is not None and b.max() >= n)):
            raise ValueError(f"{name} has indices outside [0, {n if n is not None else 'N'})")
    return np.ascontiguousarray(np.stack([bi, bj], axis=1).reshape(-1), dtype="<i8")


def write_beams_vtu(
    path,
    pos,
    beam_i,
    beam_j,
    strain,
    intact,
    *,
    cell_data: Mapping | None = None,
    time: float | None = None,
    encoding: str = "raw",
) -> None:
    """Write beams as a ``.vtu`` of VTK_LINE cells between particle centres.

    The points are all particle centres (same order as :func:`write_particles_vtu`); cell
    ``b`` joins points ``beam_i[b]`` and ``beam_j[b]``.  In ParaView use *Threshold* on
    ``intact`` to show broken (0) or intact (1) beams.

    Parameters
    ----------
    path : str or Path
        Output file (``.vtu``), written atomically.
    pos : (N, 3) float
        Particle centres.
    beam_i, beam_j : (B,) int
        Particle indices of the two ends, in ``[0, N)``.
    strain : (B,) float
        Cell data ``strain`` (Float64).
    intact : (B,) bool or 0/1
        Cell data ``intact`` (UInt8, 1 = intact, 0 = broken).
    cell_data : mapping of str to (B,) or (B, k) array, optional
        Extra cell arrays (e.g. ``damage``, ``force``).
    time : float, optional
        Stored as field data ``TimeValue``.
    encoding : {"raw", "base64"}
        Appended data encoding.

    Raises
    ------
    ValueError
        If an array has the wrong shape, type or an index is out of range.
    """
    write_vtu(path, *beam_args(pos, beam_i, beam_j, strain, intact, cell_data), time, encoding)


def beam_args(pos, beam_i, beam_j, strain, intact, cell_data) -> VtuArgs:
    """Validate beam arrays; return the arguments of :func:`write_vtu` (no file I/O)."""
    pts = _points(pos)
    conn = beam_index(beam_i, beam_j, len(pts))
    nb = len(conn) // 2
    data = [("strain", _float_array("strain", strain, (nb,))), ("intact", _bool01("intact", intact, nb))]
    data += _extra("cell_data", cell_data, nb, ["strain", "intact"])
    offsets = 2 * np.arange(1, nb + 1, dtype="<i8")
    return pts, conn, offsets, VTK_LINE, [], data
