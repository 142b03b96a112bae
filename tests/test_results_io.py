"""The HDF5 results format (docs/results-format.md): round trip, atomic writes, plain readers."""

import json
import os
import shutil
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest
from fraglab.engine import RealisationResult
from fraglab.engine.analysis import point_massdist, realisation_moments, stored
from fraglab.engine.analysis.synthetic import synthetic_point
from fraglab.engine.io import results_io
from fraglab.engine.io.results_io import read_sweep_h5
from fraglab.engine.run.results_file import write_results
from fraglab.engine.version import MODEL_VERSION


def _result(seed, masses, classes=None):
    """A hand-made RealisationResult (masses sorted decreasing as the engine returns them)."""
    m = np.sort(np.asarray(masses, float))[::-1]
    n = m.size
    return RealisationResult(
        spec_hash=f"{seed:064x}",
        model_version=MODEL_VERSION,
        seed=seed,
        n_particles=int(round(m.sum())),
        n_beams=500,
        n_broken=40 + seed,
        n_impacted=3,
        total_mass=float(m.sum()),
        mean_particle_mass=1.0,
        packing_fraction=0.6,
        sound_speed=1.5,
        steps=1234 + seed,
        relaxed=bool(seed % 2),
        stop_reason="relaxed",
        wall_time=0.5 + seed,
        fragment_mass=m,
        fragment_size=np.rint(m).astype(np.int64),
        fragment_class=(np.zeros(n, np.int8) if classes is None else np.asarray(classes, np.int8)),
        fragment_bbox=np.arange(6 * n, dtype=float).reshape(n, 6),
        energy_history=np.zeros((0, 5)),
        break_step=np.zeros(0, np.int64),
        break_beam=np.zeros(0, np.int64),
        break_mode=np.zeros(0, np.int8),
        sample_bbox=(0.0, 6.0, 0.0, 6.0, 0.0, 3.0),
    )


@pytest.fixture
def sweep_points():
    return [
        (3.0, 0.2, [_result(1, [50, 3, 2, 1, 1], [2, 1, 0, 0, 1]), _result(2, [57])]),
        (3.0, 0.4, [_result(3, [20, 10, 10, 5, 5, 3, 2, 2, 1, 1], [1, 1, 0, 0, 0, 2, 0, 0, 1, 0])]),
    ]


def test_round_trip(tmp_path, sweep_points):
    """Everything written comes back: fragments, offsets, per-realisation records, attrs;
    PointData.realisation(r) rebuilds the RealisationResult (without energy/break logs)."""
    path = tmp_path / "s.h5"
    write_results(path, sweep_points, {"sweep_seed": 7, "note": "hello", "grid": {"H": [3.0]}})
    points, attrs = read_sweep_h5(path)
    assert [(p.H, p.v0, p.n_realisations) for p in points] == [(3.0, 0.2, 2), (3.0, 0.4, 1)]
    for p, (_, _, results) in zip(points, sweep_points):
        for r, res in enumerate(results):
            back = p.realisation(r)
            for name in ("fragment_mass", "fragment_size", "fragment_class", "fragment_bbox"):
                np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
            for name in (
                "spec_hash",
                "seed",
                "n_particles",
                "n_beams",
                "n_broken",
                "steps",
                "relaxed",
                "total_mass",
                "mean_particle_mass",
                "sound_speed",
                "stop_reason",
                "wall_time",
                "model_version",
                "sample_bbox",
            ):
                assert getattr(back, name) == getattr(res, name), name
    assert attrs["sweep_seed"] == 7 and attrs["note"] == "hello" and attrs["grid"] == {"H": [3.0]}
    assert attrs["format"] == "fraglab-sweep" and attrs["model_version"] == MODEL_VERSION
    assert attrs["fraglab_version"] and attrs["created"].endswith("+00:00")
    # PointData written again gives the same file content
    write_results(tmp_path / "t.h5", points)
    again, _ = read_sweep_h5(tmp_path / "t.h5")
    np.testing.assert_array_equal(again[1].fragment_mass, points[1].fragment_mass)


def test_plain_h5py_read_without_fraglab(tmp_path, sweep_points):
    """A fresh interpreter that imports only h5py and numpy reads the fixed names and
    recomputes M2/M1 from the raw masses and offsets: realisation 1 of point 0 has
    masses 50, 3, 2, 1, 1 -> M1 = 7, M2 = 15 (largest removed)."""
    path = tmp_path / "s.h5"
    write_results(path, sweep_points)
    code = textwrap.dedent(f"""
        import sys, json, h5py, numpy as np
        assert not any(m.startswith("fraglab") for m in sys.modules)
        with h5py.File({str(path)!r}, "r") as f:
            out = []
            for name in sorted(f["points"]):
                g = f["points"][name]
                off = g["realisation_offsets"][()]
                m = g["fragment_mass"][()]
                md = g["massdist"]
                out.append(dict(H=float(g.attrs["H"]), v0=float(g.attrs["v0"]),
                                M1=g["M1"][()].tolist(), M2=g["M2"][()].tolist(), m_max=g["m_max"][()].tolist(),
                                first=m[off[0]:off[1]].tolist(), edges=len(md["bin_edges"]), p=len(md["p_all"]),
                                parts=[len(md[k]) for k in ("p_bulk", "p_surface", "p_spanning")],
                                unit=g["fragment_mass"].attrs["unit"], cls=g["fragment_class"][()].tolist(),
                                bbox=list(g["fragment_bbox"].shape), size=g["fragment_size"][()].tolist()))
        print(json.dumps(out))
        assert not any(m.startswith("fraglab") for m in sys.modules)
    """)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out[0]["M1"] == [7.0, 0.0] and out[0]["M2"] == [15.0, 0.0] and out[0]["m_max"] == [50.0, 57.0]
    assert out[0]["first"] == [50.0, 3.0, 2.0, 1.0, 1.0]
    assert out[0]["edges"] == out[0]["p"] + 1 and out[0]["parts"] == [out[0]["p"]] * 3
    assert out[0]["unit"] == "rho_p <d>^3" and out[0]["bbox"] == [6, 6]


def test_h5dump_reads_the_file(tmp_path, sweep_points):
    """Debian's h5dump (hdf5-tools) prints the whole file without errors."""
    h5dump = shutil.which("h5dump")
    if h5dump is None:
        pytest.skip("h5dump not installed (scripts/install-system-deps.sh installs hdf5-tools)")
    path = tmp_path / "s.h5"
    # 3000 fragments of a plate of 46 500 particles: the bounding boxes (18 000 values) are
    # written chunked and gzipped; the tau report's window, bounded by a fraction of the
    # plate's particles, stays short (a plate of 4.5 million took two minutes to analyse)
    debris = np.tile(np.arange(1, 31), 100)
    write_results(path, sweep_points + [(5.0, 0.3, [_result(9, debris)])], {"sweep_spec": "{}"})
    res = subprocess.run([h5dump, str(path)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "h5dump error" not in res.stderr
    for name in ("fragment_mass", "realisation_offsets", "p_spanning", "bin_edges", '"H"', '"v0"'):
        assert name in res.stdout
    head = subprocess.run([h5dump, "-H", str(path)], capture_output=True, text=True)
    assert head.returncode == 0


def test_atomic_write_keeps_old_file_on_exception(tmp_path, sweep_points, monkeypatch):
    """An exception in the middle of a write leaves the previous file intact and no
    temporary file behind (temporary file in the same directory, then os.replace)."""
    path = tmp_path / "s.h5"
    write_results(path, sweep_points[:1], {"version": "old"})
    before = path.read_bytes()

    def boom(i):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(results_io, "_after_point_hook", boom)
    with pytest.raises(RuntimeError):
        write_results(path, sweep_points, {"version": "new"})
    assert path.read_bytes() == before
    assert read_sweep_h5(path)[1]["version"] == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["s.h5"]


def test_atomic_write_survives_a_killed_process(tmp_path, sweep_points):
    """A writer process killed half-way (os._exit after the first point) leaves the old
    file readable and unchanged; only a stray temporary file may remain."""
    path = tmp_path / "s.h5"
    write_results(path, sweep_points[:1], {"version": "old"})
    before = path.read_bytes()
    code = textwrap.dedent(f"""
        import os, numpy as np
        from fraglab.engine.io import results_io
        from fraglab.engine.analysis.synthetic import synthetic_point
        results_io._after_point_hook = lambda i: os._exit(9) if i == 1 else None
        pts = [synthetic_point(3, v, 5, L=10) for v in (0.1, 0.2, 0.3)]
        from fraglab.engine.run.results_file import write_results
        write_results({str(path)!r}, pts, {{"version": "new"}})
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 9, res.stderr
    assert path.read_bytes() == before
    points, attrs = read_sweep_h5(path)
    assert attrs["version"] == "old" and len(points) == 1


def test_stored_moments_and_massdist_match_analysis(tmp_path):
    """The datasets M1, M2, m_max and massdist/* equal what the analysis computes from the
    raw masses, and p_all integrates to 1 over the stored bin edges."""
    p = synthetic_point(3, 0.25, 8, L=12)
    path = tmp_path / "s.h5"
    write_results(path, [p])
    mom = realisation_moments(p.fragment_mass, p.realisation_offsets)
    md = point_massdist(p)
    with h5py.File(path, "r") as f:
        g = f["points/p0000"]
        np.testing.assert_allclose(g["M1"][()], mom["M1"])
        np.testing.assert_allclose(g["M2"][()], mom["M2"])
        np.testing.assert_allclose(g["m_max"][()], mom["m_max"])
        np.testing.assert_allclose(g["massdist/bin_edges"][()], md.bin_edges)
        w = np.diff(g["massdist/bin_edges"][()])
        assert np.sum(g["massdist/p_all"][()] * w) == pytest.approx(1.0)
        parts = sum(g[f"massdist/p_{k}"][()] for k in ("bulk", "surface", "spanning"))
        np.testing.assert_allclose(parts, g["massdist/p_all"][()])
        assert g["massdist"].attrs["variable"] == "m/M_tot"


def test_empty_realisation_list_and_not_a_sweep_file(tmp_path):
    """A point with no realisations writes and reads; a foreign HDF5 file is refused clearly."""
    path = tmp_path / "e.h5"
    write_results(path, [(3.0, 0.1, [])])
    points, _ = read_sweep_h5(path)
    assert points[0].n_realisations == 0
    other = tmp_path / "o.h5"
    with h5py.File(other, "w") as f:
        f["x"] = 1
    with pytest.raises(ValueError, match="not a fraglab sweep file"):
        read_sweep_h5(other)


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_file_mode_follows_the_umask(tmp_path, sweep_points, umask, mode):
    """A results file is created like any file of the user's (POSIX open(2): mode 0o666 &
    ~umask), so colleagues in a shared lab directory read it under the usual umask 022."""
    old = os.umask(umask)
    try:
        out = write_results(tmp_path / "s.h5", sweep_points)
    finally:
        os.umask(old)
    assert os.stat(out).st_mode & 0o777 == mode


def _tau_groups(path):
    """Every point's tau attributes and report JSON, whole point and per class."""
    out = {}
    with h5py.File(path, "r") as f:
        for name, g in f["points"].items():
            for sub in ("tau", "tau/bulk", "tau/surface", "tau/spanning"):
                if sub in g:
                    t = g[sub]
                    attrs = {
                        k: (v if not isinstance(v, float) or np.isfinite(v) else "nan") for k, v in t.attrs.items()
                    }
                    rep = t["report_json"][()].decode() if "report_json" in t else None
                    out[(name, sub)] = (attrs, rep)
    return out


def test_tau_memo_writes_what_a_fresh_write_computes_and_reanalyses_only_changed_points(tmp_path, monkeypatch):
    """A sweep's checkpoints share a TauMemo: a point whose realisations did not change keeps
    its report, one that gained a realisation is analysed again, and every tau group is
    byte for byte what a write without the memo stores."""
    a = [synthetic_point(3, v, 3, L=10, seed=1) for v in (0.2, 0.4)]
    calls = []
    real = stored.tau_summaries
    monkeypatch.setattr(stored, "tau_summaries", lambda p, options: calls.append(p.v0) or real(p, options))
    memo = stored.TauMemo()
    write_results(tmp_path / "first.h5", a, memo=memo)
    assert calls == [0.2, 0.4]
    write_results(tmp_path / "same.h5", a, memo=memo)
    assert calls == [0.2, 0.4]  # nothing changed: nothing analysed again
    grown = [a[0], synthetic_point(3, 0.4, 4, L=10, seed=1)]
    write_results(tmp_path / "grown.h5", grown, memo=memo)
    assert calls == [0.2, 0.4, 0.4]  # only the point that gained a realisation
    write_results(tmp_path / "fresh.h5", grown)
    assert _tau_groups(tmp_path / "grown.h5") == _tau_groups(tmp_path / "fresh.h5")
    assert _tau_groups(tmp_path / "same.h5") == _tau_groups(tmp_path / "first.h5")
    assert _tau_groups(tmp_path / "grown.h5") != _tau_groups(tmp_path / "first.h5")
