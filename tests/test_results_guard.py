"""A results file may be anyone's (issue 37 item 7): a crafted one (a missing dataset, a wrong
dtype, bad offsets, huge declared shapes, links out of the file, a FIFO) is one line naming the
file and what is wrong, in the reader and in ``fraglab analyze``, ``report`` and ``picture``,
and the reader allocates no more than the file's size can hold before it finds it false."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil

import h5py
import numpy as np
import pytest
from fraglab.cli.main import main
from fraglab.engine.analysis.synthetic import synthetic_point
from fraglab.engine.io.results_guard import DEFLATE_MAX_RATIO
from fraglab.engine.io.results_io import ResultsFileError, read_fragment_labels, read_sweep_h5
from fraglab.engine.run.results_file import write_results

P = "/points/p0000"


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A small valid file: one point (H = 3, v0 = 0.1) of 2 realisations, labels of realisation 0."""
    path = tmp_path_factory.mktemp("good") / "good.h5"
    point = synthetic_point(3.0, 0.1, 2, L=8)
    n0 = int(point.realisation_offsets[1])
    labels = {str(point.realisations["spec_hash"][0]): np.arange(n0, dtype=np.int32)}
    write_results(path, [point], attrs={"note": "crafted from here"}, labels=labels)
    return path


def _replace(f, name, **kw):
    del f[name]
    f.create_dataset(name, **kw)


def _huge(f):
    """fragment_mass declares 8 TB: chunked, no chunk written, so the file stays small."""
    _replace(f, f"{P}/fragment_mass", shape=(10**12,), dtype="f8", chunks=(4096,), compression="gzip")


def _huge_strings(f):
    n = f[f"{P}/realisations/seed"].shape[0]
    _replace(f, f"{P}/realisations/spec_hash", shape=(n,), dtype=f"S{2**30}", chunks=(1,))


def _external(f):
    other = os.path.join(os.path.dirname(f.filename), "other.h5")
    with h5py.File(other, "w") as o:
        o.create_group("realisations")
    del f[f"{P}/realisations"]
    f[f"{P}/realisations"] = h5py.ExternalLink(other, "/realisations")


def _offsets(values):
    return lambda f: _replace(f, f"{P}/realisation_offsets", data=np.array(values, np.int64))


def _n(f):
    return f[f"{P}/fragment_mass"].shape[0]


#: name -> (how the good file is spoilt, what the message says)
CRAFTED = {
    "missing dataset": (lambda f: f.__delitem__(f"{P}/fragment_size"), "fragment_size: missing"),
    "missing group": (lambda f: f.__delitem__(f"{P}/realisations"), "realisations: missing"),
    "missing attribute": (lambda f: f[P].attrs.__delitem__("H"), "attribute H = None: must be a number in [2, 200]"),
    "H out of the engine's range": (lambda f: f[P].attrs.__setitem__("H", 1e308), "attribute H = 1e+308: must be"),
    "text attribute": (lambda f: f[P].attrs.__setitem__("v0", "fast"), "attribute v0 = 'fast'"),
    "wrong dtype": (
        lambda f: _replace(f, f"{P}/fragment_mass", data=np.array([b"heavy"] * _n(f))),
        "fragment_mass: has dtype |S5, expected numbers",
    ),
    "compound dtype": (
        lambda f: _replace(f, f"{P}/fragment_class", data=np.zeros(_n(f), dtype=[("a", "i1"), ("b", "i1")])),
        "fragment_class: has dtype",
    ),
    "string field of numbers": (
        lambda f: _replace(f, f"{P}/realisations/spec_hash", data=np.zeros(2)),
        "spec_hash: has dtype float64, expected strings",
    ),
    "wrong length": (
        lambda f: _replace(f, f"{P}/fragment_class", data=np.zeros(_n(f) + 1, np.int8)),
        "fragment_class: has shape",
    ),
    "box not finite": (
        lambda f: _replace(f, f"{P}/fragment_bbox", data=np.full((_n(f), 6), np.nan)),
        "fragment_bbox: holds a value that is not a finite number",
    ),
    "no total mass": (
        lambda f: _replace(f, f"{P}/realisations/total_mass", data=np.zeros(2)),
        "total_mass: must hold a finite total mass > 0 per realisation",
    ),
    "fragments whose total mass overflows": (
        lambda f: _replace(f, f"{P}/fragment_mass", data=np.full(_n(f), 1e308)),
        "total_mass: must hold a finite total mass > 0 per realisation, and its fragments a finite one",
    ),
    "wrong box shape": (
        lambda f: _replace(f, f"{P}/fragment_bbox", data=np.zeros((_n(f), 5))),
        "fragment_bbox: has shape",
    ),
    "offsets past the fragments": (lambda f: _offsets([0, 3, 10**9])(f), "realisation_offsets: must rise from 0"),
    "offsets falling": (lambda f: _offsets([0, _n(f), 1, _n(f)])(f), "realisation_offsets"),
    "no offsets": (lambda f: _offsets([])(f), "realisation_offsets"),
    "class out of range": (
        lambda f: _replace(f, f"{P}/fragment_class", data=np.full(_n(f), 7, np.int8)),
        "fragment_class: holds a class outside 0..2",
    ),
    "negative mass": (
        lambda f: _replace(f, f"{P}/fragment_mass", data=-np.ones(_n(f))),
        "fragment_mass: holds a mass that is not a finite number > 0",
    ),
    "huge declared shape": (_huge, "fragment_mass: declares 7.3 TiB of data, more than a file of"),
    "huge declared strings": (_huge_strings, "spec_hash: declares"),
    "external link": (_external, "realisations: is a ExternalLink, not an object of the file"),
    "point is a dataset": (lambda f: _replace(f, P, data=[1, 2]), "p0000: is a Dataset, expected a Group"),
    "attrs_json not JSON": (
        lambda f: _replace(f, "/parameters/attrs_json", data="{oops", dtype=h5py.string_dtype()),
        "attrs_json: is not JSON",
    ),
    "attrs_json a list": (
        lambda f: _replace(f, "/parameters/attrs_json", data="[1, 2]", dtype=h5py.string_dtype()),
        "attrs_json: holds a JSON list, expected an object",
    ),
}


@pytest.fixture(params=sorted(CRAFTED))
def crafted(request, good, tmp_path):
    """``(path, expected text)`` of the good file spoilt one way."""
    spoil, text = CRAFTED[request.param]
    path = tmp_path / "x.h5"
    shutil.copy(good, path)
    with h5py.File(path, "r+") as f:
        spoil(f)
    return path, text


def test_the_good_file_reads(good):
    points, attrs = read_sweep_h5(good)
    assert points[0].n_realisations == 2 and attrs["note"] == "crafted from here"
    assert read_fragment_labels(good, 0, 0) is not None and read_fragment_labels(good, 0, 1) is None


def test_a_crafted_file_is_one_error_naming_the_file_and_the_object(crafted):
    path, text = crafted
    with pytest.raises(ResultsFileError) as e:
        read_sweep_h5(path)
    msg = str(e.value)
    assert msg.startswith(f"{path}: ") and text in msg and "\n" not in msg, msg


def test_the_budget_is_the_file_size_times_deflates_ratio(good, tmp_path):
    """A file holds at most DEFLATE_MAX_RATIO x its size of data: one byte more is refused."""
    path = tmp_path / "x.h5"
    shutil.copy(good, path)
    with h5py.File(path, "r+") as f:
        _replace(f, f"{P}/fragment_labels/r0000", shape=(10**8,), dtype="i4", chunks=(10**6,))
    size = os.path.getsize(path)
    assert 4 * 10**8 > DEFLATE_MAX_RATIO * size  # the declared labels alone are over budget
    with pytest.raises(ResultsFileError, match="r0000: declares 381.5 MiB of data"):
        read_fragment_labels(path, 0, 0)


def test_labels_of_fragments_the_realisation_lacks_are_refused(good, tmp_path):
    path = tmp_path / "x.h5"
    shutil.copy(good, path)
    with h5py.File(path, "r+") as f:
        n = f[f"{P}/fragment_labels/r0000"].shape[0]
        _replace(f, f"{P}/fragment_labels/r0000", data=np.full(n, n + 5, np.int32))
    with pytest.raises(ResultsFileError, match="r0000: holds a fragment outside"):
        read_fragment_labels(path, 0, 0)


def _one_line(argv, capsys) -> tuple[int, str]:
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return rc, err[0]


def _commands(path, tmp_path):
    return {
        "analyze": ["analyze", str(path), "--boot", "0"],
        "report": ["report", str(path), "-o", str(tmp_path / "report")],
        "picture": ["picture", str(path), "--point", "3,0.1", "-o", str(tmp_path / "p.png")],
    }


@pytest.mark.parametrize("command", ["analyze", "report", "picture"])
def test_the_commands_say_one_line_and_exit_2(crafted, command, tmp_path, capsys):
    path, text = crafted
    rc, line = _one_line(_commands(path, tmp_path)[command], capsys)
    assert rc == 2 and line.startswith("fraglab: error: ") and str(path) in line and text in line, line


@pytest.mark.timeout(60)
@pytest.mark.parametrize("command", ["analyze", "report", "picture"])
def test_a_fifo_is_refused_before_it_is_opened(command, tmp_path, capsys):
    """Opening a FIFO blocks until someone writes to it: the commands never open one."""
    fifo = tmp_path / "x.h5"
    os.mkfifo(fifo)
    rc, line = _one_line(_commands(fifo, tmp_path)[command], capsys)
    assert rc == 2 and f"{fifo}: is a FIFO, not a regular file" in line, line


def test_a_spec_in_the_file_that_is_not_one_is_one_line(good, tmp_path, capsys):
    """picture rebuilds the realisation from the file's spec: a sweep_spec that is a list, or
    one of 10^12 realisations to search, is refused with one line."""
    for spec in ([1, 2], {"thicknesses": [3.0], "velocities": [0.1], "realisations": 10**12}):
        path = tmp_path / "x.h5"
        shutil.copy(good, path)
        with h5py.File(path, "r+") as f:
            attrs = json.loads(f["/parameters/attrs_json"][()])
            del f["/parameters/attrs_json"]
            f["/parameters/attrs_json"] = json.dumps({**attrs, "sweep_spec": spec})
        rc, line = _one_line(_commands(path, tmp_path)["picture"], capsys)
        assert rc == 2 and "sweep_spec" in line, line


def _file_of_spec(path, spec, H, v0):
    """A file of one realisation whose stored spec hash is that of ``spec`` (as ``fraglab run`` writes)."""
    point = dataclasses.replace(synthetic_point(3.0, 0.1, 1, L=8), H=H, v0=v0)
    point.realisations["spec_hash"][0] = spec.spec_hash()
    write_results(path, [point], attrs={"spec_json": json.dumps(spec.to_dict())})


def test_a_plate_too_large_is_refused_before_it_is_built(tmp_path, capsys, monkeypatch):
    """A file whose spec describes a 200 x 200 x 200 plate (9.5 million spheres): picture says
    which field is out of which range under the service's limits, and builds nothing."""
    from fraglab.engine.figures.pictures import stored
    from fraglab.engine.spec import RealisationSpec

    def built(*a, **kw):
        raise AssertionError("the plate was built")

    monkeypatch.setattr(stored, "recompute", built)
    monkeypatch.setattr(stored, "plate_from_labels", built)
    spec = RealisationSpec.from_dict({"sample": {"L": 200.0, "H": 200.0}, "impact": {"v0": 0.2}, "seed": 1})
    path = tmp_path / "big.h5"
    _file_of_spec(path, spec, 200.0, 0.2)
    argv = ["picture", str(path), "--point", "200,0.2", "-o", str(tmp_path / "p.png")]
    rc, line = _one_line(argv, capsys)
    assert rc == 2 and "sample.H: H = 200 with sample.L = 200 gives about 9" in line, line
    assert "each H must be <= 4.223" in line and "max_particles = 200000, FRAGLAB_MAX_PARTICLES" in line, line
    monkeypatch.setenv("FRAGLAB_MAX_PARTICLES", str(10**7))  # the service's setting is the limit
    with pytest.raises(AssertionError, match="the plate was built"):
        main(argv)


def test_a_realisation_within_the_limits_passes_and_the_rule_is_the_sweeps():
    from fraglab.engine.run.sweepgrid import SweepSpec
    from fraglab.engine.spec import RealisationSpec
    from fraglab.service.limits import LimitExceeded, check_limits, check_realisation

    limits = {"max_particles": 200_000, "max_task_steps": 10**7, "max_n_quiet": 10**5}
    check_realisation(RealisationSpec.from_dict({"sample": {"L": 30.0, "H": 3.0}}), **limits)
    big = {"sample": {"L": 100.0}, "control": {"n_quiet": 10**6}}
    with pytest.raises(LimitExceeded) as one:
        check_realisation(RealisationSpec.from_dict({**big, "sample": {"L": 100.0, "H": 30.0}}), **limits)
    with pytest.raises(LimitExceeded) as sweep:
        check_limits(SweepSpec(thicknesses=[30.0], velocities=[0.2], realisations=1, **big), **limits)
    assert (one.value.field, sweep.value.field) == ("sample.H", "thicknesses")
    assert str(one.value).replace("sample.H", "thicknesses") == str(sweep.value)
