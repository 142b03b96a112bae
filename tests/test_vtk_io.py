"""Tests of fraglab.engine.io.vtk_io: files are decoded independently (xml.etree + numpy)."""

import base64
import os
import shutil
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from fraglab.engine.io import vtk_io
from fraglab.engine.io.vtk_io import write_beams_vtu, write_particles_vtu
from fraglab.engine.io.vtk_snapshots import SnapshotWriter, write_pvd

NUMPY_OF = {"Float64": "<f8", "Float32": "<f4", "Int64": "<i8", "Int32": "<i4", "UInt8": "<u1", "Int8": "<i1"}

# tiny hand-made system: 4 particles, 3 beams
POS = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.9, 0.0], [0.5, 0.3, 0.8]])
RAD = np.array([0.5, 0.45, 0.55, 0.4])
VEL = np.array([[1.0, 2.0, 3.0], [-1.0, 0.0, 0.5], [0.0, 0.0, -7.25], [1e-9, 2e9, 3.0]])
OMEGA = np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.3], [-1.0, -2.0, -3.0]])
FID = np.array([0, 0, 1, 2], dtype=np.int32)
BI = np.array([0, 1, 0])
BJ = np.array([1, 2, 3])
STRAIN = np.array([1.5e-3, -2.0e-4, 0.0])
INTACT = np.array([True, False, True])


def read_vtu(path):
    """Decode one of our .vtu files: returns (xml root, {(section, name): array})."""
    raw = open(path, "rb").read()
    start = raw.index(b"<AppendedData")
    head = raw[:start] + b"</VTKFile>"
    root = ET.fromstring(head)
    assert root.get("type") == "UnstructuredGrid"
    assert root.get("version") == "1.0"
    assert root.get("byte_order") == "LittleEndian"
    assert root.get("header_type") == "UInt64"
    tag_end = raw.index(b">", start)
    encoding = ET.fromstring(raw[start:tag_end] + b"/>").get("encoding")
    data_start = raw.index(b"_", tag_end) + 1
    data_end = raw.rindex(b"</AppendedData>")
    blob = raw[data_start:data_end].rstrip(b"\n ")
    arrays = {}
    for parent in root.iter():
        for da in parent.findall("DataArray"):
            assert da.get("format") == "appended"
            off = int(da.get("offset"))
            dtype = np.dtype(NUMPY_OF[da.get("type")])
            if encoding == "raw":
                nbytes = int(np.frombuffer(blob[off : off + 8], "<u8")[0])
                data = blob[off + 8 : off + 8 + nbytes]
            else:
                assert encoding == "base64"
                nbytes = int(np.frombuffer(base64.b64decode(blob[off : off + 12]), "<u8")[0])
                nchar = 4 * ((nbytes + 2) // 3)
                data = base64.b64decode(blob[off + 12 : off + 12 + nchar])
                assert len(data) == nbytes
            arr = np.frombuffer(data, dtype)
            ncomp = int(da.get("NumberOfComponents", "1"))
            if ncomp > 1:
                arr = arr.reshape(-1, ncomp)
            arrays[(parent.tag, da.get("Name"))] = arr
    piece = root.find("UnstructuredGrid/Piece")
    return root, piece, arrays


def read_pvd(path):
    root = ET.parse(path).getroot()
    assert root.get("type") == "Collection"
    return [
        (float(d.get("timestep")), d.get("file"), int(d.get("part")))
        for d in root.find("Collection").findall("DataSet")
    ]


def check_particles(path, pos, rad, fid, vel=None, omega=None, time=None):
    root, piece, a = read_vtu(path)
    n = len(pos)
    assert int(piece.get("NumberOfPoints")) == n and int(piece.get("NumberOfCells")) == n
    np.testing.assert_array_equal(a[("Points", "Points")], pos)
    assert a[("Cells", "types")].dtype == np.uint8
    np.testing.assert_array_equal(a[("Cells", "types")], np.full(n, vtk_io.VTK_VERTEX))
    np.testing.assert_array_equal(a[("Cells", "connectivity")], np.arange(n))
    np.testing.assert_array_equal(a[("Cells", "offsets")], np.arange(1, n + 1))
    np.testing.assert_array_equal(a[("PointData", "radius")], rad)
    assert a[("PointData", "fragment_id")].dtype == np.int64
    np.testing.assert_array_equal(a[("PointData", "fragment_id")], fid)
    names = {k[1] for k in a if k[0] == "PointData"}
    if vel is None:
        assert "velocity" not in names
    else:
        np.testing.assert_array_equal(a[("PointData", "velocity")], vel)
    if omega is None:
        assert "angular_velocity" not in names
    else:
        np.testing.assert_array_equal(a[("PointData", "angular_velocity")], omega)
    if time is None:
        assert ("FieldData", "TimeValue") not in a
    else:
        assert a[("FieldData", "TimeValue")].tolist() == [time]
    return a


def check_beams(path, pos, bi, bj, strain, intact, time=None):
    root, piece, a = read_vtu(path)
    assert int(piece.get("NumberOfPoints")) == len(pos)
    assert int(piece.get("NumberOfCells")) == len(bi)
    np.testing.assert_array_equal(a[("Points", "Points")], pos)
    np.testing.assert_array_equal(a[("Cells", "types")], np.full(len(bi), vtk_io.VTK_LINE))
    np.testing.assert_array_equal(
        a[("Cells", "connectivity")].reshape(-1, 2), np.stack([bi, bj], axis=1).reshape(-1, 2)
    )
    np.testing.assert_array_equal(a[("Cells", "offsets")], 2 * np.arange(1, len(bi) + 1))
    np.testing.assert_array_equal(a[("CellData", "strain")], strain)
    assert a[("CellData", "intact")].dtype == np.uint8
    np.testing.assert_array_equal(a[("CellData", "intact")], np.asarray(intact, dtype=np.uint8))
    assert not any(k[0] == "PointData" for k in a)
    if time is not None:
        assert a[("FieldData", "TimeValue")].tolist() == [time]
    return a


@pytest.mark.parametrize("encoding", ["raw", "base64"])
def test_particles_roundtrip(tmp_path, encoding):
    p = tmp_path / "p.vtu"
    write_particles_vtu(p, POS, RAD, VEL, FID, omega=OMEGA, time=0.25, encoding=encoding)
    check_particles(p, POS, RAD, FID, vel=VEL, omega=OMEGA, time=0.25)
    if encoding == "base64":  # then the whole file is plain XML
        ET.parse(p)


def test_particles_without_omega_and_extra_point_data(tmp_path):
    p = tmp_path / "p.vtu"
    mass = np.array([1.0, 2.0, 3.0, 4.0])
    write_particles_vtu(
        p,
        POS.tolist(),
        RAD.tolist(),
        VEL,
        FID.tolist(),
        point_data={"mass": mass, "surface": [True, False, False, True]},
    )
    a = check_particles(p, POS, RAD, FID, vel=VEL)
    np.testing.assert_array_equal(a[("PointData", "mass")], mass)
    np.testing.assert_array_equal(a[("PointData", "surface")], [1, 0, 0, 1])


@pytest.mark.parametrize("encoding", ["raw", "base64"])
def test_beams_roundtrip(tmp_path, encoding):
    p = tmp_path / "b.vtu"
    force = np.arange(9.0).reshape(3, 3)
    write_beams_vtu(
        p, POS, BI, BJ, STRAIN, INTACT.astype(np.uint8), cell_data={"force": force}, time=1.5, encoding=encoding
    )
    a = check_beams(p, POS, BI, BJ, STRAIN, INTACT, time=1.5)
    np.testing.assert_array_equal(a[("CellData", "force")], force)


def test_beams_empty(tmp_path):
    p = tmp_path / "b.vtu"
    write_beams_vtu(p, POS, [], [], [], [])
    check_beams(p, POS, np.array([], int), np.array([], int), np.array([]), np.array([], bool))


def test_pvd_relative_paths_and_parts(tmp_path):
    p = tmp_path / "out" / "series.pvd"
    p.parent.mkdir()
    write_pvd(
        p,
        [
            (0.0, "a_0000.vtu", 0),
            (0.1, "sub/b_0000.vtu", 1),
            (1e-5, str(tmp_path / "out" / "sub" / "c.vtu"), 0),
            (np.float64(2.5), tmp_path / "other.vtu", np.int64(2)),
        ],
    )
    assert read_pvd(p) == [
        (0.0, "a_0000.vtu", 0),
        (0.1, "sub/b_0000.vtu", 1),
        (1e-5, "sub/c.vtu", 0),
        (2.5, "../other.vtu", 2),
    ]


@pytest.mark.parametrize(
    "bad",
    [[(0.0, "a.vtu")], [(float("nan"), "a.vtu", 0)], [(0.0, "a.vtu", -1)], [("x", "a.vtu", 0)], [(0.0, "a.vtu", 1.0)]],
)
def test_pvd_bad_entries(tmp_path, bad):
    with pytest.raises(ValueError, match=r"entries\[0\]"):
        write_pvd(tmp_path / "s.pvd", bad)


def test_snapshot_writer_series_and_reassembled(tmp_path):
    d = tmp_path / "run"
    w = SnapshotWriter(d, BI, BJ)
    times = [0.0, 0.5, 1.25]
    for k, t in enumerate(times):
        pos = POS + k * VEL
        intact = INTACT & (k < 2)
        fid = FID + k
        omega = OMEGA if k == 1 else None
        assert w.add(t, pos, RAD, VEL, fid, STRAIN * k, intact, omega=omega) == k
        assert w.count == k + 1
        assert read_pvd(d / "particles.pvd") == [
            (tt, f"particles_{i:04d}.vtu", 0) for i, tt in enumerate(times[: k + 1])
        ]
        assert read_pvd(d / "beams.pvd") == [(tt, f"beams_{i:04d}.vtu", 0) for i, tt in enumerate(times[: k + 1])]
        check_particles(d / f"particles_{k:04d}.vtu", pos, RAD, fid, vel=VEL, omega=omega, time=t)
        check_beams(d / f"beams_{k:04d}.vtu", pos, BI, BJ, STRAIN * k, intact, time=t)
    w.add_reassembled(POS, RAD, FID, STRAIN, [0, 0, 1])
    check_particles(d / "reassembled_particles.vtu", POS, RAD, FID)
    check_beams(d / "reassembled_beams.vtu", POS, BI, BJ, STRAIN, [0, 0, 1])
    assert not list(d.glob("*.tmp"))
    # the folder can be moved: the pvd still resolves its files
    moved = shutil.move(str(d), str(tmp_path / "moved"))
    for name in ("particles.pvd", "beams.pvd"):
        for _, f, _ in read_pvd(os.path.join(moved, name)):
            assert os.path.isfile(os.path.join(moved, f))


def test_snapshot_writer_rejects_bad_time_and_sizes(tmp_path):
    w = SnapshotWriter(tmp_path, BI, BJ)
    w.add(1.0, POS, RAD, VEL, FID, STRAIN, INTACT)
    with pytest.raises(ValueError, match="previous"):
        w.add(1.0, POS, RAD, VEL, FID, STRAIN, INTACT)
    with pytest.raises(ValueError, match="finite"):
        w.add(float("inf"), POS, RAD, VEL, FID, STRAIN, INTACT)
    with pytest.raises(ValueError, match="strain"):
        w.add(2.0, POS, RAD, VEL, FID, STRAIN[:2], INTACT)
    with pytest.raises(ValueError, match="beam_j"):  # index 3 needs 4 particles
        w.add(2.0, POS[:3], RAD[:3], VEL[:3], FID[:3], STRAIN, INTACT)
    with pytest.raises(ValueError, match="fragment_id"):
        w.add_reassembled(POS, RAD, FID[:2], STRAIN, INTACT)
    with pytest.raises(ValueError, match="beam_j"):
        SnapshotWriter(tmp_path, BI, BJ[:2])
    assert w.count == 1
    # rejected calls wrote nothing and left the series unchanged
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "beams.pvd",
        "beams_0000.vtu",
        "particles.pvd",
        "particles_0000.vtu",
    ]
    assert read_pvd(tmp_path / "particles.pvd") == [(1.0, "particles_0000.vtu", 0)]


@pytest.mark.parametrize(
    "arg, kwargs",
    [
        ("pos", dict(pos=POS[:, :2])),
        ("radius", dict(radius=RAD[:3])),
        ("velocity", dict(velocity=VEL[:3])),
        ("fragment_id", dict(fragment_id=FID[:3])),
        ("fragment_id", dict(fragment_id=FID.astype(float))),
        ("omega", dict(omega=OMEGA[:, :2])),
        ("point_data", dict(point_data={"mass": np.ones(3)})),
    ],
)
def test_particles_bad_input_names_argument(tmp_path, arg, kwargs):
    args = dict(pos=POS, radius=RAD, velocity=VEL, fragment_id=FID, omega=OMEGA)
    args.update(kwargs)
    with pytest.raises(ValueError, match=arg):
        write_particles_vtu(tmp_path / "p.vtu", **args)
    assert not (tmp_path / "p.vtu").exists()


@pytest.mark.parametrize(
    "arg, kwargs",
    [
        ("pos", dict(pos=POS.ravel())),
        ("beam_j", dict(beam_j=BJ[:2])),
        ("beam_i", dict(beam_i=BI + 10)),
        ("beam_j", dict(beam_j=BJ - 5)),
        ("beam_i", dict(beam_i=BI.astype(float))),
        ("strain", dict(strain=STRAIN[:2])),
        ("intact", dict(intact=INTACT[:2])),
        ("intact", dict(intact=[0, 2, 1])),
    ],
)
def test_beams_bad_input_names_argument(tmp_path, arg, kwargs):
    args = dict(pos=POS, beam_i=BI, beam_j=BJ, strain=STRAIN, intact=INTACT)
    args.update(kwargs)
    with pytest.raises(ValueError, match=arg):
        write_beams_vtu(tmp_path / "b.vtu", **args)


def test_bad_encoding(tmp_path):
    with pytest.raises(ValueError, match="encoding"):
        write_particles_vtu(tmp_path / "p.vtu", POS, RAD, VEL, FID, encoding="ascii")
    with pytest.raises(ValueError, match="encoding"):
        SnapshotWriter(tmp_path, BI, BJ, encoding="zlib")


@pytest.mark.parametrize("encoding", ["raw", "base64"])
def test_vtk_reader_optional(tmp_path, encoding):
    """If the ``vtk`` package is installed, VTK's own reader must read the files."""
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    w = SnapshotWriter(tmp_path, BI, BJ, encoding=encoding)
    w.add(0.75, POS, RAD, VEL, FID, STRAIN, INTACT, omega=OMEGA)

    write_beams_vtu(tmp_path / "empty.vtu", POS, [], [], [], [], encoding=encoding)

    def load(name):
        r = vtk.vtkXMLUnstructuredGridReader()
        events = []
        for ev in ("ErrorEvent", "WarningEvent"):
            r.AddObserver(ev, lambda obj, e: events.append(e))
        r.SetFileName(str(tmp_path / name))
        r.Update()
        assert events == [], f"VTK reported {events} reading {name}"
        return r.GetOutput()

    g = load("empty.vtu")
    assert g.GetNumberOfPoints() == 4 and g.GetNumberOfCells() == 0

    g = load("particles_0000.vtu")
    assert g.GetNumberOfPoints() == 4 and g.GetNumberOfCells() == 4
    assert {g.GetCellType(i) for i in range(4)} == {vtk.VTK_VERTEX}
    np.testing.assert_array_equal(vtk_to_numpy(g.GetPoints().GetData()), POS)
    pd = g.GetPointData()
    np.testing.assert_array_equal(vtk_to_numpy(pd.GetArray("radius")), RAD)
    np.testing.assert_array_equal(vtk_to_numpy(pd.GetArray("velocity")), VEL)
    np.testing.assert_array_equal(vtk_to_numpy(pd.GetArray("fragment_id")), FID)
    np.testing.assert_array_equal(vtk_to_numpy(pd.GetArray("angular_velocity")), OMEGA)
    assert vtk_to_numpy(g.GetFieldData().GetArray("TimeValue")).tolist() == [0.75]

    g = load("beams_0000.vtu")
    assert g.GetNumberOfCells() == 3
    assert {g.GetCellType(i) for i in range(3)} == {vtk.VTK_LINE}
    for b in range(3):
        c = g.GetCell(b)
        assert (c.GetPointId(0), c.GetPointId(1)) == (BI[b], BJ[b])
    np.testing.assert_array_equal(vtk_to_numpy(g.GetCellData().GetArray("strain")), STRAIN)
    np.testing.assert_array_equal(vtk_to_numpy(g.GetCellData().GetArray("intact")), INTACT)
