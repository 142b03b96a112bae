"""Tests of ``fraglab run`` (cli/run_cmd.py).

The first realisation in a process compiles the Numba kernels, so the module runs one
tiny realisation (with --json, --out and --vtk together) and shares its outputs.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest
from fraglab.cli.main import main

TINY = [
    "run",
    "--L",
    "6",
    "--H",
    "3",
    "--v0",
    "0.3",
    "--sound-speed",
    "1.5",
    "--seed",
    "1",
    "--json",
    "--max-steps",
    "3000",
]


def _call(argv):
    """main(argv) as an exit code, whether it returns or raises SystemExit."""
    try:
        return main(argv)
    except SystemExit as e:
        return e.code


# --------------------------------------------------------------------------------------
# bad arguments: non-zero exit, one-line error naming the argument
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, name",
    [
        (["--L", "-1"], "--L"),
        (["--v0", "0"], "--v0"),
        (["--H", "9", "--L", "8"], "--H"),
        (["--bogus"], "--bogus"),
        (["--L", "abc"], "--L"),
        (["--seed", "-2"], "--seed"),
    ],
)
def test_bad_arguments(capsys, argv, name):
    rc = _call(["run", *argv])
    out, err = capsys.readouterr()
    assert rc not in (0, None)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("fraglab: error:")
    assert name in lines[0]
    assert out == ""


@pytest.mark.parametrize("v0", ["-0.1", "0", "7"])
def test_v0_out_of_range_names_the_spec_range(capsys, v0):
    """Every v0 outside the spec's bound gets the same message with the whole range, as the
    sweep and the service give it (fraglab.engine.spec.V0_BOUND)."""
    from fraglab.engine.spec import V0_BOUND

    assert _call(["run", "--v0", v0]) == 2
    assert f"--v0 = {v0} is out of range: must be {V0_BOUND.text()}" in capsys.readouterr().err


def test_bad_argument_via_subprocess(tmp_path):
    """The installed entry point: exit status 2 and a one-line error on stderr."""
    exe = os.path.join(os.path.dirname(sys.executable), "fraglab")
    cmd = [exe] if os.access(exe, os.X_OK) else [sys.executable, "-m", "fraglab.cli.main"]
    p = subprocess.run([*cmd, "run", "--v0", "0"], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "--v0" in lines[0] and lines[0].startswith("fraglab: error:")
    assert p.stdout == ""


class Computed(Exception):
    """Raised by the stand-in of run_realisation: the command got as far as computing."""


@pytest.fixture
def computing(monkeypatch):
    def run_realisation(spec, progress=None):
        raise Computed

    monkeypatch.setattr("fraglab.engine.run.realisation.run_realisation", run_realisation)


@pytest.mark.parametrize("kind", ["file", "directory"])
def test_out_is_not_replaced_without_overwrite(kind, computing, tmp_path, capsys):
    """An existing --out is refused before anything is computed, as `fraglab sweep` refuses a file
    it cannot resume (issue 38 item 3); a directory is never a --out."""
    out = tmp_path / "one.h5"
    if kind == "file":
        out.write_bytes(b"an earlier run")
        want = f"fraglab: error: --out {out}: exists; choose another path or pass --overwrite"
    else:
        out.mkdir()
        want = f"fraglab: error: --out {out} is a directory: give the name of a file"
    assert _call([*TINY, "--out", str(out)] + (["--overwrite"] if kind == "directory" else [])) == 2
    assert capsys.readouterr().err.strip().splitlines() == [want]
    assert kind == "directory" or out.read_bytes() == b"an earlier run"


def test_overwrite_replaces_the_out_of_run(tiny_run, tmp_path, capsys):
    """(After the module's tiny run, which has compiled the kernels.)"""
    out = tmp_path / "one.h5"
    out.write_bytes(b"an earlier run")
    assert _call([*TINY, "--out", str(out), "--overwrite", "--no-progress"]) == 0, capsys.readouterr().err
    with h5py.File(out, "r") as f:
        assert f.attrs["kind"] == "realisation"


# --------------------------------------------------------------------------------------
# one tiny realisation
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli_run")
    h5 = d / "x.h5"
    vtk = d / "vtk"
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = _call([*TINY, "--out", str(h5), "--vtk", str(vtk)])
    return {"rc": rc, "stdout": out.getvalue(), "stderr": err.getvalue(), "h5": h5, "vtk": vtk}


def test_tiny_run_json(tiny_run):
    assert tiny_run["rc"] == 0, tiny_run["stderr"]
    s = json.loads(tiny_run["stdout"])
    for key in (
        "particles",
        "beams",
        "broken_beams",
        "fragments",
        "largest_fragment_fraction",
        "M2_over_M1",
        "wall_time_s",
    ):
        assert key in s, key
    assert isinstance(s["particles"], int) and s["particles"] > 10
    assert isinstance(s["beams"], int) and s["beams"] > s["particles"]
    assert 0 <= s["broken_beams"] <= s["beams"]
    assert 1 <= s["fragments"] <= s["particles"]
    assert 0 < s["largest_fragment_fraction"] <= 1
    assert s["M2_over_M1"] >= 0
    assert s["wall_time_s"] > 0
    assert s["sound_speed"] == pytest.approx(1.5)
    assert s["seed"] == 1
    assert s["steps"] <= 3000
    assert s["out"] == os.path.abspath(tiny_run["h5"])


def test_tiny_run_hdf5(tiny_run):
    assert tiny_run["rc"] == 0, tiny_run["stderr"]
    s = json.loads(tiny_run["stdout"])
    with h5py.File(tiny_run["h5"], "r") as f:
        assert f.attrs["format"] == "fraglab-sweep"
        groups = list(f["points"])
        assert len(groups) == 1
        g = f["points"][groups[0]]
        assert g.attrs["H"] == pytest.approx(3.0)
        assert g.attrs["v0"] == pytest.approx(0.3)
        for name in (
            "fragment_mass",
            "fragment_size",
            "fragment_class",
            "fragment_bbox",
            "realisation_offsets",
            "M1",
            "M2",
            "M2_over_M1",
        ):
            assert name in g, name
        m = g["fragment_mass"][()]
        size = g["fragment_size"][()]
        cls = g["fragment_class"][()]
        bbox = g["fragment_bbox"][()]
        total = float(g["realisations/total_mass"][0])
        np.testing.assert_array_equal(g["realisation_offsets"][()], [0, m.size])
        assert g["M2_over_M1"][0] == pytest.approx(s["M2_over_M1"], rel=1e-12)
        assert int(g["realisations/n_particles"][0]) == s["particles"]
    assert m.size == size.size == cls.size == bbox.shape[0] == s["fragments"]
    assert m.sum() == pytest.approx(total, rel=1e-12)  # mass conservation
    assert size.sum() == s["particles"]
    assert np.all(np.diff(m) <= 0)  # sorted by decreasing mass
    assert m[0] / total == pytest.approx(s["largest_fragment_fraction"], rel=1e-12)
    assert set(np.unique(cls)) <= {0, 1, 2}
    assert np.all(bbox[:, 0::2] <= bbox[:, 1::2])


def test_tiny_run_vtk(tiny_run):
    assert tiny_run["rc"] == 0, tiny_run["stderr"]
    d = tiny_run["vtk"]
    for name in ("particles.pvd", "beams.pvd", "reassembled_particles.vtu"):
        assert (d / name).is_file(), name
    for pvd in ("particles.pvd", "beams.pvd"):
        root = ET.parse(d / pvd).getroot()
        files = [ds.get("file") for ds in root.iter("DataSet")]
        assert len(files) >= 2  # t = 0 and the final state at least
        for fn in files:
            assert not os.path.isabs(fn)
            assert (d / fn).is_file(), fn
    # the reassembled sample: one point per particle, fragment_id with one value per fragment
    s = json.loads(tiny_run["stdout"])
    arrays, n_points = _read_raw_vtu(d / "reassembled_particles.vtu")
    assert n_points == s["particles"]
    assert arrays["radius"].size == s["particles"]
    fid = arrays["fragment_id"]
    assert fid.size == s["particles"]
    assert np.unique(fid).size == s["fragments"]
    pts = arrays["Points"].reshape(-1, 3)
    with h5py.File(tiny_run["h5"], "r") as f:
        sb = f["points"][list(f["points"])[0]]["realisations/sample_bbox"][0]
    # drawn at the t = 0 positions: the box of the points is the sample box
    np.testing.assert_allclose(
        [pts[:, 0].min(), pts[:, 0].max(), pts[:, 1].min(), pts[:, 1].max(), pts[:, 2].min(), pts[:, 2].max()],
        sb,
        rtol=1e-12,
        atol=1e-12,
    )


def _read_raw_vtu(path):
    """Minimal reader of a .vtu with raw appended data and UInt64 headers."""
    raw = path.read_bytes()
    start = raw.index(b"<AppendedData")
    head = ET.fromstring(raw[:start].decode() + "</VTKFile>")
    assert head.get("header_type") == "UInt64"
    data = raw[raw.index(b"_", start) + 1 :]
    types = {"Float64": "<f8", "Int64": "<i8", "UInt8": "u1", "Float32": "<f4", "Int32": "<i4"}
    out = {}
    for a in head.iter("DataArray"):
        assert a.get("format") == "appended"
        off = int(a.get("offset"))
        nbytes = int(np.frombuffer(data[off : off + 8], "<u8")[0])
        out[a.get("Name")] = np.frombuffer(data[off + 8 : off + 8 + nbytes], types[a.get("type")])
    piece = next(head.iter("Piece"))
    return out, int(piece.get("NumberOfPoints"))


def test_first_run_says_it_measures_c(monkeypatch, capsys):
    """The first `fraglab run` of a material says that it measures c first, shows the
    stages, and reports the measurement's time apart from the run's wall time (issue 23,
    item 4).  The measurement itself (minutes at 30 x 30 x 15) is replaced here by one that
    reports its stages and returns c = 1.5 after a pause of 1 s; its real stages are tested
    in test_soundspeed.py."""
    import time as _time

    from fraglab.engine.run import soundspeed

    def fake_sound_speed(material, sample=None, progress=None):
        for k in range(1, 7):
            if progress is not None:
                progress(k, 6, f"stage {k}")
        _time.sleep(1.0)
        return 1.5

    monkeypatch.setattr(soundspeed, "sound_speed_cached", lambda material, sample=None: False)
    monkeypatch.setattr(soundspeed, "sound_speed", fake_sound_speed)
    argv = ["run", "--L", "6", "--H", "3", "--v0", "0.3", "--seed", "1", "--max-steps", "3000"]
    assert _call(argv) == 0
    cap = capsys.readouterr()
    assert "measuring the sound speed c of this material first" in cap.err
    assert "c = 1.5 sqrt(E_b/rho_p), measured in" in cap.err
    assert "sound speed c        1.5 sqrt(E_b/rho_p), measured first in" in cap.out
    assert _call(argv + ["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["sound_speed_measurement_s"] >= 1.0
