"""The HDF5 results format of fraglab: one reader, one writer (docs/results-format.md).

One file holds one sweep (or one point): the root's attributes (format, versions, the
caller's attrs, whole in ``/parameters/attrs_json``), then one group per point,
``/points/p0000 ...``, with the raw fragments, the realisations' records and what the analysis
stores beside them (moments, ``massdist/``, the places, ``tau/``; computed by
:mod:`fraglab.engine.analysis.stored`, never here).  The layout, every name fixed, is
docs/results-format.md.

Writes are atomic: a temporary file in the destination directory, flushed and fsynced,
then ``os.replace`` onto the destination; an interrupted write leaves the old file.  The
file's mode is 0o666 less the umask, as for any file the user creates.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import platform
import secrets

import h5py
import numpy as np

from ..analysis.point import REALISATION_FIELDS, PointData, as_points
from ..spec import CLASS_NAMES, H_BOUND, V0_BOUND
from ..version import FRAGLAB_VERSION, MODEL_VERSION
from .results_guard import INTEGER, REAL, CheckedFile, ResultsFileError, checked_file

FORMAT = "fraglab-sweep"
FORMAT_VERSION = 2  # 2: fragment centres and the impact site, optional fragment_labels/ (1 reads as before)
MASS_UNIT = "rho_p <d>^3"
_STR = h5py.string_dtype(encoding="utf-8")

#: Hook called after every point is written; tests use it to interrupt a write.
_after_point_hook = None


def _attr_value(v):
    """Attributes: str / number / bool as they are; anything else as a JSON string."""
    if isinstance(v, (str, bool, int, float, np.integer, np.floating, np.bool_)):
        return v
    return json.dumps(v, sort_keys=True, default=str)


def _dset(g, name, data, unit=None, **attrs):
    data = np.asarray(data)
    kw = {}
    if data.size > 4096:
        kw = {"compression": "gzip", "compression_opts": 1, "shuffle": True, "chunks": True}
    d = g.create_dataset(name, data=data, **kw)
    if unit is not None:
        d.attrs["unit"] = unit
    for k, v in attrs.items():
        d.attrs[k] = v
    return d


def _write_labels(g: h5py.Group, p: PointData, labels: dict) -> None:
    """``fragment_labels/rNNNN`` for the realisations of ``p`` whose spec hash is in ``labels``."""
    kept = [(r, labels[h]) for r, h in enumerate(p.realisations["spec_hash"]) if str(h) in labels]
    if not kept:
        return
    lg = g.create_group("fragment_labels")
    lg.attrs["description"] = (
        "fragment of every sphere (packing order) of realisation r, numbered as the "
        "realisation's fragments: 0 is the largest"
    )
    for r, lab in kept:
        _dset(lg, f"r{r:04d}", np.asarray(lab, dtype=np.int32), None)


def _write_point(g: h5py.Group, p: PointData, products) -> None:
    """Point ``p`` with its :class:`~fraglab.engine.analysis.stored.PointProducts`."""
    g.attrs["H"] = float(p.H)
    g.attrs["H_unit"] = "<d>"
    g.attrs["v0"] = float(p.v0)
    g.attrs["v0_unit"] = "c"
    g.attrs["n_realisations"] = p.n_realisations
    g.attrs["n_fragments"] = p.n_fragments
    _dset(
        g,
        "fragment_mass",
        p.fragment_mass.astype(np.float64),
        MASS_UNIT,
        description="fragment masses of all realisations concatenated (sorted decreasing per realisation)",
    )
    _dset(g, "fragment_size", p.fragment_size.astype(np.int64), "particles")
    _dset(
        g,
        "fragment_class",
        p.fragment_class.astype(np.int8),
        None,
        class_names=",".join(CLASS_NAMES),
        description="0 bulk, 1 surface, 2 spanning",
    )
    _dset(
        g,
        "fragment_bbox",
        p.fragment_bbox.astype(np.float64).reshape(-1, 6),
        "<d>",
        columns="x0,x1,y0,y1,z0,z1",
        description="box of particle centres in the reassembled t=0 sample",
    )
    _dset(
        g,
        "realisation_offsets",
        p.realisation_offsets.astype(np.int64),
        None,
        description="fragments of realisation r are [offsets[r], offsets[r+1])",
    )
    _write_places(g, p, products.places)
    mom = products.moments
    desc = "M_k = sum m^k - m_max^k per realisation (largest fragment removed)"
    _dset(g, "M1", mom["M1"], MASS_UNIT, description=desc)
    _dset(g, "M2", mom["M2"], MASS_UNIT + " squared", description=desc)
    _dset(g, "m_max", mom["m_max"], MASS_UNIT)
    _dset(g, "M2_over_M1", mom["ratio"], MASS_UNIT, description="M2/M1, 0 for a single fragment")
    _write_realisations(g, p)
    _write_massdist(g, products.massdist)
    _write_tau(g, products.tau, products.options)


def _write_realisations(g: h5py.Group, p: PointData) -> None:
    """The point's per-realisation records (docs/results-format.md, group ``realisations``)."""
    rg = g.create_group("realisations")
    for name, dt in REALISATION_FIELDS.items():
        vals = p.realisations[name]
        if dt is str:
            rg.create_dataset(name, data=np.array([str(v) for v in vals], dtype=object), dtype=_STR)
        elif dt is np.bool_:
            rg.create_dataset(name, data=np.asarray(vals, dtype=np.int8)).attrs["boolean"] = 1
        else:
            rg.create_dataset(name, data=np.asarray(vals, dtype=dt))
    for name, unit in (
        ("total_mass", MASS_UNIT),
        ("mean_particle_mass", MASS_UNIT),
        ("wall_time", "s"),
        ("cpu_time", "s"),
        ("sound_speed", "sqrt(E_b/rho_p)"),
    ):
        rg[name].attrs["unit"] = unit
    sb = p.sample_bbox if p.sample_bbox is not None else np.zeros((p.n_realisations, 6))
    _dset(rg, "sample_bbox", np.asarray(sb, dtype=np.float64).reshape(-1, 6), "<d>", columns="X0,X1,Y0,Y1,Z0,Z1")
    if p.impact_site is not None:
        _dset(
            rg,
            "impact_site",
            np.asarray(p.impact_site, dtype=np.float64).reshape(-1, 3),
            "<d>",
            columns="x,y,z",
            description="t = 0 centre of the selected sphere (docs/model.md 7, step 3)",
        )


def _write_massdist(g: h5py.Group, md) -> None:
    """The point's pooled p(m) per class ``md`` (docs/results-format.md, group ``massdist``)."""
    mg = g.create_group("massdist")
    mg.attrs["variable"] = "m/M_tot"
    mg.attrs["normalisation"] = (
        "p_k = n_k / (N_frag_total * width_k); sum p_all*width = 1; partial p_X use "
        "the same N_frag_total so p_bulk + p_surface + p_spanning = p_all"
    )
    mg.attrs["binning"] = (
        "integer-size bins with edges (s +- 1/2) m_p/M_tot for s = 1..10, then 10 log bins per decade"
        if np.isfinite(md.particle_fraction)
        else "10 log bins per decade"
    )
    mg.attrs["particle_fraction"] = md.particle_fraction
    mg.attrs["n_fragments"] = md.n_fragments
    mg.attrs["n_realisations"] = md.n_realisations
    mg.attrs["signal"] = "p_all"
    mg.attrs["axes"] = "bin_edges"
    _dset(mg, "bin_edges", md.bin_edges, "M_tot")
    _dset(
        mg,
        "bin_centres",
        md.bin_centres,
        "M_tot",
        description="s m_p/M_tot for the integer-size bins, geometric centres sqrt(e_k e_k+1) above",
    )
    mg.attrs["n_integer_bins"] = md.n_integer_bins
    for key in ("all",) + CLASS_NAMES:
        _dset(mg, f"counts_{key}", md.counts[key], "fragments")
        _dset(mg, f"p_{key}", md.p[key], "1/M_tot", description="density per unit m/M_tot")


def _write_places(g: h5py.Group, p: PointData, places: dict) -> None:
    """The centre of mass where recorded, and each fragment's place from the impact site
    (``places``, of :func:`fraglab.engine.analysis.regions.fragment_places`: derived, with its
    ``source``)."""
    if p.fragment_com is not None:
        _dset(
            g,
            "fragment_com",
            np.asarray(p.fragment_com, dtype=np.float64).reshape(-1, 3),
            "<d>",
            columns="x,y,z",
            description="centre of mass in the reassembled t=0 sample",
        )
    what = {
        "r_plane": "distance from the impact site in the plane of the plate (x, y)",
        "r_3d": "distance from the impact site in 3D",
        "depth": "distance from the plane of the impact face",
    }
    for key, desc in what.items():
        _dset(
            g,
            f"fragment_{key}",
            places[key],
            "<d>",
            description=desc,
            source=places["source"],
            site=places["site_source"],
        )


def _write_tau(g: h5py.Group, tau, options) -> None:
    """The ``tau`` group of :class:`~fraglab.engine.analysis.stored.TauSummaries` ``tau`` (fitted
    with ``options``' resamples): scalar attributes for plain readers, the full report as JSON;
    subgroups ``bulk``, ``surface``, ``spanning`` hold the same for each fragment class."""
    rep, reps = tau.report, tau.classes
    tg = g.create_group("tau")
    if isinstance(rep, str):
        tg.attrs["n_boot"] = options.n_boot
        tg.attrs["n_gof"] = options.n_gof
        tg.attrs["error"] = rep
        return
    _tau_attrs(tg, rep, options)
    if isinstance(reps, str):
        tg.attrs["classes_error"] = reps
        return
    for name, r in reps.items():
        cg = tg.create_group(name)
        _tau_attrs(cg, r, options)
        cg.attrs["n_fragments"] = int(r["n_fragments"])


def _tau_attrs(tg: h5py.Group, rep: dict, options) -> None:
    """Attributes and ``report_json`` of one tau report (whole point or one class)."""
    tg.attrs["n_boot"] = options.n_boot
    tg.attrs["n_gof"] = options.n_gof
    tg.create_dataset("report_json", data=json.dumps(rep, sort_keys=True, allow_nan=False), dtype=_STR)
    mle, ls, ag = rep.get("mle"), rep.get("ls"), rep.get("agreement")
    nan = float("nan")
    val = lambda d, k: nan if d is None or d.get(k) is None else d[k]
    tg.attrs["include_singles"] = int(rep["include_singles"])
    tg.attrs["s_min"] = int(rep["s_min"])
    for key, d in (("mle", mle), ("ls", ls)):
        tg.attrs[f"{key}_tau"] = float(val(d, "tau"))
        tg.attrs[f"{key}_err"] = float(val(d, "err"))
        tg.attrs[f"{key}_mu_lo"] = float(val(d, "mu_lo"))
        tg.attrs[f"{key}_mu_hi"] = float(val(d, "mu_hi"))
        tg.attrs[f"{key}_n_tail"] = int(val(d, "n_tail")) if d is not None else -1
    tg.attrs["mle_s_lo"] = int(mle["s_lo"]) if mle and mle.get("s_lo") is not None else -1
    tg.attrs["mle_s_hi"] = int(mle["s_hi"]) if mle and mle.get("s_hi") is not None else -1
    tg.attrs["ls_s_lo"] = int(ls["s_lo"]) if ls and ls.get("s_lo") is not None else -1
    tg.attrs["mle_p_gof"] = float(val(mle, "p_gof"))
    cmp_ = (mle or {}).get("compare") or {}
    for alt in ("lognormal", "stretched_exponential", "exponential", "truncated_power_law"):
        c = cmp_.get(alt) or {}
        for q in ("R", "p"):
            value = c.get(q)
            tg.attrs[f"lr_{alt}_{q}"] = nan if value is None else float(value)
    tg.attrs["agree"] = -1 if ag is None else int(ag["agree"])
    tg.attrs["disagreement_reasons"] = "; ".join(ag["reasons"]) if ag else ""
    tg.attrs["mle_flags"] = "; ".join((mle or {}).get("flags") or [])


def _root_attrs(f: h5py.File, attrs: dict | None, points: list[PointData]) -> None:
    f.attrs["format"] = FORMAT
    f.attrs["format_version"] = FORMAT_VERSION
    f.attrs["fraglab_version"] = FRAGLAB_VERSION
    mv = sorted({str(v) for p in points for v in p.realisations["model_version"] if str(v)}) or [MODEL_VERSION]
    f.attrs["model_version"] = ",".join(mv)
    f.attrs["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    f.attrs["creator"] = "fraglab.engine.io.results_io.write_sweep_h5"
    f.attrs["python_version"] = platform.python_version()
    f.attrs["numpy_version"] = np.__version__
    f.attrs["h5py_version"] = h5py.version.version
    f.attrs["hdf5_version"] = h5py.version.hdf5_version
    f.attrs["platform"] = platform.platform()
    f.attrs["n_points"] = len(points)
    f.attrs["n_realisations"] = int(sum(p.n_realisations for p in points))
    f.attrs["units"] = json.dumps(
        {
            "length": "<d> (mean particle diameter)",
            "velocity": "c (sound speed)",
            "mass": MASS_UNIT,
            "time": "t0 = <d> sqrt(rho_p/E_b)",
        }
    )
    attrs = dict(attrs or {})
    pg = f.create_group("parameters")
    pg.create_dataset("attrs_json", data=json.dumps(attrs, sort_keys=True, default=str), dtype=_STR)
    for k, v in attrs.items():
        val = _attr_value(v)
        if isinstance(val, str) and len(val.encode()) > 32000:
            continue  # too large for an attribute: only in /parameters/attrs_json
        f.attrs[k] = val


def write_sweep_h5(path, points, products, attrs: dict | None = None, labels: dict | None = None) -> str:
    """Write a sweep atomically; it stores, and computes nothing.  ``points``: iterable of
    PointData (or of ``(H, v0, list[RealisationResult])``); ``products``: the
    :class:`~fraglab.engine.analysis.stored.PointProducts` of each point, in the same order (the
    writer of results is :func:`fraglab.engine.run.results_file.write_results`); ``attrs``:
    sweep-level attributes (str / number / JSON-able); ``labels``: spec hash -> (N,) fragment
    of every sphere, kept for those realisations.

    Returns the path written.
    """
    path = os.fspath(path)
    pts = as_points(points)
    products = list(products)
    if len(products) != len(pts):
        raise ValueError(f"{len(products)} point products for {len(pts)} points")
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    # created with mode 0o666 less the umask, like any file the user writes (mkstemp's 0o600
    # would keep the results from colleagues in a shared lab directory)
    tmp = os.path.join(d, f".{os.path.basename(path)}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    try:
        with h5py.File(tmp, "w") as f:
            _root_attrs(f, attrs, pts)
            pg = f.create_group("points")
            for i, p in enumerate(pts):
                _write_point(pg.create_group(f"p{i:04d}"), p, products[i])
                if labels:
                    _write_labels(pg[f"p{i:04d}"], p, labels)
                if _after_point_hook is not None:
                    _after_point_hook(i)
            f.flush()
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        with contextlib.suppress(OSError):  # make the rename durable
            dfd = os.open(d, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def _fragments(rd: CheckedFile, g: h5py.Group) -> dict:
    """The fragment arrays of point group ``g`` and its realisation offsets, checked."""
    mass = rd.array(g, "fragment_mass", REAL)
    n = mass.shape[0]
    if not np.all(np.isfinite(mass) & (mass > 0)):
        rd.fail(g["fragment_mass"], "holds a mass that is not a finite number > 0")
    size = rd.array(g, "fragment_size", INTEGER, n)
    if n and size.min() < 1:
        rd.fail(g["fragment_size"], "holds a size below 1 particle")
    cls = rd.array(g, "fragment_class", INTEGER, n)
    if n and not (0 <= cls.min() and cls.max() < len(CLASS_NAMES)):
        rd.fail(g["fragment_class"], f"holds a class outside 0..{len(CLASS_NAMES) - 1} ({', '.join(CLASS_NAMES)})")
    off = rd.array(g, "realisation_offsets", INTEGER)
    if off.size == 0 or off[0] != 0 or off[-1] != n or np.any(np.diff(off) < 0):
        rd.fail(g["realisation_offsets"], f"must rise from 0 to the {n} fragments of the point (R + 1 values)")
    return {
        "fragment_mass": mass,
        "fragment_size": size,
        "fragment_class": cls,
        "fragment_bbox": rd.array(g, "fragment_bbox", REAL, n, 6, finite=True),
        "fragment_com": rd.array(g, "fragment_com", REAL, n, 3, finite=True) if rd.has(g, "fragment_com") else None,
        "realisation_offsets": off,
    }


def _records(rd: CheckedFile, rg: h5py.Group, frags: dict) -> dict:
    """The per-realisation records of ``realisations`` group ``rg``, checked against the point's
    fragments ``frags`` (a field the file lacks reads as empty / 0, as in files written before
    it was recorded)."""
    off = frags["realisation_offsets"]
    R = off.size - 1
    recs = {}
    for name, dt in REALISATION_FIELDS.items():
        if not rd.has(rg, name):
            recs[name] = np.array([""] * R, dtype=object) if dt is str else np.zeros(R, dtype=dt)
        elif dt is str:
            recs[name] = rd.strings(rg, name, R)
        else:
            recs[name] = rd.array(rg, name, INTEGER if np.dtype(dt).kind in INTEGER else REAL, R).astype(dt)
    total = recs["total_mass"]
    held = np.bincount(np.repeat(np.arange(R), np.diff(off)), weights=frags["fragment_mass"], minlength=R)
    # A plate's fragments weigh what the plate does, but the known-answer samples of
    # analysis.synthetic fix M_tot = N to set the analysis window: only the sums are checked.
    if not np.all(np.isfinite(total) & ((total > 0) | (held == 0)) & np.isfinite(held)):
        rd.fail(
            f"{rg.name}/total_mass",
            "must hold a finite total mass > 0 per realisation, and its fragments a finite one",
        )
    return recs


def _read_point(rd: CheckedFile, g: h5py.Group) -> PointData:
    """One point group, checked against the format (:mod:`.results_guard`)."""
    attrs = rd.attrs(g)
    frags = _fragments(rd, g)
    R = frags["realisation_offsets"].size - 1
    rg = rd.group(g, "realisations")

    def optional(name, cols):
        return rd.array(rg, name, REAL, R, cols, finite=True) if rd.has(rg, name) else None

    return PointData(
        H=rd.number(g, attrs, "H", H_BOUND),
        v0=rd.number(g, attrs, "v0", V0_BOUND),
        realisations=_records(rd, rg, frags),
        sample_bbox=optional("sample_bbox", 6),
        impact_site=optional("impact_site", 3),
        **frags,
    )


def _point_groups(rd: CheckedFile) -> list[h5py.Group]:
    """The point groups of the file, in the order of their names (none without ``/points``)."""
    if not rd.has(rd.f, "points"):
        return []
    pg = rd.group(rd.f, "points")
    return [rd.group(pg, name) for name in sorted(pg.keys())]


def read_sweep_h5(path) -> tuple[list[PointData], dict]:
    """Read a file written by :func:`write_sweep_h5`: ``(points, attrs)``.

    ``attrs`` holds the root's scalar attributes plus the caller's attrs decoded from
    ``/parameters/attrs_json`` (values that were JSON come back as Python objects).  A file
    that is not one of the format (missing, not a regular file, damaged, of other kinds or
    shapes, declaring more data than it can hold) is a :class:`ResultsFileError` naming it.
    """
    with checked_file(path) as rd:
        attrs = rd.attrs(rd.f)
        if attrs.get("format") != FORMAT:
            raise ResultsFileError(
                f"{path}: not a fraglab sweep file (format = {attrs.get('format')!r}, expected {FORMAT!r})"
            )
        if rd.has(rd.f, "parameters") and rd.has(rd.f["parameters"], "attrs_json"):
            raw = rd.text(rd.group(rd.f, "parameters"), "attrs_json")
            try:
                caller = json.loads(raw)
            except ValueError as exc:
                rd.fail("/parameters/attrs_json", f"is not JSON ({exc})")
            if not isinstance(caller, dict):
                rd.fail("/parameters/attrs_json", f"holds a JSON {type(caller).__name__}, expected an object")
            attrs.update(caller)
        points = [_read_point(rd, g) for g in _point_groups(rd)]
    return points, attrs


def read_fragment_labels(path, point: int, realisation: int) -> np.ndarray | None:
    """The stored fragment of every sphere of ``realisation`` of point number ``point``
    (the order of :func:`read_sweep_h5`), or None when the file did not keep them."""
    with checked_file(path) as rd:
        groups = _point_groups(rd)
        if not 0 <= point < len(groups):
            raise IndexError(f"{path}: point {point} out of range: the file has {len(groups)} points")
        g = groups[point]
        key = f"r{realisation:04d}"
        if not rd.has(g, "fragment_labels") or not rd.has(g["fragment_labels"], key):
            return None
        off = rd.array(g, "realisation_offsets", INTEGER)
        if not 0 <= realisation < off.size - 1:
            rd.fail(g, f"has fragment labels of realisation {realisation} but {max(off.size - 1, 0)} realisations")
        labels = rd.array(rd.group(g, "fragment_labels"), key, INTEGER).astype(np.int64)
        n = int(off[realisation + 1] - off[realisation])
        if labels.size and not (labels.min() >= 0 and labels.max() < n):
            rd.fail(g["fragment_labels"][key], f"holds a fragment outside 0..{n - 1}, the realisation's fragments")
        return labels


def stored_spec_hashes(path) -> set[str]:
    """The spec hashes of every realisation stored in a sweep file (for resuming)."""
    points, _ = read_sweep_h5(path)
    return {str(h) for p in points for h in p.realisations["spec_hash"]}


__all__ = [
    "write_sweep_h5",
    "read_sweep_h5",
    "read_fragment_labels",
    "stored_spec_hashes",
    "PointData",
    "ResultsFileError",
    "FORMAT",
    "FORMAT_VERSION",
]
