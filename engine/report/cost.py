"""Item 7 of the report: what the campaign cost and how to run it again.

Cost: each realisation's own recorded CPU time (``cpu_time``, all threads of its process:
its core-seconds), or its wall time (``wall_time``) where the CPU time was not recorded
(files before fraglab 0.6.2; one core each: a sweep runs one realisation per worker process,
engine.sweep), summed per thickness over the pooled realisations (each counted once), in
core-hours.  A wall time counts the waits of a loaded or niced machine too, so it
overstates the cost; the tables say how many realisations were timed by CPU.  The
sound-speed measurement and the start-up of a sweep are not included.

Commands: each file's ``sweep_spec`` attribute is the SweepSpec it was written for
(engine.sweep.sweep_attrs, service.export.sweep_attrs); :func:`sweep_command`
reconstructs the ``fraglab sweep`` (or, for a file fetched from the service, ``fraglab
submit``) command that computes it.
"""

from __future__ import annotations

import json
import os

import numpy as np

from ..run.sweepgrid import SPEC_PARTS, point_key


def core_seconds(points: list) -> tuple[np.ndarray, int]:
    """The timed realisations' core-seconds (CPU time where recorded, else wall time; untimed
    ones left out) and how many of them were timed by CPU."""
    if not points:
        return np.zeros(0), 0
    cpu = np.concatenate([np.asarray(p.realisations["cpu_time"], float) for p in points])
    wall = np.concatenate([np.asarray(p.realisations["wall_time"], float) for p in points])
    by_cpu = np.isfinite(cpu) & (cpu > 0)
    t = np.where(by_cpu, cpu, wall)
    return t[np.isfinite(t) & (t > 0)], int(by_cpu.sum())


def cost_by_thickness(points: list) -> dict:
    """Core-hours per H and in all from the pooled realisations' :func:`core_seconds`."""
    rows, total_s, total_r = [], 0.0, 0
    for H in sorted({p.H for p in points}):
        w, n_cpu = core_seconds([p for p in points if p.H == H])
        R = int(sum(p.n_realisations for p in points if p.H == H))
        rows.append(
            {
                "H": H,
                "realisations": R,
                "timed": int(w.size),
                "cpu_timed": n_cpu,
                "core_hours": float(w.sum() / 3600),
                "mean_s": float(w.mean()) if w.size else None,
            }
        )
        total_s += float(w.sum())
        total_r += R
    return {"by_H": rows, "total_core_hours": total_s / 3600, "total_realisations": total_r}


def _number(v: float) -> str:
    return format(float(v), ".12g")


def _toml(v) -> str:
    """An override value as ``--set`` reads it (TOML): numbers, booleans, quoted strings."""
    return json.dumps(v) if not isinstance(v, str) else f'"{v}"'


def sweep_command(attrs: dict, path: str) -> dict:
    """The command that computes the file at ``path`` from its ``sweep_spec`` attribute:
    ``{"command": str or None, "source": "local" or "service", "note": str}``."""
    spec = attrs.get("sweep_spec")
    if isinstance(spec, str):
        spec = json.loads(spec)
    if not isinstance(spec, dict):
        return {"command": None, "source": "unknown", "note": "the file records no sweep_spec"}
    service = attrs.get("source") == "fraglab service"
    words = [
        "fraglab",
        "submit" if service else "sweep",
        "--H",
        *(_number(h) for h in spec["thicknesses"]),
        "--v0",
        ",".join(_number(v) for v in spec["velocities"]),
        "--realisations",
        str(spec["realisations"]),
        "--seed",
        str(spec.get("seed", 0)),
    ]
    for part in SPEC_PARTS:
        for key, value in sorted((spec.get(part) or {}).items()):
            if part == "sample" and key == "L":
                words += ["--L", _number(value)]
            elif part == "impact" and key == "sound_speed" and value is not None:
                words += ["--sound-speed", _number(value)]
            else:
                words += ["--set", f"{part}.{key}={_toml(value)}"]
    if service:
        words.append("--watch")
        fetch = f"fraglab fetch {attrs.get('sweep_id', 'ID')} -o {os.path.basename(path)}"
        return {"command": " ".join(words) + f" && {fetch}", "source": "service", "note": _incomplete(attrs)}
    words += ["--out", os.path.basename(path)]
    return {"command": " ".join(words), "source": "local", "note": _incomplete(attrs)}


def _incomplete(attrs: dict) -> str:
    return "the file was incomplete when written (the command resumes it)" if attrs.get("complete") is False else ""


def extra_points(spec: dict | None, points: list) -> list:
    """(H, v0) of the points in a file that its sweep_spec's grid does not hold (a file
    seeded from another one)."""
    if not isinstance(spec, dict):
        return []
    grid = {point_key(H, v) for H in spec["thicknesses"] for v in spec["velocities"]}
    return [(p.H, p.v0) for p in points if point_key(p.H, p.v0) not in grid]


def item_cost(pooled) -> dict:
    """Item 7: core-hours per thickness and each file's command."""
    files = []
    for f in pooled.files:
        cmd = sweep_command(f.attrs, f.path)
        spec = f.attrs.get("sweep_spec")
        extra = extra_points(json.loads(spec) if isinstance(spec, str) else spec, f.points)
        if extra:
            cmd["note"] = "; ".join(
                x
                for x in (cmd["note"], f"{len(extra)} points outside the command's grid (copied from another file)")
                if x
            )
        w, n_cpu = core_seconds(f.points)
        files.append(
            {
                "file": f.path,
                "realisations": f.n_realisations,
                "duplicates": pooled.duplicates_by_file.get(f.path, 0),
                "core_hours": float(w.sum() / 3600),
                "cpu_timed": n_cpu,
                **cmd,
            }
        )
    return {
        **cost_by_thickness(pooled.points),
        "files": files,
        "note": "each realisation's recorded CPU time (all its threads), or its wall time on one core where "
        "no CPU time was recorded (files before fraglab 0.6.2: a loaded or niced machine inflates a wall "
        "time); the sound-speed measurement and sweep start-up are not included; a realisation held by "
        "several files is counted once",
    }
